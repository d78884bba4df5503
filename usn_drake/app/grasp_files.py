"""``usn-drake grasp`` and ``usn-drake quality``: files in, grasps.json out."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import trimesh

from usn_drake.errors import GraspFileError  # noqa: F401 (re-exported)
from usn_drake.fileio import write_json
from usn_drake.grasping.candidates import Candidates
from usn_drake.grasping.closure import close_hand
from usn_drake.grasping.grasp import Grasp
from usn_drake.grasping.planner import (DEFAULT_TOP, anneal_candidates, default_candidates, plan_grasps,
                                        score_closures)
from usn_drake.grasping.sdf import occupied_bounds, sdf_from_mesh, sdf_from_probability_grids


def plan_from_cloud(cloud_path: Path, out: Path, samples: int = 20, candidates: int = 600, metric: str = "epsilon",
                    method: str = "usn", planner: str = "uniform", seed: int = 0, mu: float = 1.0,
                    checkpoint: Path | None = None, top: int | None = DEFAULT_TOP, plot: bool = True) -> dict:
    from usn_drake.completion.sampler import ShapeCompleter
    from usn_drake.geometry.cloud_io import read_cloud

    t0 = time.perf_counter()
    timings = {}
    cloud = read_cloud(cloud_path)
    completer = ShapeCompleter.from_checkpoint(method, checkpoint)
    completion = completer.complete(cloud.points, cloud.X_WC[:3, :3], n_samples=samples, seed=seed)
    timings["completion"] = time.perf_counter() - t0
    t = time.perf_counter()
    mean_sdf = sdf_from_probability_grids(completion.mean, completion.frame, observed_points_W=cloud.points)
    sample_sdf = sdf_from_probability_grids(completion.samples, completion.frame, observed_points_W=cloud.points)
    timings["signed_distance"] = time.perf_counter() - t
    # "Up": world z for a world-frame cloud (and keep the palm 3 cm above the table); -y for a camera frame.
    if cloud.frame == "world":
        up, min_height = np.array([0.0, 0.0, 1.0]), float(cloud.points[:, 2].min()) + 0.03
    else:
        up, min_height = np.array([0.0, -1.0, 0.0]), None
    bounds = occupied_bounds(mean_sdf)
    t = time.perf_counter()
    if planner == "uniform":
        cands = default_candidates(bounds, candidates, min_height=min_height, up=up)
    elif planner == "anneal":
        cands = anneal_candidates(mean_sdf, bounds, chains=max(4, candidates // 20), metric=metric, mu=mu,
                                  seed=seed, min_height=min_height, up=up)
    else:
        raise ValueError(f"unknown planner {planner!r} (uniform or anneal)")
    timings["candidates"] = time.perf_counter() - t
    result = plan_grasps(mean_sdf, sample_sdf, cands, metric=metric, mu=mu, top=top)
    timings.update(result.timings)
    timings["total"] = time.perf_counter() - t0
    doc = {"grasps": [g.to_json() for g in result.grasps], "timings": {k: round(v, 4) for k, v in timings.items()},
           "cloud": str(cloud_path), "frame": cloud.frame, "method": method, "samples": int(len(completion.samples)),
           "metric": metric, "mu": mu, "planner": planner, "candidates": len(cands), "reached": result.reached,
           "seed": seed,
           "pairs_scored_per_s": round(len(cands) * len(completion.samples) /
                                       max(timings["closure"] + timings["quality"], 1e-9), 1)}
    write_json(out, doc)
    if plot:
        from usn_drake.app.plots import save_grasp_figure

        save_grasp_figure(Path(out).with_suffix(".png"), result.grasps, cloud.points, metric,
                          f"{Path(cloud_path).name}: {len(result.grasps)} of {result.reached} grasps, "
                          f"{len(completion.samples)} {method} samples")
    return doc


def read_grasps(path: Path) -> list[Grasp]:
    """The grasps of a grasps.json file, best first; GraspFileError names the file and the grasp at fault."""
    if not Path(path).is_file():
        raise GraspFileError(f"{path}: grasps file not found")
    try:
        doc = json.loads(Path(path).read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise GraspFileError(f"{path}: not a grasps file ({type(exc).__name__}: {exc})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("grasps"), list):
        raise GraspFileError(f"{path}: not a grasps file (needs a \"grasps\" list)")
    grasps = []
    for i, g in enumerate(doc["grasps"]):
        try:
            # A hand-written grasp without a rank takes its place in the file.
            grasps.append(Grasp.from_json({"rank": i, **g} if isinstance(g, dict) else g))
        except ValueError as exc:
            raise GraspFileError(f"{path}: grasps[{i}]: {exc}") from None
    return grasps


def score_on_mesh(mesh_path: Path, grasps_path: Path, mu: float = 1.0, out: Path | None = None) -> dict:
    """Close the given grasps on a mesh (e.g. the ground truth) with the same closure; epsilon and volume."""
    grasps = read_grasps(grasps_path)
    try:
        mesh = trimesh.load_mesh(mesh_path, force="mesh")
    except Exception as exc:
        raise GraspFileError(f"{mesh_path}: cannot read mesh ({exc})") from None
    if len(mesh.faces) == 0:
        raise GraspFileError(f"{mesh_path}: empty mesh")
    t = time.perf_counter()
    sdf = sdf_from_mesh(mesh)
    # Aim at the planned contact pose: the closure starts 20 cm behind it.
    cands = Candidates(np.array([g.X_WP for g in grasps], float).reshape(-1, 4, 4),
                       np.array([g.spread for g in grasps], float))
    closure = close_hand(cands.X_WP, cands.spread, sdf)
    scores = score_closures(closure, sdf, mu)
    rows = [{"rank": g.rank, "epsilon": float(scores.epsilon[i, 0]), "volume": float(scores.volume[i, 0]),
             "planned_mean_epsilon": g.mean_epsilon if len(g.epsilon) else None,
             "planned_mean_volume": g.mean_volume if len(g.volume) else None,
             "reached": bool(closure.touched[i, 0])} for i, g in enumerate(grasps)]
    doc = {"mesh": str(mesh_path), "grasps": str(grasps_path), "mu": mu, "results": rows,
           "timings": {"total": round(time.perf_counter() - t, 4)}}
    if out is not None:
        write_json(out, doc)
    return doc
