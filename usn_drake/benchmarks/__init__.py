"""The benchmarks behind ``usn-drake bench``: one module per benchmark (``fidelity`` a package),
each returning one JSON-ready dict with the machine noted; and ``page_check``, which tells a
saved Meshcat page with a scene in it from an empty one.

Timing targets live here, never in unit tests: these machines are shared and
noisy, so compare numbers from one run.
"""

# In the order `usn-drake bench` with no name runs them.
BENCHMARKS = ("station", "data", "meshing", "completion", "grasping", "trial", "fidelity", "hardware")
