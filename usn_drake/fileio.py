"""Atomic file writes: every output goes through a temporary file and a rename,
so an interrupted run never leaves a half-written file behind."""

from __future__ import annotations

import glob
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterable

from usn_drake.errors import UsnDrakeError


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
    except BaseException as exc:
        _discard(tmp)
        raise _naming(exc, path)
    return _publish(tmp, path)


def _naming(exc: BaseException, path: Path) -> BaseException:
    """What to raise for ``exc`` while writing ``path``: a file-system error the system left
    unnamed (a full disk names no file) as the same error naming ``path``; anything else as is."""
    if not isinstance(exc, OSError) or exc.filename:
        return exc
    named = type(exc)(exc.errno, exc.strerror or str(exc), str(path))
    named.__cause__ = exc
    return named


def write_figure(path: str | Path, draw: Callable[[Path], Any]) -> Path:
    """Call ``draw(tmp)`` to save a figure to a temporary file beside ``path`` (same suffix, so
    matplotlib picks the format), then rename it onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    try:
        draw(Path(tmp))
    except BaseException as exc:
        _discard(tmp)
        raise _naming(exc, path)
    return _publish(tmp, path)


def _discard(tmp: str) -> None:
    if os.path.exists(tmp):
        os.unlink(tmp)


def _publish(tmp: str, path: Path) -> Path:
    """Give a finished temporary file the mode open() would have (mkstemp makes 0600) and rename it
    onto ``path``; on failure it is removed, never left half-named."""
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        _discard(tmp)
        raise
    return path


def write_json(path: str | Path, obj: Any) -> Path:
    return write_atomically(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class OutputError(UsnDrakeError, ValueError):
    """An output path that cannot be used (a file where a folder must go, not writable, ...)."""


def result_command(folder: str | Path) -> str | None:
    """Which ``usn-drake`` command wrote the result folder ``folder`` (None: not a result folder).

    New results say so in ``summary.json`` (``"command"``); older ones are known by their keys.
    Datasets (``dataset.json``) and training runs (``last.pt``) are results too."""
    folder = Path(folder)
    if (folder / "dataset.json").is_file():
        return "data make"
    if (folder / "last.pt").is_file() or (folder / "log.csv").is_file() and (folder / "best.pt").is_file():
        return "train"
    try:
        doc = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict):
        return None
    if isinstance(doc.get("command"), str):
        return doc["command"]
    if "stages_run" in doc:
        return "run"
    if "mean_mesh" in doc and "cloud" in doc:
        return "complete"
    return None


def _inside(path: Path, folder: Path) -> bool:
    path, folder = Path(path).resolve(), Path(folder).resolve()
    return path == folder or folder in path.parents


def check_output_folder(out_dir: str | Path, command: str | None = None, inputs: Iterable[str | Path] = ()
                        ) -> Path:
    """Fail before any work if ``out_dir`` cannot become (or be replaced by) a result folder.

    A result folder is replaced whole, so ``out_dir`` must be new, empty, or an earlier result of
    the same ``command`` (any result when ``command`` is None) holding only the files that result
    wrote (``files_added_to_result``); it must not hold an input."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError(f"{out_dir}: exists and is not a folder")
    for source in inputs:
        if _inside(source, out_dir):
            raise OutputError(f"{out_dir}: holds the input {source}, which replacing the folder would delete; "
                              "choose another output folder")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        found = result_command(out_dir)
        if found is None:
            raise OutputError(f"{out_dir}: is a folder of other files, not a usn-drake result; it would be "
                              "replaced whole, so choose a new or empty folder")
        if command is not None and found != command:
            raise OutputError(f"{out_dir}: holds a `{found}` result, not a `{command}` one; choose another folder")
        added = files_added_to_result(out_dir)
        if added:
            shown = ", ".join(added[:5]) + (f" and {len(added) - 5} more" if len(added) > 5 else "")
            raise OutputError(f"{out_dir}: holds files the earlier `{found}` result did not write ({shown}); "
                              "the folder is replaced whole, so move them out or choose another folder")
    parent = out_dir.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"{out_dir}: {parent} is a file, not a folder")
    if not _can_create_in(parent) or out_dir.is_dir() and not os.access(out_dir, os.W_OK | os.X_OK):
        raise OutputError(f"{out_dir}: cannot write in {parent}")
    return out_dir


FIGURE_SUFFIXES = (".png", ".jpg", ".jpeg", ".svg", ".pdf")


