"""The whole grasp trial as one Drake diagram, and a run of it.

    station.object_cloud, camera_pose ─> ShapeCompletionSystem ─shape_estimate─> GraspSelectorSystem
    GraspSelectorSystem ─grasps─> MotionPlannerSystem <─ station.panda.position_measured
    ShapeCompletionSystem ─shape_estimate─> MotionPlannerSystem   (the mean shape: an obstacle)
    MotionPlannerSystem ─plan─> ArmTrajectorySource ─> station.panda.position
                              ─> HandScheduleSource ─> station.barrett.command
                              ─> OutcomeMonitor <─ station.body_poses (simulation only)
    station.panda.position_measured ─> ArmTrajectorySource   (held from the start until the motion)

The picture is taken after ``perception.settle_time``; the completion, the
grasp ranking and the motion plan each run once, in their own events, at the
next checks (0.01 s apart in simulated time); the motion then plays and the
monitor judges it. On hardware those three jobs run in a worker process instead
(``systems.background``): the diagram steps on meanwhile, so the drivers'
commands keep flowing, and the motion starts when its plan is ready.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from usn_drake.station.scenario import PandaDriver, Scenario, ScenarioError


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
    worker: object = None           # systems.background.PlanningWorker: completion, ranking and planning (hardware)
    command_sources: dict = field(default_factory=dict)   # summary.json's record (``command_sources``)


@dataclass
class HoldStill:
    """The station with its drivers holding still (``run --until perception``)."""

    diagram: object
    command_sources: dict


def load_completer(scenario: Scenario):
    """The network of ``completion.method`` (None for ``oracle``)."""
    c = scenario.completion
    if c.method == "oracle":
        return None
    from usn_drake.completion.sampler import ShapeCompleter

    return ShapeCompleter.from_checkpoint(c.method, c.checkpoint or None)


def grasp_settings(scenario: Scenario):
    """The grasping core's settings from the scenario: every ``grasping`` key they share, and the
    trial's pre-grasp distance."""
    import dataclasses

    from usn_drake.grasping.robust import RobustGraspSettings

    shared = {f.name: getattr(scenario.grasping, f.name) for f in dataclasses.fields(RobustGraspSettings)
              if hasattr(scenario.grasping, f.name)}
    return RobustGraspSettings(**shared, pregrasp_distance=scenario.trial.pregrasp_distance)


def rollout_judge(scenario, station, hardware: bool = False):
    """The motion planner's rollout judge for ``grasping.metric: rollout`` (else None): the
    station's plant config, Barrett driver, trial timing and table; for the oracle only, the true
    object's own model where it stands (no other method is given it)."""
    g = scenario.grasping
    if g.metric != "rollout":
        return None
    from usn_drake.planning.grasp_rollout import RolloutObject
    from usn_drake.planning.rollout_ranking import RolloutJudge, RolloutRanking, RolloutScene

    true_object = None
    if scenario.completion.method == "oracle" and not hardware:
        true_object = RolloutObject(station.object_model.sdf_path, station.X_WO.GetAsMatrix4())
    return RolloutJudge(RolloutScene.from_scenario(scenario, station.table_z),
                        RolloutRanking(grasps=g.rollout_grasps, samples=g.rollout_samples,
                                       processes=g.rollout_processes,
                                       density=scenario.object.density),
                        true_object)


