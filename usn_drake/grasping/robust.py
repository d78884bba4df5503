"""From estimated shapes to ranked grasps a robot can execute: the selector's core.

Signed distances of the mean and of every sample, the uniform candidates
around the mean (approaching from above the table, never from under it),
Algorithm 1 over the samples, filtered by the table check of ``clearance``: a
grasp whose open hand at the pre-grasp, on the way in, or whose closed hand at
the grasp would cut the table is dropped and the next ranked one moves up.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import trimesh

from usn_drake.geometry.grids import GridFrame
from usn_drake.grasping.planner import default_candidates, plan_grasps
from usn_drake.grasping.sdf import SignedDistanceBatch, occupied_bounds, sdf_from_mesh, sdf_from_probability_grids

CANDIDATE_FLOOR = 0.03   # m: candidate approach points stay this far above the table top


@dataclass(frozen=True)
class RobustGraspSettings:
    candidates: int = 600
    metric: str = "epsilon"
    mu: float = 1.0
    top: int = 20
    table_clearance: float = 0.01
    pregrasp_distance: float = 0.20


@dataclass
class RankedGrasps:
    grasps: list                 # grasping.grasp.Grasp, best first, all clear of the table
    candidates: int
    reached: int
    rejected: list               # (rank, reason) of ranked grasps the table check dropped
    timings: dict


def sdfs_from_samples(samples: np.ndarray, frame: GridFrame, points_W: np.ndarray
                      ) -> tuple[SignedDistanceBatch, SignedDistanceBatch]:
    """Signed distances of the mean grid and of each sampled grid (observed points trusted)."""
    samples = np.asarray(samples)
    # One batch (its threads share out every shape), then apart: views, no copies.
    shapes = sdf_from_probability_grids(np.concatenate([samples.mean(axis=0)[None], samples]), frame,
                                        observed_points_W=points_W)
    return shapes.select([0]), shapes.select(np.arange(1, len(shapes)))


def sdfs_from_mesh(mesh_W: trimesh.Trimesh) -> tuple[SignedDistanceBatch, SignedDistanceBatch]:
    """One shape known exactly (the ``oracle``): it is both the mean and the only sample."""
    sdf = sdf_from_mesh(mesh_W)
    return sdf, sdf


def rank_executable_grasps(mean_sdf: SignedDistanceBatch, sample_sdf: SignedDistanceBatch, table_z: float,
                           settings: RobustGraspSettings) -> RankedGrasps:
    """Algorithm 1 on world-frame shapes standing on a table at height ``table_z``."""
    from usn_drake.grasping.clearance import check_table_clearance

    timings = {}
    t = time.perf_counter()
    bounds = occupied_bounds(mean_sdf)
    cands = default_candidates(bounds, settings.candidates, min_height=table_z + CANDIDATE_FLOOR,
                                           up=(0.0, 0.0, 1.0))
    timings["candidates"] = time.perf_counter() - t

    def clear_of_table(X_WP, joints, spread):
        check = check_table_clearance(X_WP, joints, spread, table_z, settings.table_clearance,
                                      settings.pregrasp_distance)
        return check.ok, check.reason

    plan = plan_grasps(mean_sdf, sample_sdf, cands, metric=settings.metric, mu=settings.mu, top=settings.top,
                       accept=clear_of_table)
    timings.update(plan.timings)
    return RankedGrasps(plan.grasps, plan.candidates, plan.reached, plan.rejected, timings)
