"""Compile the grasping kernels ahead of their first use: ``python -m usn_drake.grasping.compile``.

numba compiles them on first call (about a minute here) and caches the machine
code next to the sources, so the set-up script runs this once and later runs
start at once. Run again after editing a kernel, or let the first call do it.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import trimesh

KERNEL_MODULES = ("closure_kernels", "distance_kernels", "wrench_space")


def stale_kernel_modules(here: Path | None = None) -> list[str]:
    """The kernel modules numba will compile on their first call in this process: no cached
    index beside the source (in ``here``, default this package), or only ones older than it (the
    source was edited since). Empty when the cache folder cannot be written (numba then caches
    elsewhere: no telling)."""
    import os

    here = Path(here) if here is not None else Path(__file__).resolve().parent
    cache = here / "__pycache__"
    if cache.is_dir() and not os.access(cache, os.W_OK) or not cache.is_dir() and not os.access(here, os.W_OK):
        return []
    stale = []
    for name in KERNEL_MODULES:
        indices = list(cache.glob(f"{name}.*.nbi")) if cache.is_dir() else []
        if not indices or max(i.stat().st_mtime for i in indices) < (here / f"{name}.py").stat().st_mtime:
            stale.append(name)
    return stale


def warm_up() -> float:
    """Plan one grasp on a small sphere (closure, the epsilon bounds, epsilon and volume): that
    compiles every kernel."""
    from usn_drake.grasping.candidates import Candidates, palm_pose
    from usn_drake.grasping.planner import plan_grasps
    from usn_drake.grasping.sdf import sdf_from_mesh

    t = time.perf_counter()
    sdf = sdf_from_mesh(trimesh.creation.icosphere(subdivisions=2, radius=0.04), voxel_size=0.004)
    X = palm_pose(np.array([-0.2, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), 0.0)
    plan_grasps(sdf, sdf, Candidates(X[None], np.array([0.5])), top=1)
    return time.perf_counter() - t


if __name__ == "__main__":
    print(f"setup: grasp kernels ready ({warm_up():.1f} s; compiled once, then cached)")
