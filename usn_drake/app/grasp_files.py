"""``usn-drake grasp`` and ``usn-drake quality``: files in, grasps.json out.

Inputs and outputs are checked before any work: the cloud (``geometry.cloud_io``), the
request's memory (``complete_files.check_request``), grasp files (finite, rigid palm
poses; at least one grasp), meshes (metres, watertight), and the output, which must be a
``.json`` that is no input and lies in no result folder. The figure goes beside it as
``.png`` and never takes its place; both are written to temporary files and renamed
into place at the end, so a kill leaves the old pair or the new one.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import trimesh

from usn_drake.app.complete_files import check_request, load_completer, memory_limit
from usn_drake.errors import GraspFileError  # noqa: F401 (re-exported)
from usn_drake.fileio import check_output_file, write_figure, write_json
from usn_drake.grasping.candidates import DEFAULT_APPROACH_POINTS, DEFAULT_CANDIDATES, Candidates, candidate_budget
from usn_drake.grasping.closure import close_hand
from usn_drake.grasping.grasp import Grasp
from usn_drake.grasping.mesh_contacts import contacts_on_mesh
from usn_drake.grasping.planner import DEFAULT_TOP, anneal_candidates, default_candidates, plan_grasps, score_closures
from usn_drake.grasping.robust import sdfs_from_samples
from usn_drake.grasping.sdf import occupied_bounds, sdf_from_mesh


def check_grasp_outputs(out: Path, inputs: list[Path], plot: bool) -> Path | None:
    """Check ``--out`` (and the figure beside it) before any work; returns the figure's path."""
    check_output_file(out, ".json", inputs=inputs)
    if not plot:
        return None
    figure = Path(out).with_suffix(".png")
    check_output_file(figure, ".png", option="--out's figure", inputs=inputs)
    return figure


