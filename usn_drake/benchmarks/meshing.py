"""``bench meshing``: milliseconds to mesh one probability grid."""

from __future__ import annotations

import time

from usn_drake.app.machine import machine_info


def bench_meshing(repeats: int = 5) -> dict:
    """Milliseconds to mesh one 40^3 probability grid (target grids of real objects, blurred
    like a network's output), with and without observed points."""
    import numpy as np
    from scipy import ndimage

    from usn_drake.data import catalog
    from usn_drake.data.dataset import DatasetSpec, make_example
    from usn_drake.geometry.meshing import grid_to_mesh

    spec = DatasetSpec()
    cases = []
    rng = np.random.default_rng(0)
    for name in ("006_mustard_bottle", "025_mug", "proc_bowl_0", "proc_superquadric_1", "proc_box_2"):
        ex = make_example(catalog.load_object(name), rng, spec)
        prob = ndimage.gaussian_filter(ex.targets.astype(np.float32), 1.0)
        cases.append((name, prob, ex.frame, ex.points_W))
    grid_to_mesh(cases[0][1], cases[0][2])  # warm-up
    per_case = {}
    for name, prob, frame, points in cases:
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            grid_to_mesh(prob, frame, observed_points_W=points)
            times.append(time.perf_counter() - t)
        per_case[name] = round(1000 * min(times), 2)
    worst = max(per_case.values())
    return {"benchmark": "meshing", "ms_per_grid": per_case, "worst_ms": worst, "target_ms": 50.0,
            "meets_target": worst < 50.0, "machine": machine_info()}
