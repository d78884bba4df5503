"""The command sources between the motion planner and the drivers, and putting another in their place.

The plan players hold a command until the motion starts (the arm: where it was
measured at the start), build_trial takes other sources and wires them by port
name, and the motion is played at wall-clock pace from its start however long
the planning blocked the simulator.
"""

import time

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource, TrajectorySource, ZeroOrderHold
from pydrake.trajectories import PiecewisePolynomial

from usn_drake.app.trial import build_trial
from usn_drake.app.trial_run import play_in_real_time
from usn_drake.systems.trajectory_sources import ArmTrajectorySource, PlanPlayer

from conftest import DEFAULT_SCENARIO

Q0 = np.array([0.11, -0.52, 0.03, -2.1, 0.07, 1.6, 0.74])


def test_arm_source_holds_where_the_arm_was_measured_at_the_start():
    """The measured position moves (a ramp); the command stays at its value at t = 0 until a plan."""
    builder = DiagramBuilder()
    ramp = PiecewisePolynomial.FirstOrderHold([0.0, 10.0], np.stack([Q0, Q0 + 10.0], axis=1))
    measured = builder.AddSystem(TrajectorySource(ramp))
    no_plan = builder.AddSystem(ConstantValueSource(AbstractValue.Make(None)))
    arm = builder.AddSystem(ArmTrajectorySource())
    builder.Connect(measured.get_output_port(), arm.GetInputPort("panda.position_measured"))
    builder.Connect(no_plan.get_output_port(), arm.GetInputPort("plan"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    simulator.AdvanceTo(1.0)
    context = arm.GetMyContextFromRoot(simulator.get_context())
    np.testing.assert_array_equal(arm.GetOutputPort("panda.position").Eval(context), Q0)
    assert ArmTrajectorySource(model_name="left_arm").HasOutputPort("left_arm.position")
    with pytest.raises(ValueError, match="measured_port"):
        PlanPlayer(7, "x")


def test_arm_source_refuses_to_command_before_it_has_latched_a_measurement():
    """Without Simulator.Initialize the latch has not run: the output says so instead of
    commanding the arm to all-zero joint angles."""
    arm = ArmTrajectorySource()
    context = arm.CreateDefaultContext()
    arm.GetInputPort("plan").FixValue(context, None)
    arm.GetInputPort("panda.position_measured").FixValue(context, Q0)
    with pytest.raises(RuntimeError, match=r"no measured position latched yet; run Simulator.Initialize\(\)"):
        arm.GetOutputPort("panda.position").Eval(context)


def test_play_in_real_time_paces_the_motion_from_its_start():
    """Planning blocks the wall clock for 0.4 s; the next 0.3 s of simulated motion must still
    take 0.3 s of wall time, not be raced through to catch up."""
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(np.zeros(1)))
    hold = builder.AddSystem(ZeroOrderHold(0.01, 1))     # periodic updates, as the trial's systems have
    builder.Connect(source.get_output_port(), hold.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(1.0)
    simulator.Initialize()
    time.sleep(0.4)                         # the planning events
    t = time.perf_counter()
    play_in_real_time(simulator, 0.3)
    assert time.perf_counter() - t >= 0.25
    fast = Simulator(diagram)              # no target rate: as fast as it goes
    fast.Initialize()
    t = time.perf_counter()
    play_in_real_time(fast, 0.3)
    assert time.perf_counter() - t < 0.25


class FilteredArm(PlanPlayer):
    """Another arm controller as a user would start one: the plan player's rule with the arm's
    state as a second input (wired by its name from the station), which a feedback law would read."""

    def __init__(self):
        super().__init__(7, "panda.position", measured_port="panda.position_measured")
        self.DeclareVectorInputPort("panda.state_estimated", 14)

    def trajectory(self, motion):
        return motion.arm


class NoPlanInput(LeafSystem):
    def __init__(self):
        super().__init__()
        self.DeclareVectorOutputPort("panda.position", 7, lambda context, out: out.SetFromVector(Q0))


class WrongOutput(PlanPlayer):
    def __init__(self):
        super().__init__(7, "arm_command", Q0)


class UnknownInput(PlanPlayer):
    def __init__(self):
        super().__init__(7, "panda.position", Q0)
        self.DeclareVectorInputPort("joystick", 3)


@pytest.fixture(scope="module")
def completer():
    from usn_drake.completion.sampler import ShapeCompleter

    return ShapeCompleter.from_checkpoint("usn")


def test_build_trial_takes_another_arm_source_and_wires_it_by_port_name(default_scenario, completer):
    made = []

    def factory(driver):
        made.append(driver)
        return FilteredArm()

    trial = build_trial(default_scenario, DEFAULT_SCENARIO, completer=completer, arm_source=factory)
    assert isinstance(trial.arm_source, FilteredArm) and made == [default_scenario.model_drivers["panda"]]
    context = trial.diagram.CreateDefaultContext()
    station_context = trial.station.diagram.GetMyContextFromRoot(context)
    arm_context = trial.arm_source.GetMyContextFromRoot(context)
    np.testing.assert_array_equal(trial.arm_source.GetInputPort("panda.state_estimated").Eval(arm_context),
                                  trial.station.diagram.GetOutputPort("panda.state_estimated").Eval(station_context))
    assert trial.command_sources == {
        "arm_trajectory": "test_command_sources.FilteredArm (made by test_command_sources."
                          "test_build_trial_takes_another_arm_source_and_wires_it_by_port_name.<locals>.factory)",
        "hand_schedule": "usn_drake.systems.trajectory_sources.HandScheduleSource"}


@pytest.mark.parametrize("source,message", [
    (NoPlanInput, "arm_trajectory system (NoPlanInput) has no input port 'plan'"),
    (WrongOutput, "no output port 'panda.position' for the station's command input (its outputs: arm_command)"),
    (UnknownInput, "input 'joystick' matches no station output"),
])
def test_build_trial_refuses_a_source_it_cannot_wire(default_scenario, completer, source, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        build_trial(default_scenario, DEFAULT_SCENARIO, completer=completer, arm_source=lambda driver: source())


def test_a_run_with_another_arm_source_says_so(tmp_path):
    """run_scenario passes the sources to build_trial, and summary.json names the classes: the
    run's scenario.yaml alone would not run the same trial again."""
    import json

    import trimesh

    from usn_drake.app.trial_run import run_scenario
    from usn_drake.station.scenario import load_scenario

    trimesh.creation.box([0.06, 0.06, 0.06]).export(tmp_path / "box.obj")
    overlay = tmp_path / "box.yaml"
    overlay.write_text("object:\n  source: mesh\n  name: test_box\n  mesh_file: box.obj\ncompletion:\n"
                       "  method: oracle\ngrasping:\n  candidates: 120\n")
    scenario = load_scenario(DEFAULT_SCENARIO, overlay)
    result = run_scenario(scenario, DEFAULT_SCENARIO, tmp_path / "run", until="planning",
                          arm_source=lambda driver: FilteredArm())
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["command_sources"]["arm_trajectory"].startswith("test_command_sources.FilteredArm (made by ")
    assert result.summary["command_sources"] == summary["command_sources"]
    # Stopped after the picture, the run holds still through the same sources, and says so.
    held = run_scenario(scenario, DEFAULT_SCENARIO, tmp_path / "held", until="perception",
                        arm_source=lambda driver: FilteredArm())
    assert held.summary["command_sources"] == summary["command_sources"]
