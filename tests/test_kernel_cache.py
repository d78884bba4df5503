"""The note that numba is about to compile the grasp kernels (a first run that does not look hung)."""

from __future__ import annotations

import os

from usn_drake.grasping.compile import KERNEL_MODULES, stale_kernel_modules


def _package(tmp_path, cached: dict[str, float]):
    """A package folder with the kernel sources at mtime 1000 and an index per module at the
    mtime given (none for a module left out)."""
    for name in KERNEL_MODULES:
        src = tmp_path / f"{name}.py"
        src.write_text("# kernel\n")
        os.utime(src, (1000, 1000))
    (tmp_path / "__pycache__").mkdir()
    for name, mtime in cached.items():
        index = tmp_path / "__pycache__" / f"{name}.kernel-10.py311.nbi"
        index.write_bytes(b"")
        os.utime(index, (mtime, mtime))
    return tmp_path


def test_modules_with_no_index_or_an_older_one_are_stale(tmp_path):
    here = _package(tmp_path, {"closure_kernels": 2000, "wrench_space": 500})
    assert stale_kernel_modules(here) == ["distance_kernels", "wrench_space"]
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    assert stale_kernel_modules(_package(fresh, {})) == list(KERNEL_MODULES)   # a new clone: nothing cached


def test_all_cached_is_quiet(tmp_path, monkeypatch, capsys):
    from usn_drake.app import kernel_cache
    from usn_drake.grasping import compile as kernels

    here = _package(tmp_path, {name: 2000 for name in KERNEL_MODULES})
    assert stale_kernel_modules(here) == []
    monkeypatch.setattr(kernels, "stale_kernel_modules", lambda: [])
    kernel_cache.note_kernel_compile()
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(kernels, "stale_kernel_modules", lambda: ["wrench_space"])
    kernel_cache.note_kernel_compile()
    assert "compiling the grasp kernels (wrench_space)" in capsys.readouterr().err


def test_this_checkout_says_which_are_stale_without_error():
    assert set(stale_kernel_modules()) <= set(KERNEL_MODULES)
