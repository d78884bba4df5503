"""Jobs off the command path (hardware): each runs once in the planning worker's process, is
polled, and ends as it would inline, to the bit."""

import os
import pickle
import time

import numpy as np
import pytest

from usn_drake.systems.background import BackgroundJob, PlanningWorker


class Echo:
    """A service: where it runs, and what it was given."""

    def __init__(self, tag: str):
        self.tag = tag

    def where(self, delay: float = 0.0):
        time.sleep(delay)
        return self.tag, os.getpid()

    def divide(self, a, b):
        return a / b


class Maker:
    """A service whose result a later job takes back."""

    made = None     # in the class: each job's service is a copy of its own in the worker

    def make(self, size: int):
        Maker.made = np.arange(size, dtype=float)
        return Maker.made

    def is_mine(self, x) -> bool:
        return x is Maker.made


def _wait(job, key, start, timeout=60.0):
    deadline = time.monotonic() + timeout
    while (out := job.poll(key, start))[0] is False and time.monotonic() < deadline:
        time.sleep(0.01)
    return out


@pytest.fixture(scope="module")
def worker():
    w = PlanningWorker()
    yield w
    w.close()


def test_a_job_starts_once_runs_in_the_worker_process_and_hands_back_its_result_or_error(worker):
    job, started = BackgroundJob("echo", Echo("sent once"), worker), []

    def start():
        started.append(os.getpid())
        return "where", (0.5,)

    assert job.poll(1, start) == (False, None) and job.running
    assert job.poll(1, start) == (False, None)           # polled again: not started again
    done, (tag, pid) = _wait(job, 1, start)
    assert done and tag == "sent once" and not job.running
    assert started == [os.getpid()]                       # the inputs are read in the caller's process
    assert pid != os.getpid()                             # the work ran in another
    with pytest.raises(ZeroDivisionError):
        _wait(job, 2, lambda: ("divide", (1, 0)))


def test_a_kept_result_goes_back_to_the_worker_as_a_reference_not_as_itself(worker):
    """The shape estimate's way: made in the worker, looked at here, taken by the next job there
    without being pickled back (the worker's own object arrives, not a copy)."""
    maker = Maker()
    made = BackgroundJob("maker", maker, worker, keep=True)
    checker = BackgroundJob("checker", maker, worker)
    done, ours = _wait(made, 1, lambda: ("make", (1000,)))
    assert done and ours[-1] == 999.0
    assert _wait(checker, 1, lambda: ("is_mine", (ours,)))[1] is True       # its reference went
    copy = ours.copy()
    assert _wait(checker, 2, lambda: ("is_mine", (copy,)))[1] is False      # an equal array is sent as itself
    done, newer = _wait(made, 2, lambda: ("make", (10,)))
    assert _wait(checker, 3, lambda: ("is_mine", (newer,)))[1] is True
    assert _wait(checker, 4, lambda: ("is_mine", (ours,)))[1] is False      # only the newest is kept


def test_without_a_worker_the_job_runs_in_the_caller():
    job = BackgroundJob("echo", Echo("inline"))
    assert job.poll(1, lambda: ("where", ())) == (True, ("inline", os.getpid()))


def test_a_service_that_cannot_cross_is_refused_at_once_naming_itself(worker):
    with pytest.raises(TypeError, match="the lambda service .* cannot be sent to the planning worker"):
        BackgroundJob("lambda", lambda: None, worker)


def test_drake_configs_and_trajectories_cross_as_the_same_values():
    from pydrake.common.yaml import yaml_dump_typed
    from pydrake.trajectories import PiecewisePolynomial

    import usn_drake.systems.pickling  # noqa: F401
    from usn_drake.station.scenario import load_scenario

    from conftest import DEFAULT_SCENARIO

    scenario = pickle.loads(pickle.dumps(load_scenario(DEFAULT_SCENARIO)))
    original = load_scenario(DEFAULT_SCENARIO)
    assert yaml_dump_typed(scenario.plant_config) == yaml_dump_typed(original.plant_config)
    assert [yaml_dump_typed(d) for d in scenario.directives] == [yaml_dump_typed(d) for d in original.directives]
    assert scenario.trial == original.trial and scenario.grasping == original.grasping
    rng = np.random.default_rng(0)
    arm = PiecewisePolynomial.CubicHermite([0.0, 0.7, 2.1, 3.0], rng.normal(size=(7, 4)), rng.normal(size=(7, 4)))
    back = pickle.loads(pickle.dumps(arm))
    for t in np.linspace(-0.1, 3.1, 997):
        assert np.array_equal(back.value(t), arm.value(t))
        assert np.array_equal(back.EvalDerivative(t, 1), arm.EvalDerivative(t, 1))


