"""From estimated shapes to ranked grasps a robot can execute: the selector's core.

Signed distances of the mean and of every sample, the uniform candidates
around the mean (approaching from above the table, never from under it),
Algorithm 1 over the samples, filtered by the table check of ``clearance``: a
grasp whose open hand at the pre-grasp, on the way in, or whose closed hand at
the grasp would cut the table is dropped and the next ranked one moves up.

Objects lower than the open hand is deep (its curled fingertips stand about
4 cm out along the approach) cannot be grasped with the palm on them: every
candidate would put the open fingers through the table (measured: all 600 on
the tuna can, the banana, the Rubik's cube and the cups). A candidate whose open
hand at its contact pose on the mean shape is under the table's clearance
therefore stops short (``standoff_travel``) and closes its fingers from there,
on the mean and on every sample alike: a fingertip grasp, which the table check
then judges as any other. How far short is searched on the mean shape: from
where the open hand just clears, up a ladder of higher stand-offs, for the
closed hand that clears the table with the largest epsilon (from just clearing,
the curling fingers of a 3 cm can cut the table or meet only its rim). A
stand-off whose fingers close on air is no grasp (``plan_grasps``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from usn_drake.grasping.candidates import DEFAULT_APPROACH_POINTS, DEFAULT_CANDIDATES, Candidates

if TYPE_CHECKING:   # light to import (the scenario reads its defaults here): torch and trimesh load on use
    import trimesh

    from usn_drake.geometry.grids import GridFrame
    from usn_drake.grasping.sdf import SignedDistanceBatch

CANDIDATE_FLOOR = 0.03   # m: candidate approach points stay this far above the table top


@dataclass(frozen=True)
class RobustGraspSettings:
    """The selector's settings, and the one home of their defaults: the scenario's
    ``GraspingConfig`` (and ``TrialConfig.pregrasp_distance``) read theirs from here."""

    candidates: int = DEFAULT_CANDIDATES
    metric: str = "epsilon"
    mu: float = 1.0
    top: int | None = 20                # None: all; 20 as planner.DEFAULT_TOP
    table_clearance: float = 0.01
    pregrasp_distance: float = 0.20
    approach_points: str = DEFAULT_APPROACH_POINTS   # see ``candidates``
    fingertips_on_table: bool = False   # the closed hand's fingertips may land on the table (``clearance``)
    top_down: bool = False              # the top-down family joins the grid (``candidates``)
    pinch: bool = False                 # the pinch along the footprint's long axis joins it too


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
    from usn_drake.grasping.sdf import sdf_from_probability_grids

    samples = np.asarray(samples)
    # One batch (its threads share out every shape), then apart: views, no copies.
    shapes = sdf_from_probability_grids(np.concatenate([samples.mean(axis=0)[None], samples]), frame,
                                        observed_points_W=points_W)
    return shapes.select([0]), shapes.select(np.arange(1, len(shapes)))


def sdfs_from_mesh(mesh_W: trimesh.Trimesh) -> tuple[SignedDistanceBatch, SignedDistanceBatch]:
    """One shape known exactly (the ``oracle``): it is both the mean and the only sample."""
    from usn_drake.grasping.sdf import sdf_from_mesh

    sdf = sdf_from_mesh(mesh_W)
    return sdf, sdf


STANDOFF_MARGIN = 0.002   # m: a stand-off clears the table's clearance by this much more
STANDOFF_MIN_DESCENT = 0.3   # approach's downward share below which no stand-off is tried (side grasps)
STANDOFF_LADDER = np.arange(0.0, 0.0801, 0.01)    # m: further up than the first stand-off, tried in turn


def standoff_travel(cands: Candidates, mean_sdf: SignedDistanceBatch, table_z: float, clearance: float,
                    mu: float = RobustGraspSettings.mu,
                    pregrasp_distance: float = RobustGraspSettings.pregrasp_distance,
                    fingertips_on_table: bool = RobustGraspSettings.fingertips_on_table) -> np.ndarray:
    """(C,) stand-off travel for ``close_hand`` (NaN where none is needed or none helps).

    A candidate whose open hand at its contact pose on the mean shape is below ``table_z +
    clearance`` is held back: it tries the stand-off where that hand is ``STANDOFF_MARGIN`` above
    it and every rung of ``STANDOFF_LADDER`` higher still, and keeps the one whose closed hand on
    the mean shape clears the table with the largest epsilon (ties and "none closes": the lowest
    that clears and touches; none clears: the first, which the table check then refuses).
    Epsilon on the mean, whatever the ranking metric: one closure a rung, not one a sample, and
    the volume would cost 15x more. Only approaches heading down by at least
    ``STANDOFF_MIN_DESCENT`` (of a unit) back off: backing a side approach off moves the hand
    sideways, not up."""
    from usn_drake.grasping.clearance import check_table_clearance, hand_lowest_height, open_hand_joints
    from usn_drake.grasping.closure import START_BACK, close_hand
    from usn_drake.grasping.planner import score_closures

    closure = close_hand(cands.X_WP, cands.spread, mean_sdf)
    X = closure.X_WP[:, 0]
    lowest = hand_lowest_height(X, open_hand_joints(cands.spread))
    descent = -X[:, 2, 2]                       # the approach's downward share (world z up)
    below = lowest < table_z + clearance        # needs a stand-off: the margin only sets how far back
    short = table_z + clearance + STANDOFF_MARGIN - lowest
    travel = np.linalg.norm(X[:, :3, 3] - (cands.X_WP[:, :3, 3] - START_BACK * cands.X_WP[:, :3, 2]), axis=1)
    stop = travel - short / np.maximum(descent, 1e-9)
    useful = closure.touched[:, 0] & below & (descent >= STANDOFF_MIN_DESCENT) & (stop > 0)
    first = np.where(useful, stop, np.nan)
    held = np.flatnonzero(useful)
    if len(held) == 0:
        return first
    best_travel = first[held].copy()
    best_score = np.full(len(held), -1.0)       # -1: no stand-off tried so far clears the table
    climbing = np.ones(len(held), bool)         # False once the fingers close on air, clear of the table
    for back in STANDOFF_LADDER:
        trial = first[held] - back / np.maximum(descent[held], 1e-9)
        live = (trial > 0) & climbing
        if not live.any():
            break
        # Every held-back candidate at every rung (the same hand set-up each time, cached; the
        # rest are ignored). Each rung stops short of where the palm would touch the mean (the
        # first stand-off already does): no approach to trace.
        tried = close_hand(cands.X_WP[held], cands.spread[held], mean_sdf, palm_travel=trial)
        clear = check_table_clearance(tried.X_WP[:, 0], tried.joints[:, 0], cands.spread[held], table_z, clearance,
                                      pregrasp_distance, fingertips_on_table=fingertips_on_table).ok
        # -1: cuts the table; -0.5: clears it but the fingers close on air; else epsilon.
        touching = tried.in_contact[:, 0].any(axis=-1)
        scored = live & clear & touching
        epsilon = score_closures(tried, mean_sdf, mu, volume=False, epsilon=scored).epsilon[:, 0]
        score = np.where(clear & touching, epsilon, np.where(clear, -0.5, -1.0))
        better = live & (score > best_score)
        best_travel[better] = trial[better]
        best_score[better] = score[better]
        # Fingers that pass over the object from one rung almost always pass over it from every
        # higher one: stop climbing (on the 8 low E3 objects x 5 yaws this changed 1 of 8,741
        # held-back candidates' stand-offs).
        climbing &= ~(live & clear & ~touching)
    out = first.copy()
    out[held] = best_travel
    return out


def rank_executable_grasps(mean_sdf: SignedDistanceBatch, sample_sdf: SignedDistanceBatch, table_z: float,
                           settings: RobustGraspSettings) -> RankedGrasps:
    """Algorithm 1 on world-frame shapes standing on a table at height ``table_z``."""
    from usn_drake.grasping.clearance import check_table_clearance
    from usn_drake.grasping.planner import default_candidates, plan_grasps
    from usn_drake.grasping.sdf import occupied_bounds, occupied_points

    timings = {}
    t = time.perf_counter()
    bounds = occupied_bounds(mean_sdf)
    cands = default_candidates(bounds, settings.candidates, min_height=table_z + CANDIDATE_FLOOR,
                               up=(0.0, 0.0, 1.0), approach_points=settings.approach_points,
                               top_down=settings.top_down,
                               footprint=occupied_points(mean_sdf) if settings.pinch else None)
    cands.stop_travel = standoff_travel(cands, mean_sdf, table_z, settings.table_clearance, settings.mu,
                                       settings.pregrasp_distance, settings.fingertips_on_table)
    timings["candidates"] = time.perf_counter() - t

    def clear_of_table(X_WP, joints, spread, held_back):
        # Fingertips may land on the table only in a stand-off grasp (a low object's pinch): with
        # the palm on the shape, tips that reach the table stall there short of the object.
        check = check_table_clearance(X_WP, joints, spread, table_z, settings.table_clearance,
                                      settings.pregrasp_distance,
                                      fingertips_on_table=settings.fingertips_on_table & np.asarray(held_back, bool))
        return check.ok, check.reason

    plan = plan_grasps(mean_sdf, sample_sdf, cands, metric=settings.metric, mu=settings.mu, top=settings.top,
                       accept=clear_of_table)
    timings.update(plan.timings)
    return RankedGrasps(plan.grasps, plan.candidates, plan.reached, plan.rejected, timings)
