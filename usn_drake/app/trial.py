"""The whole grasp trial as one Drake diagram, and a run of it.

    station.object_cloud, camera_pose ─> ShapeCompletionSystem ─shape_estimate─> GraspSelectorSystem
    GraspSelectorSystem ─grasps─> MotionPlannerSystem <─ station.panda.position_measured
    ShapeCompletionSystem ─shape_estimate─> MotionPlannerSystem   (the mean shape: an obstacle)
    MotionPlannerSystem ─plan─> ArmTrajectorySource ─> station.panda.position
                              ─> HandScheduleSource ─> station.barrett.command
    station.panda.position_measured ─> ArmTrajectorySource   (held from the start until the motion)
                              ─> OutcomeMonitor <─ station.body_poses (simulation only)

The picture is taken after ``perception.settle_time``; the completion, the
grasp ranking and the motion plan each run once, in their own events, at the
next checks (0.01 s apart in simulated time); the motion then plays and the
monitor judges it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from usn_drake.station.scenario import BarrettDriver, PandaDriver, Scenario, ScenarioError


@dataclass
class TrialDiagram:
    diagram: object
    station: object                 # station.builder.Station
    completion: object
    selector: object
    planner: object
    monitor: object
    arm_source: object
    hand_source: object
    palm_logger: object             # VectorLogSink of the monitor's object_in_palm


def load_completer(scenario: Scenario):
    """The network of ``completion.method`` (None for ``oracle``)."""
    c = scenario.completion
    if c.method == "oracle":
        return None
    from usn_drake.completion.sampler import ShapeCompleter

    return ShapeCompleter.from_checkpoint(c.method, c.checkpoint or None)


def build_trial(scenario: Scenario, scenario_path: Path | None = None, meshcat=None, completer=None,
                hardware: bool = False, lcm=None, arm_source: Callable | None = None,
                hand_source: Callable | None = None) -> TrialDiagram:
    """The station plus the trial's systems, wired by port name.

    With ``hardware`` the station is the LCM hardware interface (``station.hardware``): the
    same ports, real drivers behind them; the outcome monitor, which needs ground truth, is
    left out (``monitor`` is None) and so is the ``oracle`` completion.

    ``arm_source`` / ``hand_source`` replace the systems that turn the plan into the drivers'
    commands (``trajectory_sources``; e.g. another arm controller): each is called with the
    scenario's driver (``PandaDriver`` / ``BarrettDriver``) and returns a LeafSystem (or Diagram)
    with an input ``plan`` and an output named as the station's command input
    (``panda.position`` / ``barrett.command``, ``ports.driver_port_names``). Its other inputs
    are wired from the station's outputs of the same names (``panda.state_estimated``, ...)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    from usn_drake.grasping.robust import RobustGraspSettings
    from usn_drake.planning.robot_plant import PALM_FRAME, make_robot_plant
    from usn_drake.station import ports
    from usn_drake.station.builder import build_station
    from usn_drake.systems.completion_system import ShapeCompletionSystem
    from usn_drake.systems.grasp_selector import GraspSelectorSystem
    from usn_drake.systems.motion_planner import MotionPlannerSystem
    from usn_drake.systems.outcome_monitor import OutcomeMonitor
    from usn_drake.systems.trajectory_sources import ArmTrajectorySource, HandScheduleSource

    if hardware:
        from usn_drake.station.hardware import build_hardware_interface

        if scenario.completion.method == "oracle":
            raise ScenarioError("completion.method: 'oracle' needs the true mesh, which only a simulation has")
        station = build_hardware_interface(scenario, lcm, meshcat=meshcat)
    else:
        station = build_station(scenario, scenario_path, meshcat=meshcat)
    arm_name, hand_name = _driver_names(scenario)
    arm_ports = ports.driver_port_names(arm_name, scenario.model_drivers[arm_name])
    hand_ports = ports.driver_port_names(hand_name, scenario.model_drivers[hand_name])
    builder = DiagramBuilder()
    builder.AddNamedSystem("station", station.diagram)
    s = station.diagram
    c, g, t = scenario.completion, scenario.grasping, scenario.trial
    if c.method == "oracle":
        completion = ShapeCompletionSystem(true_mesh_W=station.object_mesh_in_world(), seed=scenario.random_seed,
                                           request_time=scenario.perception.settle_time,
                                           min_points=scenario.perception.min_points)
    else:
        completion = ShapeCompletionSystem(completer or load_completer(scenario), samples=c.samples,
                                           seed=scenario.random_seed, request_time=scenario.perception.settle_time,
                                           min_points=scenario.perception.min_points)
    builder.AddNamedSystem("shape_completion", completion)
    settings = RobustGraspSettings(candidates=g.candidates, metric=g.metric, mu=g.mu, top=g.top,
                                   table_clearance=g.table_clearance, pregrasp_distance=t.pregrasp_distance,
                                   approach_points=g.approach_points)
    selector = builder.AddNamedSystem("grasp_selector", GraspSelectorSystem(settings, station.table_z))
    planner = builder.AddNamedSystem("motion_planner", MotionPlannerSystem(
        lambda mesh: make_robot_plant(scenario, arm_name, mesh), t, seed=scenario.random_seed))
    arm_driver: PandaDriver = scenario.model_drivers[arm_name]
    hand_driver: BarrettDriver = scenario.model_drivers[hand_name]
    # The arm holds where it is measured at the start (on hardware it may stand anywhere).
    arm_system = (arm_source or (lambda driver: ArmTrajectorySource(model_name=arm_name)))(arm_driver)
    hand_system = (hand_source or (lambda driver: HandScheduleSource(
        np.array([driver.initial_spread, 0.0, 0.0, 0.0]), model_name=hand_name)))(hand_driver)
    arm_source = builder.AddNamedSystem("arm_trajectory", arm_system)
    hand_source = builder.AddNamedSystem("hand_schedule", hand_system)

    monitor = None
    if not hardware:
        plant = station.plant
        palm = plant.GetFrameByName(PALM_FRAME, plant.GetModelInstanceByName(hand_name))
        obj = plant.GetBodyByName("object")
        monitor = builder.AddNamedSystem("outcome_monitor", OutcomeMonitor(
            int(obj.index()), int(palm.body().index()), palm.GetFixedPoseInBodyFrame(),
            station.object_mesh.centroid, t))

    builder.Connect(s.GetOutputPort("object_cloud"), completion.GetInputPort("object_cloud"))
    builder.Connect(s.GetOutputPort("camera_pose"), completion.GetInputPort("camera_pose"))
    builder.Connect(completion.GetOutputPort("shape_estimate"), selector.GetInputPort("shape_estimate"))
    builder.Connect(completion.GetOutputPort("shape_estimate"), planner.GetInputPort("shape_estimate"))
    builder.Connect(selector.GetOutputPort("grasps"), planner.GetInputPort("grasps"))
    builder.Connect(s.GetOutputPort(arm_ports.position_measured), planner.GetInputPort("panda.position_measured"))
    for system, command in ((arm_source, arm_ports.command), (hand_source, hand_ports.command)):
        _connect_command_source(builder, planner, system, s, command)
    palm_logger = None
    if monitor is not None:
        builder.Connect(planner.GetOutputPort("plan"), monitor.GetInputPort("plan"))
        builder.Connect(s.GetOutputPort(ports.SIM_ONLY_BODY_POSES), monitor.GetInputPort("body_poses"))
        palm_logger = LogVectorOutput(monitor.GetOutputPort("object_in_palm"), builder, 0.05)
        palm_logger.set_name("object_in_palm_log")
        builder.ExportOutput(monitor.GetOutputPort("outcome"), "outcome")
    for name in ("object_cloud", "camera_pose", arm_ports.position_measured, arm_ports.state_estimated,
                 hand_ports.state_measured):
        builder.ExportOutput(s.GetOutputPort(name), name)
    builder.ExportOutput(planner.GetOutputPort("plan"), "plan")
    diagram = builder.Build()
    diagram.set_name("usn_drake_trial")
    return TrialDiagram(diagram, station, completion, selector, planner, monitor, arm_source, hand_source,
                        palm_logger)


