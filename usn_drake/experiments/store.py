"""One experiment's results on disk: ``rows.jsonl``, one JSON object per finished work item.

A row is appended (and flushed to disk) as soon as its item finishes, so a
killed run loses at most the items in flight; re-running skips every key
already stored. A torn last line (the process died mid-write) is ignored and
that item runs again. ``config.json`` records the settings the rows were made
with: re-running into the same folder with other settings is refused, since
the rows would no longer belong to one experiment.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from usn_drake.errors import UsnDrakeError
from usn_drake.fileio import write_json

ROWS = "rows.jsonl"
ERRORS = "errors.jsonl"
CONFIG = "config.json"


class ExperimentError(UsnDrakeError, ValueError):
    """Bad experiment input or an output folder that belongs to another experiment (exit status 2)."""


class ResultStore:
    def __init__(self, out: str | Path, experiment: str, config: dict[str, Any]):
        self.out = Path(out)
        if self.out.exists() and not self.out.is_dir():
            raise ExperimentError(f"{self.out}: exists and is not a folder")
        path = self.out / CONFIG
        if self.out.is_dir() and not path.exists() and any(self.out.iterdir()):
            raise ExperimentError(f"{self.out}: not empty and not an experiment's folder (no {CONFIG}); "
                                  "use a new or empty --out")
        self.out.mkdir(parents=True, exist_ok=True)
        wanted = {"experiment": experiment, **config}
        if path.exists():
            try:
                old = json.loads(path.read_text())
            except ValueError as exc:
                raise ExperimentError(f"{path}: unreadable ({exc}); delete it or use another --out") from None
            if old != json.loads(json.dumps(wanted)):
                diff = sorted(k for k in set(old) | set(wanted) if old.get(k) != json.loads(json.dumps(wanted.get(k))))
                raise ExperimentError(
                    f"{self.out}: holds results made with other settings ({path}: {', '.join(diff)} differ); "
                    "use another --out or the same options")
        else:
            write_json(path, wanted)
        self.config = wanted
        self.rows_path = self.out / ROWS
        self.errors_path = self.out / ERRORS

    def rows(self) -> list[dict[str, Any]]:
        """Every stored row (the last one per key), skipping a torn final line."""
        return list(self._read(self.rows_path).values())

    def errors(self) -> list[dict[str, Any]]:
        done = self.done_keys()
        return [e for k, e in self._read(self.errors_path).items() if k not in done]

    def done_keys(self) -> set[str]:
        return set(self._read(self.rows_path))

    def append(self, row: dict[str, Any]) -> None:
        self._append(self.rows_path, row)

    def append_error(self, row: dict[str, Any]) -> None:
        self._append(self.errors_path, row)

    @staticmethod
    def _append(path: Path, row: dict[str, Any]) -> None:
        if "key" not in row:
            raise ValueError("a stored row needs a 'key'")
        line = json.dumps(row, sort_keys=False, allow_nan=True) + "\n"
        with open(path, "a") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())

    @staticmethod
    def _read(path: Path) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        if not path.exists():
            return out
        with open(path) as f:
            for line in f:
                if not line.endswith("\n"):
                    break   # torn by a kill mid-write: that item runs again
                try:
                    row = json.loads(line)
                except ValueError:
                    continue
                if isinstance(row, dict) and "key" in row:
                    out[row["key"]] = row
        return out
