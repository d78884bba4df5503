"""``usn-drake complete``: one cloud file in, sampled shapes, mean, uncertainty and meshes out."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from usn_drake.completion.sampler import ShapeCompleter, completion_meshes
from usn_drake.fileio import write_atomically, write_json, write_with
from usn_drake.geometry.cloud_io import read_cloud


def complete_file(cloud_path: Path, out_dir: Path, samples: int = 20, method: str = "usn", seed: int = 0,
                  checkpoint: Path | None = None, sample_meshes: bool = True, plot: bool = True) -> dict:
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    t = time.perf_counter()
    cloud = read_cloud(cloud_path)
    completer = ShapeCompleter.from_checkpoint(method, checkpoint)
    timings["load"] = time.perf_counter() - t
    completion = completer.complete(cloud.points, cloud.X_WC[:3, :3], n_samples=samples, seed=seed)
    mean_mesh, sample_list = completion_meshes(completion, cloud.points, per_sample=sample_meshes)
    timings.update(completion.timings)
    timings["completion_and_meshes"] = timings["voxelize"] + timings["forward"] + timings["meshing"]

    t = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {"mean_mesh": "mean.obj"}
    write_atomically(out_dir / "mean.obj", mean_mesh.export(file_type="obj"))
    for i, mesh in enumerate(sample_list):
        write_atomically(out_dir / f"sample_{i:02d}.obj", mesh.export(file_type="obj"))
    if sample_list:
        files["sample_meshes"] = [f"sample_{i:02d}.obj" for i in range(len(sample_list))]
    write_with(out_dir / "grids.npz", lambda f: np.savez_compressed(
        f, input=completion.input_grid, samples=completion.samples.astype(np.float16), mean=completion.mean,
        variance=completion.variance, frame=completion.frame.as_array(), X_WC=cloud.X_WC))
    files["grids"] = "grids.npz"
    timings["write"] = time.perf_counter() - t
    if plot:
        from usn_drake.app.plots import save_uncertainty_figure

        t = time.perf_counter()
        save_uncertainty_figure(out_dir / "uncertainty.png", completion.input_grid, completion.mean,
                                completion.variance, f"{cloud_path.name}: {method}, {len(completion.samples)} samples")
        files["figure"] = "uncertainty.png"
        timings["figure"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t_start
    summary = {
        "cloud": str(cloud_path), "frame": cloud.frame, "points": int(len(cloud.points)),
        "dropped_nonfinite": cloud.dropped, "points_outside_grid": completion.points_outside,
        "method": method, "checkpoint": str(completer.checkpoint), "samples": int(len(completion.samples)),
        "seed": seed, "grid": {"size": completion.frame.size, "voxel_size": completion.frame.voxel_size,
                               "X_WG": completion.frame.X_WG().tolist()},
        "mean_mesh": {"vertices": int(len(mean_mesh.vertices)), "watertight": bool(mean_mesh.is_watertight),
                      "volume": float(mean_mesh.volume) if mean_mesh.is_watertight else None},
        "mean_variance": float(completion.variance.mean()),
        "files": files, "timings": {k: round(v, 4) for k, v in timings.items()},
    }
    write_json(out_dir / "summary.json", summary)
    return summary
