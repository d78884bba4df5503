"""A result folder survives its run being killed: SIGINT and SIGKILL of a real
``usn-drake complete`` while it writes (its hidden temporary sibling exists), into a
fresh place and over an older, larger result.

Afterwards the output is the old result byte for byte, or nothing (fresh), never a mix
of new and old files (the old result has more sample meshes than the new run, so a mix
would show stale ``sample_XX.obj``). SIGINT ends with status 130 and one line, no
traceback; after SIGKILL the next run tidies the dead run's hidden folder away.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from usn_drake.cli import main
from usn_drake.fileio import ResultFolder

REPO = Path(__file__).resolve().parents[1]
NEW_SAMPLES, OLD_SAMPLES = 3, 6
TRIES = 4               # the write phase lasts ~1 s; a try whose run ends before the signal is repeated


def _tree(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha1(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())} if folder.exists() \
        else {}


@pytest.fixture(scope="module")
def old_result(tmp_path_factory, can_cloud) -> Path:
    out = tmp_path_factory.mktemp("old") / "result"
    assert main(["complete", "--cloud", str(can_cloud), "--samples", str(OLD_SAMPLES), "--no-plot",
                 "--out", str(out)]) == 0
    return out


def _kill_while_writing(cloud: Path, out: Path, sig: int) -> subprocess.CompletedProcess | None:
    """Run `complete` into ``out`` and send ``sig`` once its temporary folder exists; None when the
    run finished before the signal could land."""
    # SIGINT back to its default in the child: a suite started in the background by a shell
    # without job control inherits SIGINT ignored, and Python then never installs its handler.
    proc = subprocess.Popen([sys.executable, "-m", "usn_drake.cli", "complete", "--cloud", str(cloud),
                             "--samples", str(NEW_SAMPLES), "--out", str(out)], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    prefix = f".{out.name}.{proc.pid}."
    sent = False
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline:
        if any(n.startswith(prefix) and n.endswith(".tmp") for n in os.listdir(out.parent)):
            time.sleep(0.05)            # let it write a file or two first
            proc.send_signal(sig)
            sent = True
            break
        time.sleep(0.002)
    stdout, stderr = proc.communicate(timeout=120)
    if not sent or proc.returncode == 0:
        return None
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def _tidy(out: Path) -> None:
    """What the next run of ``out`` does first (here with nothing to write)."""
    with pytest.raises(RuntimeError):
        with ResultFolder(out, command="complete"):
            raise RuntimeError("nothing to write")


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
@pytest.mark.parametrize("over_old", [False, True], ids=["fresh", "over-old"])
def test_a_killed_run_leaves_the_old_result_or_nothing(tmp_path, can_cloud, old_result, sig, over_old):
    for _ in range(TRIES):
        work = tmp_path / f"try{_}"
        work.mkdir()
        out = work / "result"
        if over_old:
            os.system(f"cp -r '{old_result}' '{out}'")
        before = _tree(out)
        done = _kill_while_writing(can_cloud, out, sig)
        if done is not None:
            break
    else:
        pytest.fail(f"the signal never landed during the write in {TRIES} tries")

    if sig == signal.SIGINT:
        assert done.returncode == 130, done.stderr
        assert "Traceback" not in done.stderr
        assert done.stderr.strip().splitlines()[-1] == "usn-drake: interrupted"
        assert len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert sorted(os.listdir(work)) == (["result"] if over_old else [])    # the half-built folder went
    else:
        assert done.returncode == -signal.SIGKILL
        leftovers = [n for n in os.listdir(work) if n != "result"]
        assert all(n.startswith(".result.") for n in leftovers), leftovers     # hidden, never the result
        _tidy(out)
        assert sorted(os.listdir(work)) == (["result"] if over_old else [])
    assert _tree(out) == before                        # the old result byte for byte, or still nothing
    if over_old:
        assert len([n for n in before if n.startswith("sample_")]) == OLD_SAMPLES


def test_a_file_system_error_mid_command_is_one_line_not_a_traceback(monkeypatch, capsys):
    """The disk filling (or a mount going read-only) after the up-front checks: exit 1 with the
    file and the system's reason, no traceback."""
    import usn_drake.cli as cli

    def full_disk(args):
        raise OSError(28, "No space left on device", "/data/runs/default/grasps.json")

    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    parser.set_defaults(func=full_disk)
    for action in parser._subparsers._group_actions[0].choices.values():
        action.set_defaults(func=full_disk)
    assert main(["objects"]) == 1
    err = capsys.readouterr().err
    assert err.strip() == ("usn-drake: error: /data/runs/default/grasps.json: No space left on device (OSError; "
                           "USN_DRAKE_TRACEBACK=1 shows where)")
    monkeypatch.setenv("USN_DRAKE_TRACEBACK", "1")
    with pytest.raises(OSError):
        main(["objects"])


def test_a_full_disk_names_the_file_it_was_writing(tmp_path):
    """The system's own error for a full disk names no file (measured: writing /dev/full)."""
    from usn_drake.fileio import write_atomically, write_json, write_with

    def full(f):
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError) as info:
        write_with(tmp_path / "grasps.json", full)
    assert info.value.errno == 28 and info.value.filename == str(tmp_path / "grasps.json")
    assert list(tmp_path.iterdir()) == []    # and no temporary file is left
    write_json(tmp_path / "ok.json", {"a": 1})
    write_atomically(tmp_path / "ok.txt", "fine")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.json", "ok.txt"]


def test_ctrl_c_inside_a_compiled_kernel_is_still_an_interrupt(monkeypatch, capsys):
    """numba hands a KeyboardInterrupt raised in its kernels back as a SystemError; the command
    line still says `interrupted` and exits 130, and any other SystemError is not swallowed."""
    import usn_drake.cli as cli

    def ranking_interrupted(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise SystemError("CPUDispatcher(<function approach>) returned a result with an exception set")

    monkeypatch.setattr("usn_drake.commands.objects._cmd_objects", ranking_interrupted)
    assert cli.main(["objects"]) == 130
    assert capsys.readouterr().err.strip() == "usn-drake: interrupted"

    def broken(args):
        raise SystemError("a real one")

    monkeypatch.setattr("usn_drake.commands.objects._cmd_objects", broken)
    with pytest.raises(SystemError, match="a real one"):
        cli.main(["objects"])
