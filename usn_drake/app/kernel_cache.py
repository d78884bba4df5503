"""A note before numba compiles the grasp kernels, so a first run does not look hung."""

from __future__ import annotations

import sys


def note_kernel_compile() -> None:
    """Say so on stderr when numba is about to compile the grasp kernels (1-3 min, once): the first
    run after installing or editing them."""
    from usn_drake.grasping.compile import stale_kernel_modules

    stale = stale_kernel_modules()
    if stale:
        print(f"usn-drake: note: compiling the grasp kernels ({', '.join(stale)}): their first use after installing "
              "or editing them takes 1-3 min, then they are cached (`python -m usn_drake.grasping.compile` does it "
              "ahead)", file=sys.stderr, flush=True)
