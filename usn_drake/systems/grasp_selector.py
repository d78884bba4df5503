"""GraspSelectorSystem: sampled shapes in, Algorithm 1's ranked grasps and the chosen palm pose out.

Like the completion system, it works once per new shape estimate, in an
unrestricted-update event, and its outputs only read the stored result.
"""

from __future__ import annotations

import dataclasses
import time

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem

from usn_drake.grasping.robust import RobustGraspSettings, rank_executable_grasps, sdfs_from_mesh, sdfs_from_samples
from usn_drake.systems.background import BackgroundJob
from usn_drake.systems.records import GraspSelection

CHECK_PERIOD = 0.01


class GraspRanking:
    """Algorithm 1 as plain data and code: its settings, the table's height, or grasps given to
    offer instead. Runs in the simulator's event or in the planning worker
    (``systems.background``)."""

    def __init__(self, settings: RobustGraspSettings, table_z: float, fixed_grasps: tuple | None = None):
        self._settings = settings
        self._table_z = float(table_z)
        self._fixed = None if fixed_grasps is None else tuple(fixed_grasps)

    def select(self, estimate) -> GraspSelection:
        """Rank grasps over the estimate's samples."""
        if self._fixed is not None:
            return GraspSelection(estimate.request, self._fixed, len(self._fixed), len(self._fixed),
                                  {"grasp_evaluation": 0.0, "given_grasps": len(self._fixed)})
        t = time.perf_counter()
        if estimate.samples is None:
            mean_sdf, sample_sdf = sdfs_from_mesh(estimate.mean_mesh)
        else:
            mean_sdf, sample_sdf = sdfs_from_samples(estimate.samples, estimate.frame, estimate.points_W)
        t_sdf = time.perf_counter() - t
        settings = self._settings
        if settings.metric == "rollout":   # ranked by epsilon here; the motion planner tries them in Drake
            settings = dataclasses.replace(settings, metric="epsilon")
        ranked = rank_executable_grasps(mean_sdf, sample_sdf, self._table_z, settings)
        timings = {"signed_distance": t_sdf, **ranked.timings, "grasp_evaluation": time.perf_counter() - t}
        return GraspSelection(estimate.request, tuple(ranked.grasps), ranked.candidates, ranked.reached,
                              timings, tuple(ranked.rejected))


class GraspSelectorSystem(LeafSystem):
    """Input ``shape_estimate`` (``ShapeEstimate``); outputs ``grasps`` (``GraspSelection`` or None),
    ``X_WP`` (the best grasp's palm pose at contact, RigidTransform; identity before there is one)
    and ``spread`` (1, rad)."""

    def __init__(self, settings: RobustGraspSettings, table_z: float, worker=None,
                 fixed_grasps: tuple | None = None):
        """``fixed_grasps``: offer these grasps (``grasping.grasp.Grasp``, in this order) instead of
        ranking any: a saved plan replayed, or one grasp graded by a whole trial. ``worker``: a
        ``systems.background.PlanningWorker`` to rank in (hardware), or None: in the event."""
        super().__init__()
        self._service = GraspRanking(settings, table_z, fixed_grasps)
        self._job = BackgroundJob("grasp_selection", self._service, worker)
        self._shapes = self.DeclareAbstractInputPort("shape_estimate", AbstractValue.Make(None))
        self._selection = self.DeclareAbstractState(AbstractValue.Make(None))
        self.DeclareAbstractOutputPort("grasps", lambda: AbstractValue.Make(None), self._output_grasps)
        self.DeclareAbstractOutputPort("X_WP", lambda: AbstractValue.Make(RigidTransform()), self._output_pose)
        self.DeclareVectorOutputPort("spread", 1, self._output_spread)
        self.DeclarePeriodicUnrestrictedUpdateEvent(CHECK_PERIOD, 0.0, self._serve)

    def _serve(self, context, state):
        estimate = self._shapes.Eval(context)
        current = context.get_abstract_state(self._selection).get_value()
        if estimate is None or (current is not None and current.request == estimate.request):
            return EventStatus.DidNothing()
        done, selection = self._job.poll(estimate.request, lambda: ("select", (estimate,)))
        if not done:
            return EventStatus.DidNothing()
        state.get_mutable_abstract_state(self._selection).set_value(selection)
        return EventStatus.Succeeded()

    def select(self, estimate) -> GraspSelection:
        """Rank grasps over the estimate's samples (also callable without a simulator)."""
        return self._service.select(estimate)

    def _best(self, context):
        selection = context.get_abstract_state(self._selection).get_value()
        return None if selection is None else selection.best

    def _output_grasps(self, context, output) -> None:
        output.set_value(context.get_abstract_state(self._selection).get_value())

    def _output_pose(self, context, output) -> None:
        best = self._best(context)
        output.set_value(RigidTransform() if best is None else RigidTransform(best.X_WP))

    def _output_spread(self, context, output) -> None:
        best = self._best(context)
        output.SetFromVector([0.0 if best is None else best.spread])
