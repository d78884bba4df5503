"""``usn-drake complete``: one cloud file in, sampled shapes, mean, uncertainty and meshes out.

Everything is checked before the network runs: the cloud (``geometry.cloud_io``), the
checkpoint, the memory the request needs, and the output folder, which must be new,
empty or an earlier ``complete`` result, and must not hold the inputs. The result is
built in a hidden sibling folder and swapped in whole (``fileio.ResultFolder``): a
killed run leaves the old result or nothing new, and a re-run with fewer samples
leaves no stale ``sample_XX.obj``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from usn_drake.errors import RequestError
from usn_drake.fileio import OutputError, ResultFolder, write_atomically, write_json, write_with

# Peak memory, measured with ru_maxrss on the CPU (usn.pt, a 3 k-point can cloud):
# `complete` 375 MB at 1 sample, 516 MB at 32 (~4.5 MB a sample, meshes made one by one);
# `grasp` 474 MB at 1 sample and 50 candidates, 813 MB at 16 (~23 MB a sample: the 80^3
# signed-distance volume and its gradient), 600 MB at 4 samples x 600 candidates (~25 kB a pair).
# The estimates below round those up.
BASE_BYTES = 500e6
COMPLETE_BYTES_PER_SAMPLE = 8e6
GRASP_BYTES_PER_SAMPLE = 30e6
GRASP_BYTES_PER_PAIR = 40e3
MEMORY_LIMIT = 8 * 2 ** 30
MAX_SEED = 2 ** 32 - 1


def memory_limit() -> float:
    """Bytes a request may need: 8 GiB, or 80 % of the machine's memory when that is less."""
    try:
        physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        physical = MEMORY_LIMIT
    return min(MEMORY_LIMIT, 0.8 * physical)


def check_request(samples: int, seed: int, candidates: int | None = None,
                  names: tuple[str, str, str] = ("--samples", "--seed", "--candidates")) -> float:
    """Refuse a seed out of range or a request whose estimated peak memory is over ``memory_limit``;
    returns the estimate in bytes. ``names``: what the message calls the three values."""
    if not 0 <= seed <= MAX_SEED:
        raise RequestError(f"{names[1]} {seed}: must be in [0, {MAX_SEED}]")
    if samples < 1:
        raise RequestError(f"{names[0]} {samples}: must be at least 1")
    if candidates is None:
        need = BASE_BYTES + COMPLETE_BYTES_PER_SAMPLE * samples
        what = f"{names[0]} {samples}"
    else:
        if candidates < 1:
            raise RequestError(f"{names[2]} {candidates}: must be at least 1")
        need = BASE_BYTES + GRASP_BYTES_PER_SAMPLE * samples + GRASP_BYTES_PER_PAIR * samples * candidates
        what = f"{names[0]} {samples} with {names[2]} {candidates}"
    limit = memory_limit()
    if need > limit:
        raise RequestError(f"{what} would need about {need / 2 ** 30:.1f} GiB of memory (limit "
                           f"{limit / 2 ** 30:.1f} GiB); ask for fewer")
    return need


def load_completer(method: str, checkpoint: Path | None):
    """The network for ``method``, from ``checkpoint`` or the shipped one (CheckpointError names the file)."""
    from usn_drake.completion.sampler import ShapeCompleter

    return ShapeCompleter.from_checkpoint(method, checkpoint)


def complete_file(cloud_path: Path, out_dir: Path, samples: int = 20, method: str = "usn", seed: int = 0,
                  checkpoint: Path | None = None, sample_meshes: bool = True, plot: bool = True) -> dict:
    """Complete one cloud file into the result folder ``out_dir``; returns its summary."""
    from usn_drake.app.machine import machine_info
    from usn_drake.completion.sampler import completion_meshes
    from usn_drake.geometry.cloud_io import read_cloud

    t_start = time.perf_counter()
    cloud_path, out_dir = Path(cloud_path), Path(out_dir)
    check_request(samples if method == "usn" else 1, seed)     # sn and va draw one shape
    inputs = [cloud_path] + ([Path(checkpoint)] if checkpoint else [])
    folder = ResultFolder(out_dir, command="complete", inputs=inputs)    # checked before any work
    timings: dict[str, float] = {}
    t = time.perf_counter()
    cloud = read_cloud(cloud_path)
    completer = load_completer(method, checkpoint)
    timings["load"] = time.perf_counter() - t
    completion = completer.complete(cloud.points, cloud.X_WC[:3, :3], n_samples=samples, seed=seed)
    mean_mesh, sample_list = completion_meshes(completion, cloud.points, per_sample=sample_meshes)
    timings.update(completion.timings)
    timings["completion_and_meshes"] = timings["voxelize"] + timings["forward"] + timings["meshing"]

    with folder as work:
        t = time.perf_counter()
        files = {"mean_mesh": "mean.obj"}
        write_atomically(work / "mean.obj", mean_mesh.export(file_type="obj"))
        for i, mesh in enumerate(sample_list):
            write_atomically(work / f"sample_{i:02d}.obj", mesh.export(file_type="obj"))
        if sample_list:
            files["sample_meshes"] = [f"sample_{i:02d}.obj" for i in range(len(sample_list))]
        write_with(work / "grids.npz", lambda f: np.savez_compressed(
            f, input=completion.input_grid, samples=completion.samples.astype(np.float16), mean=completion.mean,
            variance=completion.variance, frame=completion.frame.as_array(), X_WC=cloud.X_WC))
        files["grids"] = "grids.npz"
        timings["write"] = time.perf_counter() - t
        if plot:
            from usn_drake.app.plots import save_uncertainty_figure

            t = time.perf_counter()
            save_uncertainty_figure(work / "uncertainty.png", completion.input_grid, completion.mean,
                                    completion.variance,
                                    f"{cloud_path.name}: {method}, {len(completion.samples)} samples")
            files["figure"] = "uncertainty.png"
            timings["figure"] = time.perf_counter() - t
        timings["total"] = time.perf_counter() - t_start
        summary = {
            "command": "complete",
            "cloud": str(cloud_path), "frame": cloud.frame, "points": int(len(cloud.points)),
            "dropped_nonfinite": cloud.dropped, "points_outside_grid": completion.points_outside,
            "method": method, "checkpoint": str(completer.checkpoint), "samples": int(len(completion.samples)),
            "seed": seed, "grid": {"size": completion.frame.size, "voxel_size": completion.frame.voxel_size,
                                   "X_WG": completion.frame.X_WG().tolist()},
            "mean_mesh": {"vertices": int(len(mean_mesh.vertices)), "watertight": bool(mean_mesh.is_watertight),
                          "volume": float(mean_mesh.volume) if mean_mesh.is_watertight else None},
            "mean_variance": float(completion.variance.mean()),
            "files": files, "machine": machine_info(), "timings": {k: round(v, 4) for k, v in timings.items()},
        }
        write_json(work / "summary.json", summary)
    return summary


__all__ = ["OutputError", "RequestError", "check_request", "complete_file", "load_completer", "memory_limit"]