def anneal_chains(candidates: int) -> int:
    """Chains ``--planner anneal`` runs for a ``candidates`` budget, each giving one candidate: a chain
    closes the hand 26 times on the mean shape, so the search costs about what ``candidates`` uniform
    poses cost there."""
    return max(4, candidates // 20)


def plan_from_cloud(cloud_path: Path, out: Path, samples: int = 20, candidates: int = DEFAULT_CANDIDATES,
                    metric: str = "epsilon", method: str = "usn", planner: str = "uniform", seed: int = 0,
                    mu: float = 1.0, checkpoint: Path | None = None, top: int | None = DEFAULT_TOP, plot: bool = True,
                    approach_points: str = DEFAULT_APPROACH_POINTS) -> dict:
    from usn_drake.app.machine import machine_info
    from usn_drake.geometry.cloud_io import read_cloud

    cloud_path, out = Path(cloud_path), Path(out)
    if planner not in ("uniform", "anneal"):
        raise GraspFileError(f"unknown planner {planner!r} (uniform or anneal)")
    count, name = candidate_budget(candidates, approach_points, "--candidates")
    check_request(samples if method == "usn" else 1, seed, count, names=("--samples", "--seed", name))  # sn, va: one shape
    inputs = [cloud_path] + ([Path(checkpoint)] if checkpoint else [])
    figure = check_grasp_outputs(out, inputs, plot)
    t0 = time.perf_counter()
    timings = {}
    cloud = read_cloud(cloud_path)
    completer = load_completer(method, checkpoint)
    completion = completer.complete(cloud.points, cloud.X_WC[:3, :3], n_samples=samples, seed=seed)
    timings["completion"] = time.perf_counter() - t0
    t = time.perf_counter()
    mean_sdf, sample_sdf = sdfs_from_samples(completion.samples, completion.frame, cloud.points)
    timings["signed_distance"] = time.perf_counter() - t
    # "Up": world z for a world-frame cloud (and keep the palm 3 cm above the table); -y for a camera frame.
    if cloud.frame == "world":
        up, min_height = np.array([0.0, 0.0, 1.0]), float(cloud.points[:, 2].min()) + 0.03
    else:
        up, min_height = np.array([0.0, -1.0, 0.0]), None
    bounds = occupied_bounds(mean_sdf)
    t = time.perf_counter()
    if planner == "uniform":
        cands = default_candidates(bounds, candidates, min_height=min_height, up=up, approach_points=approach_points)
    else:
        cands = anneal_candidates(mean_sdf, bounds, chains=anneal_chains(candidates), metric=metric, mu=mu,
                                  seed=seed, min_height=min_height, up=up, approach_points=approach_points)
    timings["candidates"] = time.perf_counter() - t
    result = plan_grasps(mean_sdf, sample_sdf, cands, metric=metric, mu=mu, top=top)
    timings.update(result.timings)
    timings["total"] = time.perf_counter() - t0
    doc = {"command": "grasp", "grasps": [g.to_json() for g in result.grasps],
           "timings": {k: round(v, 4) for k, v in timings.items()},
           "cloud": str(cloud_path), "frame": cloud.frame, "method": method, "checkpoint": str(completer.checkpoint),
           "samples": int(len(completion.samples)),
           "metric": metric, "mu": mu, "planner": planner, "approach_points": approach_points,
           "candidates": len(cands), "reached": result.reached,
           "seed": seed, "figure": figure.name if figure else None, "machine": machine_info(),
           "pairs_closed": result.pairs_closed,   # the candidates that reach the mean, on every sample
           "pairs_scored": result.pairs_scored,   # of those, the pairs whose epsilon was computed
           "pairs_per_s": round(result.pairs_closed / max(timings["closure"] + timings.get("epsilon_bounds", 0.0)
                                                          + timings["quality"], 1e-9), 1)}
    _write_pair(out, doc, figure, lambda path: _grasp_figure(path, result, cloud, completion, metric, method,
                                                              cloud_path))
    return doc


def _grasp_figure(path: Path, result, cloud, completion, metric: str, method: str, cloud_path: Path) -> None:
    from usn_drake.app.plots import save_grasp_figure

    save_grasp_figure(path, result.grasps, cloud.points, metric,
                      f"{Path(cloud_path).name}: {len(result.grasps)} of {result.reached} grasps, "
                      f"{len(completion.samples)} {method} samples")


def _write_pair(out: Path, doc: dict, figure: Path | None, draw) -> None:
    """The figure, then the JSON, each through a temporary file and a rename (a kill between the
    two leaves the old JSON beside a new figure, never a new JSON beside an old figure). Without
    a figure, an old one beside ``out`` would be stale: it goes."""
    if figure is not None:
        write_figure(figure, draw)
    elif out.exists() and out.with_suffix(".png").is_file():
        out.with_suffix(".png").unlink()
    write_json(out, doc)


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
    if not doc["grasps"]:
        raise GraspFileError(f"{path}: the \"grasps\" list is empty; nothing to score")
    grasps = []
    for i, g in enumerate(doc["grasps"]):
        try:
            # A hand-written grasp without a rank takes its place in the file.
            grasps.append(Grasp.from_json({"rank": i, **g} if isinstance(g, dict) else g))
        except ValueError as exc:
            raise GraspFileError(f"{path}: grasps[{i}]: {exc}") from None
    return grasps


def read_mesh(path: Path) -> trimesh.Trimesh:
    """A watertight mesh in metres; GraspFileError names the file and what is wrong."""
    from usn_drake.geometry.cloud_io import mesh_problem

    path = Path(path)
    if not path.is_file():
        raise GraspFileError(f"{path}: mesh file not found")
    try:
        mesh = trimesh.load_mesh(path, force="mesh")
    except Exception as exc:
        raise GraspFileError(f"{path}: cannot read mesh ({type(exc).__name__}: {exc})") from None
    problem = mesh_problem(mesh) if isinstance(mesh, trimesh.Trimesh) else "is not a triangle mesh"
    if problem:
        raise GraspFileError(f"{path}: the mesh {problem}")
    return mesh


MESH_SDF_VOXEL = 0.0015        # m: sdf_from_mesh's default
MESH_SDF_MARGIN = 0.03
MESH_SDF_BYTES_PER_VOXEL = 40  # occupancy, distances, the transforms' float64 scratch, refinement (conservative)


def score_on_mesh(mesh_path: Path, grasps_path: Path, mu: float = 1.0, out: Path | None = None,
                  torsion_radius: float = 0.0) -> dict:
    """Close the given grasps on a mesh (e.g. the ground truth) with the same closure; epsilon and
    volume, and with ``torsion_radius`` > 0 also epsilon with soft-finger contacts (qhull)."""
    if out is not None:
        check_output_file(out, ".json", inputs=[mesh_path, grasps_path])
    grasps = read_grasps(grasps_path)
    mesh = read_mesh(mesh_path)
    side = int(np.ceil((float(np.max(mesh.extents)) + 2 * MESH_SDF_MARGIN) / MESH_SDF_VOXEL))
    need = MESH_SDF_BYTES_PER_VOXEL * side ** 3
    if need > memory_limit():
        raise GraspFileError(f"{mesh_path}: its {side}^3 signed-distance grid would need about "
                             f"{need / 2 ** 30:.1f} GiB (limit {memory_limit() / 2 ** 30:.1f} GiB)")
    t = time.perf_counter()
    sdf = sdf_from_mesh(mesh, voxel_size=MESH_SDF_VOXEL, margin=MESH_SDF_MARGIN)
    # Aim at the planned contact pose: the closure starts 20 cm behind it.
    cands = Candidates(np.array([g.X_WP for g in grasps], float).reshape(-1, 4, 4),
                       np.array([g.spread for g in grasps], float))
    # Contacts found on the mesh's distance grid, then moved onto its faces (true points and normals).
    closure = contacts_on_mesh(close_hand(cands.X_WP, cands.spread, sdf), mesh)
    scores = score_closures(closure, sdf, mu)
    rows = [{"rank": g.rank, "epsilon": float(scores.epsilon[i, 0]), "volume": float(scores.volume[i, 0]),
             "planned_mean_epsilon": g.mean_epsilon if len(g.epsilon) else None,
             "planned_mean_volume": g.mean_volume if len(g.volume) else None,
             "reached": bool(closure.touched[i, 0])} for i, g in enumerate(grasps)]
    if torsion_radius > 0:
        from usn_drake.grasping.quality import grasp_quality

        stats = sdf.stats[0]
        for i, row in enumerate(rows):
            m = closure.in_contact[i, 0]
            row["soft_finger_epsilon"] = float(grasp_quality(
                closure.contact_points[i, 0][m], closure.contact_normals[i, 0][m], stats.centroid, stats.max_radius,
                mu, torsion_radius=torsion_radius).epsilon) if m.sum() >= 2 else 0.0
    from usn_drake.app.machine import machine_info

    doc = {"command": "quality", "mesh": str(mesh_path), "grasps": str(grasps_path), "mu": mu,
           "torsion_radius": torsion_radius, "results": rows,
           "machine": machine_info(), "timings": {"total": round(time.perf_counter() - t, 4)}}
    if out is not None:
        write_json(out, doc)
    return doc