def test_the_completion_in_the_worker_gives_what_it_gives_inline(worker):
    """The same request, seed and cloud: the same samples, whether the network ran in the event
    or in the worker; while it runs, the estimate stays None and simulated time moves on."""
    import trimesh
    from pydrake.common.value import AbstractValue
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.perception import BaseField, Fields, PointCloud
    from pydrake.systems.analysis import Simulator

    from usn_drake.completion.sampler import ShapeCompleter
    from usn_drake.systems.completion_system import ShapeCompletionSystem

    completer = ShapeCompleter.from_checkpoint("usn")
    box = trimesh.creation.box([0.06, 0.08, 0.12]).apply_translation([0.55, 0.0, 0.06])
    points = box.sample(2000, seed=0)
    points = points[points[:, 1] > -0.01]                    # one side of it
    cloud = PointCloud(len(points), Fields(BaseField.kXYZs))
    cloud.mutable_xyzs()[:] = points.T
    X_WC = RigidTransform(RotationMatrix(np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])), [0.55, 0.7, 0.1])
    estimates = []
    for beside in (None, worker):
        system = ShapeCompletionSystem(completer, samples=3, seed=5, request_time=0.0, worker=beside)
        simulator = Simulator(system)
        context = simulator.get_mutable_context()
        system.GetInputPort("object_cloud").FixValue(context, AbstractValue.Make(cloud))
        system.GetInputPort("camera_pose").FixValue(context, AbstractValue.Make(X_WC))
        simulator.AdvanceTo(0.001)
        estimate = system.GetOutputPort("shape_estimate").Eval(context)
        if beside is not None:
            assert estimate is None                           # started, not done: the step did not wait
            deadline = time.monotonic() + 120
            while estimate is None and time.monotonic() < deadline:
                simulator.AdvanceTo(context.get_time() + 0.01)
                estimate = system.GetOutputPort("shape_estimate").Eval(context)
            assert context.get_time() > 0.01
        estimates.append(estimate)
    inline, in_worker = estimates
    assert in_worker is not None and in_worker.request == inline.request == 1
    np.testing.assert_array_equal(in_worker.samples, inline.samples)
    np.testing.assert_array_equal(in_worker.mean_mesh.vertices, inline.mean_mesh.vertices)


def _plan_in(worker, services, points_W, X_WC, q0):
    """Completion, ranking and motion plan of the default trial, through BackgroundJobs."""
    completion = BackgroundJob("completion", services[0], worker, keep=True)   # as the completion system's
    ranking, planning = BackgroundJob("ranking", services[1], worker), BackgroundJob("planning", services[2], worker)
    estimate = _wait(completion, 1, lambda: ("complete", (points_W, X_WC, 1)), 300)[1]
    selection = _wait(ranking, 1, lambda: ("select", (estimate,)), 300)[1]
    plan = _wait(planning, 1, lambda: ("plan", (selection, estimate, q0, 0.0)), 300)[1]
    return estimate, selection, plan


@pytest.mark.slow
def test_the_worker_plans_the_default_trial_to_the_bit_as_the_event_does(worker, default_scenario):
    from pydrake.systems.analysis import Simulator

    from usn_drake.app.trial import build_trial

    from conftest import DEFAULT_SCENARIO

    trial = build_trial(default_scenario, DEFAULT_SCENARIO)
    simulator = Simulator(trial.diagram)
    context = simulator.get_mutable_context()
    simulator.AdvanceTo(default_scenario.perception.settle_time)
    points_W = np.asarray(trial.diagram.GetOutputPort("object_cloud").Eval(context).xyzs().T, float)
    points_W = points_W[np.all(np.isfinite(points_W), axis=1)]
    X_WC = trial.diagram.GetOutputPort("camera_pose").Eval(context)
    q0 = trial.diagram.GetOutputPort("panda.position_measured").Eval(context).copy()
    services = (trial.completion._service, trial.selector._service, trial.planner._service)
    inline = _plan_in(None, services, points_W, X_WC, q0)
    beside = _plan_in(worker, services, points_W, X_WC, q0)
    (e1, s1, p1), (e2, s2, p2) = inline, beside
    np.testing.assert_array_equal(e2.samples, e1.samples)
    assert [g.rank for g in s2.grasps] == [g.rank for g in s1.grasps] and len(s1.grasps) > 0
    for g1, g2 in zip(s1.grasps, s2.grasps):
        np.testing.assert_array_equal(g2.X_WP, g1.X_WP)
        np.testing.assert_array_equal(g2.epsilon, g1.epsilon)
    assert p1.ok and p2.chosen_rank == p1.chosen_rank and p2.rejected == p1.rejected
    m1, m2 = p1.motion, p2.motion
    assert m2.stages == m1.stages
    for t in np.linspace(0.0, m1.duration, 2001):
        assert np.array_equal(m2.arm.value(t), m1.arm.value(t)) and np.array_equal(m2.hand.value(t), m1.hand.value(t))
