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


class OutputError(ValueError):
    """An output path that cannot be used (a file where a folder must go, not writable, ...)."""


def check_output_folder(out_dir: str | Path) -> Path:
    """Fail before any work if ``out_dir`` cannot become a result folder."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError(f"{out_dir}: exists and is not a folder")
    parent = out_dir.parent
    while not parent.exists():
        parent = parent.parent
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{out_dir}: cannot write in {parent}")
    return out_dir


class ResultFolder:
    """Build a result folder beside its final place and swap it in at the end.

    ``with ResultFolder(out) as tmp:`` — write everything under ``tmp``; on success the
    folder replaces ``out`` (an old result is moved aside first and then deleted), so a
    killed run leaves either the old complete result or nothing new, never a mix."""

    def __init__(self, out_dir: str | Path):
        self.out_dir = check_output_folder(out_dir)
        self.tmp: Path | None = None

    def __enter__(self) -> Path:
        self.out_dir.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(dir=self.out_dir.parent, prefix=f".{self.out_dir.name}.", suffix=".tmp"))
        os.chmod(self.tmp, 0o777 & ~_umask())
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> bool:
        import shutil

        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        old = None
        if self.out_dir.exists():
            old = Path(tempfile.mkdtemp(dir=self.out_dir.parent, prefix=f".{self.out_dir.name}.", suffix=".old"))
            os.rmdir(old)
            os.replace(self.out_dir, old)
        os.replace(self.tmp, self.out_dir)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return False
