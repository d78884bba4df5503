"""Immutable results that travel between the trial's systems in abstract state and ports.

Drake clones abstract values whenever it copies a state (every unrestricted
update does); a Python value is cloned with ``copy.deepcopy``. These records
never change once made, so they share themselves instead of being copied:
twenty 40^3 shapes are not duplicated at every event.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh


class Shared:
    """Mixin: deep copies return the same object (the record is never mutated)."""

    def __deepcopy__(self, memo):
        return self

    def __copy__(self):
        return self


@dataclass(frozen=True, eq=False)
class ShapeEstimate(Shared):
    """The object's completed shape: sampled occupancy grids (or the true mesh for ``oracle``),
    their mean and meshes, all in the world frame."""

    request: int                       # which request this answers (1, 2, ...)
    method: str
    points_W: np.ndarray               # the observed cloud it was completed from
    mean_mesh: trimesh.Trimesh
    sample_meshes: tuple = ()          # trimesh.Trimesh per sample (may be empty)
    frame: object = None               # geometry.grids.GridFrame of the grids (None for oracle)
    samples: np.ndarray | None = None  # N x n^3 probabilities (None for oracle)
    timings: dict = field(default_factory=dict)

    @property
    def num_samples(self) -> int:
        return 1 if self.samples is None else len(self.samples)


@dataclass(frozen=True, eq=False)
class GraspSelection(Shared):
    """Algorithm 1's ranking over the samples, best first (``grasping.grasp.Grasp`` objects)."""

    request: int
    grasps: tuple
    candidates: int
    reached: int
    timings: dict = field(default_factory=dict)
    rejected: tuple = ()               # (rank, reason) of grasps dropped before motion planning

    @property
    def best(self):
        return self.grasps[0] if self.grasps else None


@dataclass(frozen=True, eq=False)
class TrialPlan(Shared):
    """The executed grasp and its motion, or why there is none (``motion`` None)."""

    request: int
    start_time: float                  # simulation time the motion starts at
    motion: object = None              # planning.grasp_motion.GraspMotion
    grasp: object = None               # the chosen grasping.grasp.Grasp
    chosen_rank: int | None = None
    rejected: tuple = ()               # (rank, reason) for every grasp tried and dropped
    failure: str | None = None         # "plan_failed" detail when nothing could be executed
    timings: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.motion is not None
