"""``bench data``: dataset generation throughput with every core."""

from __future__ import annotations

import time
from pathlib import Path

from usn_drake.app.machine import machine_info


def bench_data(workers: int | None = None, examples_per_family: int = 24) -> dict:
    """Dataset generation throughput (examples/s) with every core, into a temporary folder."""
    import os
    import tempfile

    from usn_drake.data.dataset import DatasetSpec, build_dataset

    spec = DatasetSpec(procedural_per_family=4, procedural_holdout_per_family=0, use_ycb=True,
                       views_train=max(1, examples_per_family // 4), views_holdout_view=0, views_holdout_model=0,
                       shard_size=128)
    workers = workers or len(os.sched_getaffinity(0))
    with tempfile.TemporaryDirectory() as tmp:
        # Warm the caches (cleaned YCB meshes) so the number is the steady state.
        from usn_drake.data import catalog

        for name in spec.models("train"):
            catalog.load_object(name)
        t = time.perf_counter()
        manifest = build_dataset(Path(tmp) / "ds", spec, splits=("train",), workers=workers, progress=False)
        wall = time.perf_counter() - t
    n = manifest["splits"]["train"]["examples"]
    rate = n / wall
    return {"benchmark": "data", "examples": n, "workers": workers, "wall_s": round(wall, 3),
            "examples_per_s": round(rate, 1), "target_examples_per_s": 30.0, "meets_target": rate >= 30.0,
            "machine": machine_info()}