def build_trial(scenario: Scenario, scenario_path: Path | None = None, meshcat=None, completer=None,
                hardware: bool = False, lcm=None, arm_source: Callable | None = None,
                hand_source: Callable | None = None, first_message_timeout: float | None = None,
                fixed_grasps: tuple | None = None) -> TrialDiagram:
    """The station plus the trial's systems, wired by port name.

    With ``hardware`` the station is the LCM hardware interface (``station.hardware``): the
    same ports, real drivers behind them; the outcome monitor, which needs ground truth, is
    left out (``monitor`` is None) and so is the ``oracle`` completion; ``first_message_timeout``
    is its subscribers' wait at initialisation (``hardware.build_hardware_interface``).

    ``arm_source`` / ``hand_source`` replace the systems that turn the plan into the drivers'
    commands (``trajectory_sources``; e.g. another arm controller): each is called with the
    scenario's driver (``PandaDriver`` / ``BarrettDriver``) and returns a LeafSystem (or Diagram)
    with an input ``plan`` and an output named as the station's command input
    (``panda.position`` / ``barrett.command``, ``ports.driver_port_names``). Its other inputs
    are wired from the station's outputs of the same names (``panda.state_estimated``, ...).

    ``fixed_grasps`` (``Grasp`` records) are offered to the motion planner instead of Algorithm
    1's ranking (the completion still runs: its mean shape is the arm's obstacle)."""
    from pydrake.systems.framework import DiagramBuilder

    station = _trial_station(scenario, scenario_path, meshcat, hardware, lcm, first_message_timeout)
    # On hardware the heavy work runs in a process beside the diagram, which keeps the drivers'
    # commands flowing (``systems.background``); in simulation it runs in the events.
    worker = None
    if hardware:
        from usn_drake.systems.background import PlanningWorker

        worker = PlanningWorker()
    builder = DiagramBuilder()
    builder.AddNamedSystem("station", station.diagram)
    completion, selector, planner = _add_planning_systems(builder, scenario, station, completer, worker,
                                                          fixed_grasps, hardware)
    arm_source, hand_source, records = _add_command_sources(builder, scenario, arm_source, hand_source)
    monitor = None if hardware else _add_monitor(builder, scenario, station)
    _connect_trial(builder, scenario, station.diagram, completion, selector, planner, arm_source, hand_source)
    palm_logger = None if monitor is None else _connect_monitor(builder, station.diagram, planner, monitor)
    _export_trial_outputs(builder, scenario, station.diagram, planner)
    diagram = builder.Build()
    diagram.set_name("usn_drake_trial")
    return TrialDiagram(diagram, station, completion, selector, planner, monitor, arm_source, hand_source,
                        palm_logger, worker=worker, command_sources=records)


def _trial_station(scenario: Scenario, scenario_path: Path | None, meshcat, hardware: bool, lcm,
                   first_message_timeout: float | None):
    """The simulated station, or the LCM hardware interface; the oracle, which needs the true
    mesh, only with the first, and the first-message wait only with the second."""
    if hardware:
        from usn_drake.station.hardware import FIRST_MESSAGE_TIMEOUT, build_hardware_interface

        if scenario.completion.method == "oracle":
            raise ScenarioError("completion.method: 'oracle' needs the true mesh, which only a simulation has")
        return build_hardware_interface(scenario, lcm, meshcat=meshcat,
                                        first_message_timeout=first_message_timeout or FIRST_MESSAGE_TIMEOUT)
    if first_message_timeout is not None:
        raise ValueError("first_message_timeout applies to the hardware interface only (hardware=True)")
    from usn_drake.station.builder import build_station

    return build_station(scenario, scenario_path, meshcat=meshcat)


def _add_planning_systems(builder, scenario: Scenario, station, completer, worker, fixed_grasps: tuple | None,
                          hardware: bool) -> tuple[object, object, object]:
    """The shape completion, the grasp selector and the motion planner, added in that order; with
    a ``worker`` each hands its heavy work to that process."""
    from usn_drake.planning.robot_plant import RobotPlantFactory
    from usn_drake.systems.completion_system import ShapeCompletionSystem
    from usn_drake.systems.grasp_selector import GraspSelectorSystem
    from usn_drake.systems.motion_planner import MotionPlannerSystem

    c, p = scenario.completion, scenario.perception
    if c.method == "oracle":
        completion = ShapeCompletionSystem(true_mesh_W=station.object_mesh_in_world(), seed=scenario.random_seed,
                                           request_time=p.settle_time, min_points=p.min_points)
    else:
        completion = ShapeCompletionSystem(completer or load_completer(scenario), samples=c.samples,
                                           seed=scenario.random_seed, request_time=p.settle_time,
                                           min_points=p.min_points, worker=worker)
    builder.AddNamedSystem("shape_completion", completion)
    selector = builder.AddNamedSystem("grasp_selector", GraspSelectorSystem(
        grasp_settings(scenario), station.table_z, worker=worker, fixed_grasps=fixed_grasps))
    # The robot diagram is built now, once (in the worker: when it is sent there), not for each plan;
    # each plan adds its obstacle.
    arm_name, _ = _driver_names(scenario)
    planner = builder.AddNamedSystem("motion_planner", MotionPlannerSystem(
        RobotPlantFactory(scenario, arm_name), scenario.trial, seed=scenario.random_seed, worker=worker,
        judge=rollout_judge(scenario, station, hardware)))
    return completion, selector, planner


