"""Process-wide switches a command sets before it works, never the package's import.

NumPy's transparent-huge-page advice goes off (``NUMPY_MADVISE_HUGEPAGE=0``, NumPy's own switch)
unless the user set it: on kernels whose THP ``defrag`` mode compacts memory on a fault for
advised regions (``madvise``, the Debian and Ubuntu default), a fresh 160 MB array took 0.9-1.1 s
to touch instead of 75 ms, which made the 20 signed-distance grids of Algorithm 1 4.0 s instead
of 1.0 s on a 2-core machine. The environment variable reaches the processes this one starts
(experiment workers, the planning worker, rollout processes), which read it when they import
NumPy; in this process NumPy may be imported already, so its runtime switch is set too.
"""

from __future__ import annotations

import os
import sys

HUGEPAGE_SWITCH = "NUMPY_MADVISE_HUGEPAGE"


def apply_process_settings() -> None:
    """Turn NumPy's huge-page advice off here and in child processes, unless the user chose."""
    if HUGEPAGE_SWITCH in os.environ:
        return
    os.environ[HUGEPAGE_SWITCH] = "0"
    if "numpy" in sys.modules:
        try:
            from numpy._core.multiarray import _set_madvise_hugepage
        except ImportError:   # another NumPy layout: the environment variable is all there is
            return
        _set_madvise_hugepage(False)
