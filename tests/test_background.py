"""Jobs off the simulator's thread (hardware): each starts once, is polled, and ends as it would inline."""

import threading
import time

import numpy as np
import pytest

from usn_drake.systems.background import BackgroundJob


def test_a_job_starts_once_runs_on_a_worker_and_hands_back_its_result_or_error():
    job, started, threads = BackgroundJob("test"), [], []
    release = threading.Event()

    def start():
        started.append(threading.current_thread().name)
        return lambda: (threads.append(threading.current_thread().name), release.wait(10), 42)[-1]

    assert job.poll(1, start) == (False, None) and job.running
    assert job.poll(1, start) == (False, None)           # polled again: not started again
    release.set()
    deadline = time.monotonic() + 10
    while (out := job.poll(1, start))[0] is False and time.monotonic() < deadline:
        time.sleep(0.01)
    assert out == (True, 42) and not job.running
    assert started == [threading.current_thread().name]   # the inputs are read on the caller's thread
    assert threads[0].startswith("test") and threads[0] != started[0]

    def failing():
        return lambda: 1 / 0

    with pytest.raises(ZeroDivisionError):
        deadline = time.monotonic() + 10
        while not job.poll(2, failing)[0] and time.monotonic() < deadline:
            time.sleep(0.01)


def test_the_completion_in_the_background_gives_what_it_gives_inline():
    """The same request, seed and cloud: the same samples, whether the network ran in the event
    or beside the simulator; while it runs, the estimate stays None and simulated time moves on."""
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
    for background in (False, True):
        system = ShapeCompletionSystem(completer, samples=3, seed=5, request_time=0.0, background=background)
        simulator = Simulator(system)
        context = simulator.get_mutable_context()
        system.GetInputPort("object_cloud").FixValue(context, AbstractValue.Make(cloud))
        system.GetInputPort("camera_pose").FixValue(context, AbstractValue.Make(X_WC))
        simulator.AdvanceTo(0.001)
        estimate = system.GetOutputPort("shape_estimate").Eval(context)
        if background:
            assert estimate is None                           # started, not done: the step did not wait
            deadline = time.monotonic() + 60
            while estimate is None and time.monotonic() < deadline:
                simulator.AdvanceTo(context.get_time() + 0.01)
                estimate = system.GetOutputPort("shape_estimate").Eval(context)
            assert context.get_time() > 0.01
        estimates.append(estimate)
    inline, beside = estimates
    assert beside is not None and beside.request == inline.request == 1
    np.testing.assert_array_equal(beside.samples, inline.samples)
