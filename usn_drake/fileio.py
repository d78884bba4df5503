"""Atomic file writes: every output goes through a temporary file and a rename,
so an interrupted run never leaves a half-written file behind."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable


def cache_root() -> Path:
    """Where derived files (object models, cleaned meshes) are cached:
    ``$USN_DRAKE_CACHE`` or ``~/.cache/usn_drake``."""
    return Path(os.environ.get("USN_DRAKE_CACHE", Path.home() / ".cache" / "usn_drake"))


def write_atomically(path: str | Path, data: str | bytes) -> Path:
    """Write text or bytes to ``path`` via a temporary file in the same folder."""
    mode = "wb" if isinstance(data, bytes) else "w"
    return write_with(path, lambda f: f.write(data), mode=mode)


def write_with(path: str | Path, writer: Callable[[Any], Any], mode: str = "wb") -> Path:
    """Call ``writer(file)`` on a temporary file, then rename it onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            writer(f)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give what open() would
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_json(path: str | Path, obj: Any) -> Path:
    return write_atomically(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
