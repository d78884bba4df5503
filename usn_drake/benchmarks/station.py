"""``bench station``: how long a fresh process takes to import, build the station, render once
and cut out the object cloud."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from usn_drake.app.machine import machine_info

_STATION_WORKER = r"""
import json, sys, time
t0 = time.perf_counter()
from pathlib import Path
import numpy as np
from usn_drake.station.scenario import load_scenario
from usn_drake.station.builder import build_station
t_import = time.perf_counter() - t0
t = time.perf_counter()
path = Path(sys.argv[1])
scenario = load_scenario(path)
station = build_station(scenario, path)
context = station.diagram.CreateDefaultContext()
for name, driver in scenario.model_drivers.items():
    port = station.diagram.GetInputPort(name + (".position" if type(driver).__name__ == "PandaDriver" else ".command"))
    port.FixValue(context, np.asarray(driver.initial_position) if hasattr(driver, "initial_position") else np.zeros(4))
t_build = time.perf_counter() - t
t = time.perf_counter()
cam = scenario.perception.camera
station.diagram.GetOutputPort(cam + ".depth_image").Eval(context)
t_render = time.perf_counter() - t
t = time.perf_counter()
n = station.diagram.GetOutputPort("object_cloud").Eval(context).size()
t_cloud = time.perf_counter() - t
print(json.dumps({"import": t_import, "build": t_build, "first_render": t_render, "object_cloud": t_cloud,
                  "points": n}))
"""


def bench_station(scenario: Path, repeats: int = 3) -> dict:
    """Fresh-process wall time of imports + station build + one render + the object cloud.

    The first repeat may also fill the object cache (convex decomposition); it is
    reported separately and the best of the rest is the headline number."""
    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", _STATION_WORKER, str(scenario)], capture_output=True,
                              text=True, check=False)
        wall = time.perf_counter() - t
        if proc.returncode != 0:
            raise RuntimeError(f"station benchmark failed:\n{proc.stderr[-2000:]}")
        stages = json.loads(proc.stdout.strip().splitlines()[-1])
        runs.append({"wall_s": round(wall, 3), **{k: round(v, 4) if isinstance(v, float) else v
                                                  for k, v in stages.items()}})
    best = min(runs[1:] or runs, key=lambda r: r["wall_s"])
    return {"benchmark": "station", "scenario": str(scenario), "target_s": 10.0,
            "best_wall_s": best["wall_s"], "meets_target": best["wall_s"] < 10.0,
            "runs": runs, "machine": machine_info()}
