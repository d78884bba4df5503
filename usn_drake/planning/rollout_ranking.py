"""Algorithm 1's best grasps re-ranked by Drake rollouts over the sampled shapes.

``grasping.metric: rollout``: Algorithm 1 ranks every candidate by mean epsilon
over the samples and the table check drops what would cut the table, as
before; then the best ``grasps`` of those are each tried in Drake
(``grasp_rollout``) on the first ``samples`` sampled shapes (the oracle: on the
true object's own model), and a grasp's score is its rollout score averaged
over those shapes, as Algorithm 1 averages epsilon. The handed-on order:
grasps held on every shape tried, best score first (ties: Algorithm 1's
order); then the grasps not tried; then the ones Drake dropped on some shape,
best score first. Trying stops early once ``enough`` grasps held on every
shape: the motion planner rarely needs more.

Each sampled shape becomes a free body from its occupancy grid's convex pieces
(``geometry.voxel_pieces``) with an estimated mass (its occupied volume times
``density``): an estimate never sees the true object's shape or mass.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from usn_drake.planning.grasp_rollout import GraspRollouts, RolloutObject, RolloutTiming


@dataclass(frozen=True)
class RolloutRanking:
    grasps: int = 8          # Algorithm 1's best table-cleared grasps tried in Drake
    samples: int = 2         # sampled shapes each is tried on (all of them when fewer)
    enough: int = 3          # stop once this many held on every shape tried
    density: float = 500.0   # kg/m^3: an estimated shape's mass is its volume times this
    max_pieces: int = 8      # convex pieces of a sampled shape


@dataclass(frozen=True)
class RolloutScene:
    """What the rollouts share with the station: its plant config, Barrett driver, trial timing
    and table top height."""

    plant_config: object
    driver: object
    timing: RolloutTiming
    table_z: float

    @staticmethod
    def from_scenario(scenario, table_z: float) -> "RolloutScene":
        from usn_drake.station.scenario import BarrettDriver

        driver = next(d for d in scenario.model_drivers.values() if isinstance(d, BarrettDriver))
        return RolloutScene(scenario.plant_config, driver, RolloutTiming.from_trial(scenario.trial), float(table_z))


def sample_objects(samples: np.ndarray, frame, ranking: RolloutRanking, folder: Path) -> list[RolloutObject]:
    """The first ``ranking.samples`` sampled grids as Drake models written under ``folder``."""
    from usn_drake.data.object_model import ObjectModelOptions, write_pieces_model
    from usn_drake.geometry.voxel_pieces import grid_convex_pieces, occupied_volume

    objects = []
    for i, grid in enumerate(np.asarray(samples)[:ranking.samples]):
        pieces = grid_convex_pieces(grid, frame, ranking.max_pieces, seed=i)
        if not pieces:
            continue
        mass = ranking.density * occupied_volume(grid, frame)
        path = write_pieces_model(Path(folder) / f"sample_{i}", f"sample_{i}", pieces, mass,
                                  ObjectModelOptions(mass=mass))
        objects.append(RolloutObject(path, np.eye(4)))
    return objects


def rerank_by_rollouts(grasps: list, objects: list[RolloutObject], scene: RolloutScene,
                       ranking: RolloutRanking) -> tuple[list, dict]:
    """``grasps`` (Algorithm 1's order) with rollout scores on the tried ones, in the module's
    order; and timings (``rollouts`` seconds, ``rollouts_run``)."""
    t0 = time.perf_counter()
    if not grasps or not objects:
        return list(grasps), {"rollouts": time.perf_counter() - t0, "rollouts_run": 0}
    judges = [GraspRollouts(o, scene.table_z, scene.plant_config, scene.driver, scene.timing) for o in objects]
    scored, held_count, runs = {}, 0, 0
    for i, g in enumerate(grasps[:ranking.grasps]):
        scores = []
        for judge in judges:
            result = judge.run(g.X_WP, g.spread)
            runs += 1
            scores.append(result.score)
            if result.score < 1.0:
                break   # dropped on one shape: it cannot head the list, the rest would not help
        scored[i] = replace(g, rollout=np.array(scores))
        if len(scores) == len(judges) and min(scores) >= 1.0:
            held_count += 1
            if held_count >= ranking.enough:
                break
    out = [scored.get(i, g) for i, g in enumerate(grasps)]
    order = sorted(range(len(out)), key=lambda i: _order_key(out[i], len(judges), i))
    return [out[i] for i in order], {"rollouts": time.perf_counter() - t0, "rollouts_run": runs}


def _order_key(g, shapes: int, index: int) -> tuple:
    if len(g.rollout) == 0:
        return (1, 0.0, index)
    if len(g.rollout) == shapes and g.rollout.min() >= 1.0:
        return (0, 0.0, index)
    return (2, -float(g.rollout.sum()) / shapes, index)


def rank_by_rollouts(grasps: list, estimate, scene: RolloutScene, ranking: RolloutRanking,
                     true_object: RolloutObject | None = None) -> tuple[list, dict]:
    """Re-rank ``grasps`` planned on ``estimate`` (``ShapeEstimate``): on ``true_object`` for the
    oracle (``estimate.samples`` is None), else on the estimate's sampled shapes."""
    if estimate.samples is None:
        if true_object is None:
            raise ValueError("an oracle estimate is rolled out on the true object's model: pass true_object")
        return rerank_by_rollouts(grasps, [true_object], scene, ranking)
    with tempfile.TemporaryDirectory(prefix="usn_drake_rollout_") as folder:
        t = time.perf_counter()
        objects = sample_objects(estimate.samples, estimate.frame, ranking, Path(folder))
        t_models = time.perf_counter() - t
        out, timings = rerank_by_rollouts(grasps, objects, scene, ranking)
    return out, {**timings, "rollout_models": t_models}
