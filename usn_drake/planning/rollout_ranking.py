"""Drake rollouts over the sampled shapes, as the last test before a grasp is executed.

``grasping.metric: rollout``: Algorithm 1 ranks every candidate by mean epsilon
over the samples and the table check drops what would cut the table, as
before. The motion planner then walks that ranking, the grasps in force
closure on the mean (mean epsilon > 0) first (``order``; a stand-off grasp ranks
after every grasp with the palm on the shape, and the low objects' grasps that
hold in Drake are stand-offs with epsilon > 0): a grasp the arm can execute is
tried in Drake (``grasp_rollout``) on the first ``samples`` sampled
shapes (the oracle: on the true object's own model), and its score is the
rollout score averaged over those shapes, as Algorithm 1 averages epsilon. The
first executable grasp held on every shape is the one executed; after
``grasps`` rollouts with none held, the best-scoring one tried is (ties:
Algorithm 1's order).

Each sampled shape becomes a free body from its occupancy grid's convex pieces
(``geometry.voxel_pieces``) with an estimated mass (its occupied volume times
``density``): an estimate never sees the true object's shape or mass.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from usn_drake.planning.grasp_rollout import GraspRollouts, RolloutObject, held_score


@dataclass(frozen=True)
class RolloutRanking:
    grasps: int = 24         # executable grasps tried in Drake before settling for the best tried
    samples: int = 2         # sampled shapes each is tried on (all of them when fewer)
    density: float = 500.0   # kg/m^3: an estimated shape's mass is its volume times this
    max_pieces: int = 8      # convex pieces of a sampled shape
    processes: int = 1       # >1: each shape's rollouts in a process of its own, all shapes at once


@dataclass(frozen=True)
class RolloutScene:
    """What the rollouts share with the station: its plant config, Barrett driver, the trial's
    settings (``TrialConfig``) and the table top's height."""

    plant_config: object
    driver: object
    trial: object
    table_z: float

    @staticmethod
    def from_scenario(scenario, table_z: float) -> "RolloutScene":
        from usn_drake.scene.schema import BarrettDriver

        driver = next(d for d in scenario.model_drivers.values() if isinstance(d, BarrettDriver))
        return RolloutScene(scenario.plant_config, driver, scenario.trial, float(table_z))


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


def order(grasps) -> list:
    """The order the motion planner tries grasps in: mean epsilon > 0 first, each group in the
    ranking's order."""
    grasps = list(grasps)
    return [g for g in grasps if g.mean_epsilon > 0] + [g for g in grasps if not g.mean_epsilon > 0]


def held_on_every_shape(scores: np.ndarray, shapes: int) -> bool:
    return len(scores) == shapes and shapes > 0 and held_score(float(np.min(scores)))


_shape_judge: GraspRollouts | None = None   # in a shape's own process: its reduced plant


def _start_shape_process(obj: RolloutObject, table_z: float, plant_config_yaml: str, driver, trial) -> None:
    """A shape process's plant, built once (the plant config crosses as its YAML: Drake's structs
    do not pickle)."""
    global _shape_judge
    from pydrake.common.yaml import yaml_load_typed
    from pydrake.multibody.plant import MultibodyPlantConfig

    config = yaml_load_typed(schema=MultibodyPlantConfig, data=plant_config_yaml)
    _shape_judge = GraspRollouts(obj, table_z, config, driver, trial)


def _ready() -> None:
    """Nothing: the first task a shape process gets, so that it starts building its plant."""


def _run_in_shape_process(X_WP, spread, palm_path, joints):
    return _shape_judge.run(X_WP, spread, palm_path, joints)


class ShapeRollouts:
    """The rollouts of one shape estimate: one reduced plant per shape, built when first needed.
    Use as a context manager: the sampled shapes' model files live until it closes.

    With ``processes`` > 1 each shape has a process of its own (started at once, so that its
    plant is built while the arm's plan is worked out) and a grasp is tried on every shape at the
    same time; the scores are those of trying the shapes in turn, which stops at the first shape
    the grasp is not held on (the rollouts are deterministic)."""

    def __init__(self, objects: list[RolloutObject], scene: RolloutScene, folder: Path | None = None,
                 processes: int = 1):
        self.objects, self.scene, self._folder = list(objects), scene, folder
        self._judges: list[GraspRollouts | None] = [None] * len(self.objects)
        self.runs, self.seconds = 0, 0.0
        self._pools = self._start_processes() if processes > 1 and len(self.objects) > 1 else None

    def _start_processes(self) -> list:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        from pydrake.common.yaml import yaml_dump_typed

        s = self.scene
        config = yaml_dump_typed(s.plant_config)
        context = multiprocessing.get_context("spawn")   # a fresh interpreter: no forked Drake state
        pools = [ProcessPoolExecutor(1, mp_context=context, initializer=_start_shape_process,
                                     initargs=(obj, s.table_z, config, s.driver, s.trial)) for obj in self.objects]
        for pool in pools:   # a pool starts its process at its first task: start them now
            pool.submit(_ready)
        return pools

    @property
    def shapes(self) -> int:
        return len(self.objects)

    def score(self, grasp, palm_path=None) -> np.ndarray:
        """Rollout scores of ``grasp`` shape by shape, stopping at the first shape it is not held
        on (the grasp cannot be held on every shape then; the rest would not change its place).
        ``palm_path``: the planned motion's palm orientations (``GraspRollouts.run``)."""
        t = time.perf_counter()
        if self._pools is not None:
            futures = [pool.submit(_run_in_shape_process, grasp.X_WP, grasp.spread, palm_path, grasp.joints)
                       for pool in self._pools]
            results = [f.result() for f in futures]
            self.runs += len(results)
        else:
            results = []
            for i, obj in enumerate(self.objects):
                if self._judges[i] is None:
                    s = self.scene
                    self._judges[i] = GraspRollouts(obj, s.table_z, s.plant_config, s.driver, s.trial)
                results.append(self._judges[i].run(grasp.X_WP, grasp.spread, palm_path, grasp.joints))
                self.runs += 1
                if not results[-1].held:
                    break
        scores = []
        for result in results:
            scores.append(result.score)
            if not result.held:
                break
        self.seconds += time.perf_counter() - t
        return np.array(scores)

    def close(self) -> None:
        self._judges = [None] * len(self.objects)
        for pool in self._pools or ():
            pool.shutdown(cancel_futures=True)
        self._pools = None
        if self._folder is not None:
            shutil.rmtree(self._folder, ignore_errors=True)
            self._folder = None

    def __enter__(self) -> "ShapeRollouts":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class RolloutJudge:
    """How a trial tries grasps in Drake: the station's scene, the ranking's settings and, for the
    oracle only, the true object's model where it stands."""

    scene: RolloutScene
    ranking: RolloutRanking = RolloutRanking()
    true_object: RolloutObject | None = None

    def for_estimate(self, estimate) -> ShapeRollouts:
        """The rollouts of ``estimate`` (``ShapeEstimate``): the true object for an oracle estimate
        (``samples`` None), else its first sampled shapes (never the true object)."""
        if estimate.samples is None:
            if self.true_object is None:
                raise ValueError("an oracle estimate is rolled out on the true object's model: give true_object")
            return ShapeRollouts([self.true_object], self.scene)
        folder = Path(tempfile.mkdtemp(prefix="usn_drake_rollout_"))
        try:
            objects = sample_objects(estimate.samples, estimate.frame, self.ranking, folder)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        return ShapeRollouts(objects, self.scene, folder, self.ranking.processes)
