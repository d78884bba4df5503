"""ShapeCompletionSystem: the object's cloud in, sampled shapes, their mean and its mesh out.

The network runs once per request, inside an unrestricted-update event that
stores the result in abstract state; the output ports only read that state, so
no output evaluation ever re-runs the network. A request is the first check at
or after ``request_time`` (the picture is taken then); ``request()`` on a
context asks for a new completion of whatever the camera sees now.
"""

from __future__ import annotations

import time

import numpy as np
import trimesh
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import PointCloud
from pydrake.systems.framework import EventStatus, LeafSystem

from usn_drake.errors import PerceptionError
from usn_drake.systems.background import BackgroundJob
from usn_drake.systems.records import ShapeEstimate

CHECK_PERIOD = 0.01   # s between checks for a new request (the event does nothing in between)


class CompletionService:
    """The completion as plain data and code: a network (or, for the oracle, the true mesh) and
    how many samples to draw with which seed. Runs in the simulator's event or in the planning
    worker (``systems.background``)."""

    def __init__(self, completer=None, true_mesh_W: trimesh.Trimesh | None = None, samples: int = 20,
                 seed: int = 0):
        if (completer is None) == (true_mesh_W is None):
            raise ValueError("give exactly one of completer (a network) or true_mesh_W (oracle)")
        self.completer = completer
        self.true_mesh = true_mesh_W
        self.samples = int(samples)
        self.seed = int(seed)
        self.method = "oracle" if completer is None else completer.method

    def complete(self, points_W: np.ndarray, X_WC: RigidTransform, request: int = 1) -> ShapeEstimate:
        t0 = time.perf_counter()
        if self.completer is None:
            return ShapeEstimate(request, "oracle", points_W, self.true_mesh, (),
                                 timings={"completion": time.perf_counter() - t0})
        from usn_drake.completion.sampler import completion_meshes

        completion = self.completer.complete(points_W, X_WC.rotation().matrix(), n_samples=self.samples,
                                             seed=self.seed + request - 1)
        t_net = time.perf_counter() - t0
        mean_mesh, sample_meshes = completion_meshes(completion, points_W, per_sample=True)
        timings = {"network": t_net, "meshing": completion.timings["meshing"],
                   "completion": time.perf_counter() - t0}
        return ShapeEstimate(request, self.method, points_W, mean_mesh, tuple(sample_meshes), completion.frame,
                             completion.samples, timings)


class ShapeCompletionSystem(LeafSystem):
    """Inputs ``object_cloud`` (PointCloud, world) and ``camera_pose`` (RigidTransform X_WC);
    outputs ``shape_estimate`` (``ShapeEstimate`` or None before the first request is served)
    and ``mean_mesh`` (trimesh.Trimesh in the world, or None).

    ``completer`` is a ``completion.sampler.ShapeCompleter`` (usn, sn or va); for the
    ``oracle`` method pass ``true_mesh_W`` instead and the true shape is returned."""

    def __init__(self, completer=None, samples: int = 20, seed: int = 0, request_time: float = 0.05,
                 true_mesh_W: trimesh.Trimesh | None = None, min_points: int = 50, worker=None):
        """``worker``: a ``systems.background.PlanningWorker`` to complete in (hardware), or None to
        complete inside the simulator's event."""
        super().__init__()
        self._service = CompletionService(completer, true_mesh_W, samples, seed)
        self._job = BackgroundJob("completion", self._service, worker, keep=True)   # ranking and planning take it
        self._min_points = int(min_points)
        self.method = self._service.method
        self._cloud = self.DeclareAbstractInputPort("object_cloud", AbstractValue.Make(PointCloud()))
        self._pose = self.DeclareAbstractInputPort("camera_pose", AbstractValue.Make(RigidTransform()))
        self._estimate = self.DeclareAbstractState(AbstractValue.Make(None))
        # [requests asked, requests served]
        self._requests = self.DeclareDiscreteState(np.array([1.0, 0.0]))
        self.DeclareAbstractOutputPort("shape_estimate", lambda: AbstractValue.Make(None), self._output_estimate)
        self.DeclareAbstractOutputPort("mean_mesh", lambda: AbstractValue.Make(None), self._output_mesh)
        self.DeclarePeriodicUnrestrictedUpdateEvent(CHECK_PERIOD, request_time, self._serve)

    def request(self, context) -> None:
        """Ask for a new completion at the next check (e.g. after the object moved)."""
        v = context.get_mutable_discrete_state(self._requests).get_mutable_value()
        v[0] += 1

    def _serve(self, context, state):
        asked, served = context.get_discrete_state(self._requests).get_value()
        if served >= asked:
            return EventStatus.DidNothing()

        def start():
            cloud = self._cloud.Eval(context)
            points_W = np.asarray(cloud.xyzs().T, float)
            points_W = points_W[np.all(np.isfinite(points_W), axis=1)]
            if len(points_W) < self._min_points:
                # Raised, not returned as EventStatus.Failed (which crashes pydrake 1.51.1 from Python):
                # the simulator hands it back to the caller of AdvanceTo.
                raise PerceptionError(f"the camera sees only {len(points_W)} object points "
                                      f"(need {self._min_points}); check where the object is (object.x, "
                                      "object.y), the camera pose and the workspace")
            X_WC = RigidTransform(self._pose.Eval(context))   # a copy: Eval returns Drake's cache entry
            return "complete", (points_W, X_WC, int(asked))

        done, estimate = self._job.poll(int(asked), start)
        if not done:
            return EventStatus.DidNothing()
        state.get_mutable_abstract_state(self._estimate).set_value(estimate)
        state.get_mutable_discrete_state(self._requests).set_value(np.array([asked, asked]))
        return EventStatus.Succeeded()

    def complete(self, points_W: np.ndarray, X_WC: RigidTransform, request: int = 1) -> ShapeEstimate:
        """The completion itself (also callable without a simulator)."""
        return self._service.complete(points_W, X_WC, request)

    def _output_estimate(self, context, output) -> None:
        output.set_value(context.get_abstract_state(self._estimate).get_value())

    def _output_mesh(self, context, output) -> None:
        estimate = context.get_abstract_state(self._estimate).get_value()
        output.set_value(None if estimate is None else estimate.mean_mesh)