def check_output_file(path: str | Path, suffix: str | tuple[str, ...], option: str = "--out",
                      inputs: Iterable[str | Path] = ()) -> Path:
    """Fail before any work if ``path`` cannot take a file ending in ``suffix``: a folder there,
    another suffix (a figure must never take a data file's place), an input, a result folder's
    own file, or nowhere to write."""
    path = Path(path)
    suffixes = (suffix,) if isinstance(suffix, str) else tuple(suffix)
    if path.suffix.lower() not in suffixes:
        raise OutputError(f"{option} {path}: must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise OutputError(f"{option} {path}: is a folder, not a file")
    for source in inputs:
        if Path(source).exists() and path.resolve() == Path(source).resolve():
            raise OutputError(f"{option} {path}: is also an input; writing it would destroy it")
    owner = result_command(path.parent) if path.parent.is_dir() else None
    if owner is not None:   # it would replace that result's file, or vanish when the folder is re-made
        raise OutputError(f"{option} {path}: is inside a `{owner}` result folder ({path.parent}); "
                          "write it somewhere else")
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"{option} {path}: {parent} is a file, not a folder")
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"{option} {path}: exists and is read-only")
    if not _can_create_in(parent):
        raise OutputError(f"{option} {path}: cannot write in {parent}")
    return path


def _can_create_in(folder: Path) -> bool:
    """Whether a file can be created in ``folder``, by creating (and removing) one: permission bits
    do not tell for root, read-only mounts or pseudo file systems such as /proc."""
    if not os.access(folder, os.W_OK | os.X_OK):
        return False
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".usn-drake-write-check.")
    except OSError:
        return False
    os.close(fd)
    _discard(probe)
    return True


def _files_under(folder: Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file() or p.is_symlink())


def _record_files(folder: Path) -> None:
    """List a finished result's files in its ``summary.json`` (``result_files``), so that a later
    run can tell them from files a user added (``files_added_to_result``)."""
    summary = folder / "summary.json"
    try:
        doc = json.loads(summary.read_text())
    except (OSError, ValueError):
        return
    if isinstance(doc, dict):
        doc["result_files"] = _files_under(folder)
        write_json(summary, doc)


# Files a file browser leaves behind by itself: never a reason to refuse a folder, never kept.
_BROWSER_LITTER = frozenset({".DS_Store", "Thumbs.db", "desktop.ini"})


def files_added_to_result(folder: str | Path) -> list[str]:
    """Files in a result folder that its command did not write (a user's notes, say), which
    replacing the folder would delete. Results made before ``result_files`` was kept list none."""
    folder = Path(folder)
    try:
        written = json.loads((folder / "summary.json").read_text())["result_files"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    if not isinstance(written, list):
        return []
    written = {f for f in written if isinstance(f, str)}
    return [f for f in _files_under(folder) if f not in written and Path(f).name not in _BROWSER_LITTER]


def _keep_added_files(old: Path, new: Path) -> None:
    """Move files someone added to ``old`` while the run was working into ``new`` (a clash with a
    new result file keeps the user's under ``<name>.kept``), so that swapping in ``new`` loses none."""
    for name in files_added_to_result(old):
        target = new / name
        if target.exists():
            target = target.with_name(target.name + ".kept")
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(old / name, target)


class ResultFolder:
    """Build a result folder beside its final place and swap it in at the end.

    ``with ResultFolder(out) as tmp:`` — write everything under ``tmp``; on success the
    folder replaces ``out`` (an old result is moved aside first and then deleted), so a
    killed run leaves either the old complete result or nothing new, never a mix (the two
    renames are the only moment both exist; a leftover ``.<name>.*.tmp`` / ``.old`` sibling is
    never read as a result). ``command`` and ``inputs``: see ``check_output_folder``."""

    def __init__(self, out_dir: str | Path, command: str | None = None, inputs: Iterable[str | Path] = ()):
        self.out_dir = check_output_folder(out_dir, command, inputs)
        self.tmp: Path | None = None

    def __enter__(self) -> Path:
        self.out_dir.parent.mkdir(parents=True, exist_ok=True)
        self._recover()
        self.tmp = Path(tempfile.mkdtemp(dir=self.out_dir.parent, prefix=self._prefix(os.getpid()), suffix=".tmp"))
        os.chmod(self.tmp, 0o777 & ~_umask())
        return self.tmp

    def _prefix(self, pid: int) -> str:
        return f".{self.out_dir.name}.{pid}."

    def _recover(self) -> None:
        """Tidy up after a killed run: its half-built folder goes; an old result it had moved
        aside (killed between the two renames) comes back."""
        import shutil

        for sibling in self.out_dir.parent.glob(f".{glob.escape(self.out_dir.name)}.*"):
            parts = sibling.name[len(self.out_dir.name) + 2:].split(".")
            if len(parts) < 3 or not parts[0].isdigit() or _alive(int(parts[0])) or not sibling.is_dir():
                continue
            if sibling.suffix == ".old" and not self.out_dir.exists():
                os.replace(sibling, self.out_dir)
            elif sibling.suffix in (".tmp", ".old"):
                shutil.rmtree(sibling, ignore_errors=True)

    def __exit__(self, exc_type, exc, tb) -> bool:
        import shutil

        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        _record_files(self.tmp)
        if self.out_dir.is_dir():   # checked before the work; files added since then are kept too
            _keep_added_files(self.out_dir, self.tmp)
        old = None
        if self.out_dir.exists():
            old = Path(tempfile.mkdtemp(dir=self.out_dir.parent, prefix=self._prefix(os.getpid()), suffix=".old"))
            os.rmdir(old)
            os.replace(self.out_dir, old)
        os.replace(self.tmp, self.out_dir)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
