"""``usn-drake bench`` with no name: every benchmark in turn, into one JSON."""

from __future__ import annotations

import time
from pathlib import Path

from usn_drake.app.machine import machine_info
from usn_drake.benchmarks import BENCHMARKS
from usn_drake.benchmarks.common import versions
from usn_drake.benchmarks.completion import bench_completion
from usn_drake.benchmarks.data import bench_data
from usn_drake.benchmarks.grasping import bench_grasping
from usn_drake.benchmarks.hardware import bench_hardware
from usn_drake.benchmarks.meshing import bench_meshing
from usn_drake.benchmarks.station import bench_station
from usn_drake.benchmarks.trial import bench_trial


def bench_all(scenario: Path, repeats: int = 5, sweep: bool = True, fidelity_objects: tuple[str, ...] | None = None,
              fidelity_poses: int | None = None, workers: int = 1, progress=None) -> dict:
    """Every benchmark in turn (``usn-drake bench`` with no name), into one JSON: the machine, the
    versions, each benchmark's figures and wall time. One that fails is recorded with its error and
    the others still run."""
    say = progress or (lambda message: None)
    runs = {
        "station": lambda: bench_station(scenario, repeats=repeats),
        "data": bench_data,
        "meshing": lambda: bench_meshing(repeats=repeats),
        "completion": lambda: bench_completion(repeats=repeats),
        "grasping": lambda: bench_grasping(repeats=repeats),
        "trial": lambda: bench_trial(scenario, sweep=sweep, progress=progress is not None),
        "hardware": lambda: bench_hardware(scenario),
    }

    def fidelity():
        from usn_drake.benchmarks.fidelity import DEFAULT_OBJECTS, DEFAULT_POSES, bench_fidelity

        return bench_fidelity(fidelity_objects or DEFAULT_OBJECTS, poses=fidelity_poses or DEFAULT_POSES,
                              workers=workers, progress=progress)

    runs["fidelity"] = fidelity
    results, walls, t0 = {}, {}, time.perf_counter()
    for name in BENCHMARKS:
        say(f"bench {name} ...")
        t = time.perf_counter()
        try:
            results[name] = runs[name]()
        except Exception as exc:   # recorded; the other benchmarks still run
            results[name] = {"benchmark": name, "error": f"{type(exc).__name__}: {exc}"}
        walls[name] = round(time.perf_counter() - t, 1)
        say(f"bench {name}: {walls[name]} s")
    return {"benchmark": "all", "benchmarks": list(BENCHMARKS), "results": results, "wall_s": walls,
            "total_wall_s": round(time.perf_counter() - t0, 1), "versions": versions(), "machine": machine_info()}
