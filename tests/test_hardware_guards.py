"""The hardware path's guards on their own: a silent or nonsensical robot stops the run, naming
the channel, and a command never asks for more than one step at the joints' top speeds."""

import dataclasses

import numpy as np
import pytest
from drake import lcmt_panda_status
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator

from usn_drake.errors import HardwareFault
from usn_drake.lcmtypes import lcmt_barrett_status
from usn_drake.systems.barrett_lcm import barrett_status_message
from usn_drake.systems.hardware_guards import LIMIT_HORIZON, CommandLimiter, StatusWatch

PERIOD = 0.005


def _panda_status(utime: int, q) -> lcmt_panda_status:
    msg = lcmt_panda_status()
    msg.utime = utime
    msg.num_joints = len(q)
    msg.joint_position = [float(x) for x in q]
    return msg


def _watch(timeout=0.25):
    watch = StatusWatch(PERIOD)
    watch.watch("PANDA_STATUS", lcmt_panda_status, lambda m: m.joint_position, timeout)
    watch.watch("BARRETT_STATUS", lcmt_barrett_status, lambda m: m.joint_position, 1.0)
    simulator = Simulator(watch)
    context = simulator.get_mutable_context()
    hand = barrett_status_message(np.zeros(8), np.zeros(8), np.zeros(4), np.zeros(4), 1)
    watch.get_input_port(1).FixValue(context, AbstractValue.Make(hand))
    return watch, simulator, context


def test_a_robot_whose_clock_moves_on_is_never_stopped():
    watch, simulator, context = _watch()
    for k in range(100):    # 0.5 s, a new status every step
        watch.get_input_port(0).FixValue(context, AbstractValue.Make(_panda_status(1000 + 5000 * k, np.zeros(7))))
        simulator.AdvanceTo((k + 1) * PERIOD)


def test_a_robot_that_stops_answering_stops_the_run_after_its_timeout_naming_the_channel():
    watch, simulator, context = _watch(timeout=0.1)
    watch.get_input_port(0).FixValue(context, AbstractValue.Make(_panda_status(77, np.zeros(7))))
    simulator.AdvanceTo(0.095)           # within the timeout
    with pytest.raises(HardwareFault, match=r"PANDA_STATUS: no new status for 0\.10 s .*utime 77"):
        simulator.AdvanceTo(0.2)
    assert context.get_time() <= 0.11


def test_joints_that_are_not_finite_stop_the_run_at_once():
    watch, simulator, context = _watch()
    watch.get_input_port(0).FixValue(context, AbstractValue.Make(_panda_status(1, [0.0] * 6 + [float("nan")])))
    with pytest.raises(HardwareFault, match="PANDA_STATUS: the robot reports joints that are not finite"):
        simulator.AdvanceTo(0.01)
    assert context.get_time() <= PERIOD


def test_the_limiter_passes_a_command_within_reach_exactly_and_clips_a_jump():
    limits = np.array([2.0, 2.0, 3.0])
    limiter = CommandLimiter(limits)
    context = limiter.CreateDefaultContext()
    measured = np.array([0.1, -0.2, 0.3])
    limiter.GetInputPort("measured").FixValue(context, measured)
    near = measured + np.array([0.0312, -0.09, 0.149])
    limiter.GetInputPort("command").FixValue(context, near)
    assert np.array_equal(limiter.GetOutputPort("limited").Eval(context), near)
    limiter.GetInputPort("command").FixValue(context, measured + np.array([1.0, -1.0, 0.0]))
    np.testing.assert_allclose(limiter.GetOutputPort("limited").Eval(context),
                               measured + np.array([2.0 * LIMIT_HORIZON, -2.0 * LIMIT_HORIZON, 0.0]))
    with pytest.raises(ValueError, match="velocity limits must be positive"):
        CommandLimiter(np.array([1.0, 0.0]))


def test_status_timeout_is_checked_in_the_scenario(default_scenario):
    from usn_drake.station.scenario import ScenarioError, validate_scenario

    drivers = dict(default_scenario.model_drivers)
    drivers["barrett"] = dataclasses.replace(drivers["barrett"], status_timeout=0.0)
    with pytest.raises(ScenarioError, match="model_drivers.barrett.status_timeout"):
        validate_scenario(dataclasses.replace(default_scenario, model_drivers=drivers), "x.yaml")