def build_hold_still(station, scenario: Scenario):
    """The station alone with its drivers holding still (``run --until perception``): the arm where
    it is measured at the start, the hand at its initial command; the same sources as the trial's,
    with no plan. Exports the station's ``object_cloud`` and ``camera_pose``."""
    from pydrake.common.value import AbstractValue
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource

    from usn_drake.station import ports
    from usn_drake.systems.trajectory_sources import ArmTrajectorySource, HandScheduleSource

    builder = DiagramBuilder()
    s = builder.AddNamedSystem("station", station.diagram)
    no_plan = builder.AddNamedSystem("no_plan", ConstantValueSource(AbstractValue.Make(None)))
    for name, driver in scenario.model_drivers.items():
        names = ports.driver_port_names(name, driver)
        if isinstance(driver, PandaDriver):
            source = builder.AddNamedSystem(f"{name}_hold", ArmTrajectorySource(model_name=name))
            builder.Connect(s.GetOutputPort(names.position_measured), source.GetInputPort(names.position_measured))
        else:
            source = builder.AddNamedSystem(f"{name}_hold", HandScheduleSource(
                np.array([driver.initial_spread, 0.0, 0.0, 0.0]), model_name=name))
        builder.Connect(no_plan.get_output_port(), source.GetInputPort("plan"))
        builder.Connect(source.GetOutputPort(names.command), s.GetInputPort(names.command))
    for name in ("object_cloud", "camera_pose"):
        builder.ExportOutput(s.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("usn_drake_hold_still")
    return diagram


def _connect_command_source(builder, planner, system, station, command: str) -> None:
    """Wire a command source: ``plan`` from the planner, its output ``command`` to the station's
    input of that name, every other input from the station's output of its name."""
    role = f"the {system.get_name()} system ({type(system).__name__})"
    inputs = [system.get_input_port(i).get_name() for i in range(system.num_input_ports())]
    if "plan" not in inputs:
        raise ValueError(f"{role} has no input port 'plan' (its inputs: {', '.join(inputs) or 'none'})")
    if not system.HasOutputPort(command):
        outputs = [system.get_output_port(i).get_name() for i in range(system.num_output_ports())]
        raise ValueError(f"{role} has no output port {command!r} for the station's command input "
                         f"(its outputs: {', '.join(outputs) or 'none'})")
    builder.Connect(planner.GetOutputPort("plan"), system.GetInputPort("plan"))
    builder.Connect(system.GetOutputPort(command), station.GetInputPort(command))
    for name in inputs:
        if name == "plan":
            continue
        if not station.HasOutputPort(name):
            available = [station.get_output_port(i).get_name() for i in range(station.num_output_ports())]
            raise ValueError(f"{role}: input {name!r} matches no station output (the station's outputs: "
                             f"{', '.join(available)})")
        builder.Connect(station.GetOutputPort(name), system.GetInputPort(name))


def source_names(trial: TrialDiagram) -> dict[str, str]:
    """The classes of the trial's command sources (``module.Class``), for the run's records."""
    return {name: f"{type(system).__module__}.{type(system).__qualname__}"
            for name, system in (("arm_trajectory", trial.arm_source), ("hand_schedule", trial.hand_source))}


def _driver_names(scenario: Scenario) -> tuple[str, str]:
    arm = next(n for n, d in scenario.model_drivers.items() if isinstance(d, PandaDriver))
    return arm, scenario.model_drivers[arm].hand_model_name