def _add_monitor(builder, scenario: Scenario, station):
    """The outcome monitor (simulation only: it judges the trial from the object's true pose)."""
    from usn_drake.planning.robot_plant import PALM_FRAME
    from usn_drake.systems.outcome_monitor import OutcomeMonitor

    _, hand_name = _driver_names(scenario)
    plant = station.plant
    palm = plant.GetFrameByName(PALM_FRAME, plant.GetModelInstanceByName(hand_name))
    obj = plant.GetBodyByName("object")
    return builder.AddNamedSystem("outcome_monitor", OutcomeMonitor(
        int(obj.index()), int(palm.body().index()), palm.GetFixedPoseInBodyFrame(),
        station.object_mesh.centroid, scenario.trial))


def _connect_trial(builder, scenario: Scenario, s, completion, selector, planner, arm_source, hand_source) -> None:
    """The picture to the completion, its estimate to the selector and the planner, the ranked
    grasps to the planner, its plan to the command sources and theirs to the station (``s``)."""
    arm_ports, hand_ports = _driver_ports(scenario)
    builder.Connect(s.GetOutputPort("object_cloud"), completion.GetInputPort("object_cloud"))
    builder.Connect(s.GetOutputPort("camera_pose"), completion.GetInputPort("camera_pose"))
    builder.Connect(completion.GetOutputPort("shape_estimate"), selector.GetInputPort("shape_estimate"))
    builder.Connect(completion.GetOutputPort("shape_estimate"), planner.GetInputPort("shape_estimate"))
    builder.Connect(selector.GetOutputPort("grasps"), planner.GetInputPort("grasps"))
    builder.Connect(s.GetOutputPort(arm_ports.position_measured), planner.GetInputPort("panda.position_measured"))
    for system, command in ((arm_source, arm_ports.command), (hand_source, hand_ports.command)):
        _connect_command_source(builder, planner.GetOutputPort("plan"), system, s, command)


def _connect_monitor(builder, s, planner, monitor):
    """The monitor fed the plan and the true body poses; exports its verdict as ``outcome`` and
    returns the log of the object in the palm (``trial.png``)."""
    from pydrake.systems.primitives import LogVectorOutput

    from usn_drake.station import ports

    builder.Connect(planner.GetOutputPort("plan"), monitor.GetInputPort("plan"))
    builder.Connect(s.GetOutputPort(ports.SIM_ONLY_BODY_POSES), monitor.GetInputPort("body_poses"))
    palm_logger = LogVectorOutput(monitor.GetOutputPort("object_in_palm"), builder, 0.05)
    palm_logger.set_name("object_in_palm_log")
    builder.ExportOutput(monitor.GetOutputPort("outcome"), "outcome")
    return palm_logger


def _export_trial_outputs(builder, scenario: Scenario, s, planner) -> None:
    """What a run reads from the trial: the picture, the robot's state and the plan."""
    arm_ports, hand_ports = _driver_ports(scenario)
    for name in ("object_cloud", "camera_pose", arm_ports.position_measured, arm_ports.state_estimated,
                 hand_ports.state_measured):
        builder.ExportOutput(s.GetOutputPort(name), name)
    builder.ExportOutput(planner.GetOutputPort("plan"), "plan")


