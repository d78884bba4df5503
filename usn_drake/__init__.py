"""Grasping unknown objects under shape uncertainty on Drake (USN, MC-dropout, Barrett, Panda).

Importing the package first turns off NumPy's transparent-huge-page advice
(``NUMPY_MADVISE_HUGEPAGE=0``, NumPy's own switch) unless the user set it: on
kernels whose THP ``defrag`` mode compacts memory on a fault for advised
regions (``madvise``, the Debian and Ubuntu default), a fresh 160 MB array
took 0.9-1.1 s to touch instead of 75 ms, which made the 20 signed-distance
grids of Algorithm 1 4.0 s instead of 1.0 s (on this project's 2-core
machine). NumPy reads that switch when it is imported; if a script imported
NumPy first, the same setting is made through NumPy's own runtime switch instead.
"""

import os
import sys

_USER_CHOSE_HUGEPAGES = "NUMPY_MADVISE_HUGEPAGE" in os.environ
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")
if "numpy" in sys.modules and not _USER_CHOSE_HUGEPAGES:
    try:
        from numpy._core.multiarray import _set_madvise_hugepage
    except ImportError:   # another NumPy layout: the environment variable is all there is
        pass
    else:
        _set_madvise_hugepage(False)
