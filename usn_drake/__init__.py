"""Grasping unknown objects under shape uncertainty on Drake (USN, MC-dropout, Barrett, Panda).

Importing the package first turns off NumPy's transparent-huge-page advice
(``NUMPY_MADVISE_HUGEPAGE=0``, NumPy's own switch) unless the user set it: on
kernels whose THP ``defrag`` mode compacts memory on a fault for advised
regions (``madvise``, the Debian and Ubuntu default), a fresh 160 MB array
took 0.9-1.1 s to touch instead of 75 ms, which made the 20 signed-distance
grids of Algorithm 1 4.0 s instead of 1.0 s (measured 2026-12-15, this
project's 2-core machine). It takes effect only if NumPy is not imported yet.
"""

import os

os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")