def build_hold_still(station, scenario: Scenario, arm_source: Callable | None = None,
                     hand_source: Callable | None = None) -> HoldStill:
    """The station alone with its drivers holding still (``run --until perception``): the trial's
    command sources (``arm_source`` / ``hand_source`` as in ``build_trial``) with no plan, so the
    arm stays where it is measured at the start and the hand at its initial command. Exports
    the station's ``object_cloud`` and ``camera_pose``."""
    from pydrake.common.value import AbstractValue
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource

    from usn_drake.station import ports

    builder = DiagramBuilder()
    s = builder.AddNamedSystem("station", station.diagram)
    no_plan = builder.AddNamedSystem("no_plan", ConstantValueSource(AbstractValue.Make(None)))
    arm, hand, records = _add_command_sources(builder, scenario, arm_source, hand_source)
    for system, name in zip((arm, hand), _driver_names(scenario)):
        command = ports.driver_port_names(name, scenario.model_drivers[name]).command
        _connect_command_source(builder, no_plan.get_output_port(), system, s, command)
    for name in ("object_cloud", "camera_pose"):
        builder.ExportOutput(s.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("usn_drake_hold_still")
    return HoldStill(diagram, records)


def _add_command_sources(builder, scenario: Scenario, arm_factory: Callable | None,
                         hand_factory: Callable | None) -> tuple[object, object, dict[str, str]]:
    """The arm's and the hand's command sources (the plan players unless a factory is given),
    added as ``arm_trajectory`` / ``hand_schedule``, and their record for summary.json."""
    from usn_drake.systems.trajectory_sources import ArmTrajectorySource, HandScheduleSource

    arm_name, hand_name = _driver_names(scenario)
    defaults = {
        # The arm holds where it is measured at the start (on hardware it may stand anywhere).
        "arm_trajectory": (arm_name, lambda driver: ArmTrajectorySource(model_name=arm_name)),
        "hand_schedule": (hand_name, lambda driver: HandScheduleSource(
            np.array([driver.initial_spread, 0.0, 0.0, 0.0]), model_name=hand_name)),
    }
    systems, records = [], {}
    for (role, (driver_name, default)), factory in zip(defaults.items(), (arm_factory, hand_factory)):
        system = builder.AddNamedSystem(role, (factory or default)(scenario.model_drivers[driver_name]))
        records[role] = _qualified_name(type(system))
        if factory is not None:     # a Diagram's class alone says nothing of what it holds
            records[role] += f" (made by {_qualified_name(factory)})"
        systems.append(system)
    return systems[0], systems[1], records


def _qualified_name(thing) -> str:
    return f"{getattr(thing, '__module__', '?')}.{getattr(thing, '__qualname__', type(thing).__qualname__)}"


def _connect_command_source(builder, plan_port, system, station, command: str) -> None:
    """Wire a command source: ``plan`` from ``plan_port``, its output ``command`` to the station's
    input of that name, every other input from the station's output of its name."""
    role = f"the {system.get_name()} system ({type(system).__name__})"
    inputs = [system.get_input_port(i).get_name() for i in range(system.num_input_ports())]
    if "plan" not in inputs:
        raise ValueError(f"{role} has no input port 'plan' (its inputs: {', '.join(inputs) or 'none'})")
    if not system.HasOutputPort(command):
        outputs = [system.get_output_port(i).get_name() for i in range(system.num_output_ports())]
        raise ValueError(f"{role} has no output port {command!r} for the station's command input "
                         f"(its outputs: {', '.join(outputs) or 'none'})")
    builder.Connect(plan_port, system.GetInputPort("plan"))
    builder.Connect(system.GetOutputPort(command), station.GetInputPort(command))
    for name in inputs:
        if name == "plan":
            continue
        if not station.HasOutputPort(name):
            available = [station.get_output_port(i).get_name() for i in range(station.num_output_ports())]
            raise ValueError(f"{role}: input {name!r} matches no station output (the station's outputs: "
                             f"{', '.join(available)})")
        builder.Connect(station.GetOutputPort(name), system.GetInputPort(name))


def _driver_ports(scenario: Scenario) -> tuple:
    """The arm's and the hand's driver port names (``ports.driver_port_names``)."""
    from usn_drake.station import ports

    return tuple(ports.driver_port_names(name, scenario.model_drivers[name]) for name in _driver_names(scenario))


def _driver_names(scenario: Scenario) -> tuple[str, str]:
    arm = next(n for n, d in scenario.model_drivers.items() if isinstance(d, PandaDriver))
    return arm, scenario.model_drivers[arm].hand_model_name
