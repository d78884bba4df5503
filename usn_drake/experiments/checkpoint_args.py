"""The ``--usn`` / ``--va`` options as experiment settings, each checkpoint checked before any work starts.

Both the command and the experiments' configs (``completion_items``) read them; the command
imports the experiments, so the options live below both.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from usn_drake.experiments.store import ExperimentError


def checkpoint_options(args: argparse.Namespace) -> dict[str, str]:
    """``usn_checkpoint`` / ``va_checkpoint`` settings from ``--usn`` / ``--va``, each checked to
    be a readable checkpoint of that kind before any work starts (absolute paths, so workers and
    a resumed run find them)."""
    from usn_drake.completion.checkpoints import load_checkpoint
    from usn_drake.errors import CheckpointError

    out = {}
    for kind in ("usn", "va"):
        path = getattr(args, kind, None)
        if path:
            try:
                load_checkpoint(path, expect_kind=kind)
            except CheckpointError as exc:
                raise ExperimentError(f"--{kind}: {exc}") from None
            out[f"{kind}_checkpoint"] = str(Path(path).resolve())
    return out
