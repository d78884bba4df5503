"""The trial: motion plans with known answers, and the real pipeline end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from conftest import DEFAULT_SCENARIO

PLAN_POSITION_TOLERANCE = 0.005        # m: the bound on where the plan puts the palm
PLAN_ANGLE_TOLERANCE = np.deg2rad(2.0)  # rad
BOX_SIZE = (0.06, 0.08, 0.12)          # m: a box the Barrett spans comfortably


def _palm_down(p) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = np.diag([1.0, -1.0, -1.0])   # palm +z points down, x along world x
    X[:3, 3] = p
    return X


def _angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1)))


@pytest.fixture(scope="module")
def box_planner(default_scenario):
    from usn_drake.planning.grasp_motion import GraspMotionPlanner
    from usn_drake.planning.robot_plant import make_robot_plant

    box = trimesh.creation.box(BOX_SIZE).apply_translation([0.55, 0.0, BOX_SIZE[2] / 2])
    robot = make_robot_plant(default_scenario, obstacle_W=box)
    q0 = np.asarray(default_scenario.model_drivers["panda"].initial_position)
    return robot, GraspMotionPlanner(robot, default_scenario.trial, q0)


def test_the_robot_diagram_is_built_once_and_each_plan_brings_its_obstacle(default_scenario):
    """The factory builds the robot diagram up front (on hardware that build would pause the
    command stream); each obstacle lives in its plan's contexts. Resting on the table, it never
    pairs with the table (nor with anything else welded to the world), as when it was part of the
    model; and it does pair with the arm."""
    from usn_drake.planning.robot_plant import RobotPlantFactory

    factory = RobotPlantFactory(default_scenario)
    box = trimesh.creation.box(BOX_SIZE).apply_translation([0.55, 0.0, BOX_SIZE[2] / 2])
    with_box, without = factory(box), factory(None)
    assert with_box.diagram is without.diagram is factory(box).diagram
    q0 = np.asarray(default_scenario.model_drivers["panda"].initial_position)
    open_hand = np.zeros(8)
    far = with_box.min_distance(with_box.new_context(), q0, open_hand)
    assert 0.01 < far <= without.min_distance(without.new_context(), q0, open_hand)
    # The palm 1 cm into the box's top: the hand-box pair counts.
    from usn_drake.planning.grasp_motion import GraspMotionPlanner

    planner = GraspMotionPlanner(with_box, default_scenario.trial, q0)
    q = planner.solve_ik(_palm_down([0.55, 0.0, BOX_SIZE[2] - 0.01]), q0, open_hand, touching=True,
                         collisions=False)
    assert q is not None
    assert with_box.min_distance(with_box.new_context(), q, open_hand) < 0.0
    assert without.min_distance(without.new_context(), q, open_hand) > 0.0


def _palm_at(robot, q) -> np.ndarray:
    context = robot.new_context()
    plant_context = robot.plant.GetMyMutableContextFromRoot(context)
    robot.plant.SetPositions(plant_context, robot.arm, q)
    return robot.palm_frame.CalcPoseInWorld(plant_context).GetAsMatrix4()


def test_plan_reaches_the_grasp_pose_and_follows_the_protocol(box_planner, default_scenario):
    robot, planner = box_planner
    X_grasp = _palm_down([0.55, 0.0, BOX_SIZE[2] + 0.01])
    motion = planner.plan(X_grasp, spread=0.0)
    trial = default_scenario.trial
    assert [s.name for s in motion.stages] == ["reach", "approach", "close", "lift", "return", "rotate"]
    # At the grasp (the close stage) the palm is where the planner was asked to put it.
    X = _palm_at(robot, motion.arm.value(motion.stage("close").start).ravel())
    assert np.linalg.norm(X[:3, 3] - X_grasp[:3, 3]) < PLAN_POSITION_TOLERANCE
    assert _angle(X[:3, :3], X_grasp[:3, :3]) < PLAN_ANGLE_TOLERANCE
    # Pre-grasp 20 cm back along the approach; lifted 20 cm; back at the grasp before rotating.
    X_pre = _palm_at(robot, motion.arm.value(motion.stage("reach").end).ravel())
    np.testing.assert_allclose(X_pre[:3, 3], X_grasp[:3, 3] - trial.pregrasp_distance * X_grasp[:3, 2],
                               atol=PLAN_POSITION_TOLERANCE)
    X_lift = _palm_at(robot, motion.arm.value(motion.stage("lift").end).ravel())
    assert X_lift[2, 3] - X_grasp[2, 3] == pytest.approx(trial.lift_height, abs=PLAN_POSITION_TOLERANCE)
    q_back = motion.arm.value(motion.stage("return").end).ravel()
    np.testing.assert_allclose(q_back, motion.q_grasp, atol=1e-6)
    # The last joint turns +90 then -90 degrees about the grasp configuration, within its limits.
    q7 = [motion.arm.value(t).ravel()[6] for t in np.linspace(motion.stage("rotate").start,
                                                                motion.stage("rotate").end, 200)]
    assert max(q7) - motion.q_grasp[6] == pytest.approx(np.deg2rad(trial.rotation_deg), abs=1e-3)
    assert motion.q_grasp[6] - min(q7) == pytest.approx(np.deg2rad(trial.rotation_deg), abs=1e-3)
    # The whole trajectory stays inside the joint limits and starts and ends at rest.
    times = np.linspace(0, motion.duration, 600)
    q = np.array([motion.arm.value(t).ravel() for t in times])
    assert np.all(q >= planner.lower - 1e-6) and np.all(q <= planner.upper + 1e-6)
    assert np.abs(motion.arm.EvalDerivative(0.0)).max() < 1e-9
    assert np.abs(motion.arm.EvalDerivative(motion.duration)).max() < 1e-9
    # The hand: spread held, motors closed during the close stage and kept closed.
    close = motion.stage("close")
    np.testing.assert_allclose(motion.hand.value(close.start).ravel(), [0, 0, 0, 0], atol=1e-12)
    assert motion.hand.value(close.end).ravel()[1:] == pytest.approx([trial.finger_close_angle] * 3)


def test_planner_reports_why_a_grasp_cannot_be_executed(box_planner):
    from usn_drake.planning.grasp_motion import MotionPlanningError

    _, planner = box_planner
    with pytest.raises(MotionPlanningError) as out_of_reach:
        planner.plan(_palm_down([1.6, 0.0, 0.3]), spread=0.0)
    assert out_of_reach.value.reason == "grasp_ik_failed"
    with pytest.raises(MotionPlanningError) as in_the_table:   # palm 5 cm under the table top
        planner.plan(_palm_down([0.45, 0.2, -0.05]), spread=0.0)
    assert in_the_table.value.reason == "grasp_ik_failed"


def test_trial_diagram_runs_on_the_hardware_interface_unchanged(default_scenario):
    """The same trial diagram over LCM: the station's twin has the ports the trial connects to."""
    from pydrake.lcm import DrakeLcm

    from usn_drake.app.trial import build_trial
    from usn_drake.completion.sampler import ShapeCompleter

    trial = build_trial(default_scenario, DEFAULT_SCENARIO, hardware=True, lcm=DrakeLcm("memq://trial_hw"),
                        completer=ShapeCompleter.from_checkpoint("usn"))
    assert trial.monitor is None
    names = {trial.diagram.get_output_port(i).get_name() for i in range(trial.diagram.num_output_ports())}
    assert {"plan", "object_cloud", "panda.position_measured"} <= names and "outcome" not in names


def _box_overlay(tmp_path: Path, extra: str = "") -> Path:
    mesh = tmp_path / "box.obj"
    trimesh.creation.box(BOX_SIZE).export(mesh)
    overlay = tmp_path / "box.yaml"
    overlay.write_text(f"object:\n  source: mesh\n  name: test_box\n  mesh_file: box.obj\n  yaw_deg: 20.0\n"
                       f"completion:\n  method: oracle\ngrasping:\n  candidates: 240\n{extra}")
    return overlay


@pytest.mark.slow
def test_oracle_trial_on_a_box_succeeds(tmp_path):
    from usn_drake.cli import main

    out = tmp_path / "run"
    assert main(["run", str(DEFAULT_SCENARIO), str(_box_overlay(tmp_path)), "--out", str(out), "--quiet"]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["status"] == "success", result
    assert result["monitor"]["object_rise"] > 0.15
    assert [s["name"] for s in result["stages"]] == ["reach", "approach", "close", "lift", "return", "rotate"]
    assert set(result["timings"]) >= {"completion", "grasp_evaluation", "motion_planning", "simulation"}
    for name in ("summary.json", "grasps.json", "mean.obj", "trial.png", "perception.png", "object_cloud.npz"):
        assert (out / name).is_file(), name
    grasps = json.loads((out / "grasps.json").read_text())["grasps"]
    chosen = next(g for g in grasps if g["rank"] == result["chosen_grasp"]["rank"])
    np.testing.assert_allclose(chosen["X_WP"], result["chosen_grasp"]["X_WP"])
    # Every better-ranked grasp was rejected for a stated reason; those the motion planner tried
    # (not the table check, which looks at the whole ranking) all rank above the chosen one.
    rejected = {r["rank"]: r["reason"] for r in result["rejected"]["grasps"]}
    assert set(range(chosen["rank"])) <= set(rejected)
    tried = [r for r, why in rejected.items() if not why.endswith("below_table")]
    assert all(r < chosen["rank"] for r in tried)
    assert result["rejected"]["count"] == sum(result["rejected"]["by_reason"].values())
    # The motion planner worked on those grasps and the chosen one, of the grasps offered to it.
    assert result["grasps_tried_by_the_motion_planner"] == len(tried) + 1
    assert result["grasps_offered_to_the_motion_planner"] == len(grasps)


def test_grasp_placed_in_the_air_fails_as_never_grasped(default_scenario, tmp_path):
    """The real station, planner and monitor, with one grasp 16 cm above the box (beyond the
    closed fingers' 13 cm reach): the hand
    closes on air, lifts, and the box stays on the table."""
    import dataclasses

    from pydrake.common.value import AbstractValue
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource

    from usn_drake.grasping.grasp import Grasp
    from usn_drake.planning.robot_plant import PALM_FRAME, make_robot_plant
    from usn_drake.station.builder import build_station
    from usn_drake.station.scenario import load_scenario
    from usn_drake.systems.motion_planner import MotionPlannerSystem
    from usn_drake.systems.outcome_monitor import OutcomeMonitor
    from usn_drake.systems.records import GraspSelection
    from usn_drake.systems.trajectory_sources import ArmTrajectorySource, HandScheduleSource

    scenario = load_scenario(DEFAULT_SCENARIO, _box_overlay(tmp_path))
    scenario = dataclasses.replace(scenario, trial=dataclasses.replace(scenario.trial, rotation_deg=10.0))
    station = build_station(scenario)
    top = station.object_mesh_in_world().bounds[1, 2]
    X = _palm_down([scenario.object.x, scenario.object.y, top + 0.16])
    air = Grasp(rank=0, candidate=0, X_WP=X, spread=0.0, joints=np.zeros(7), contacts=[])
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    selection = builder.AddSystem(ConstantValueSource(AbstractValue.Make(GraspSelection(1, (air,), 1, 1))))
    none = builder.AddSystem(ConstantValueSource(AbstractValue.Make(None)))
    planner = builder.AddSystem(MotionPlannerSystem(lambda mesh: make_robot_plant(scenario), scenario.trial))
    arm = builder.AddSystem(ArmTrajectorySource(scenario.model_drivers["panda"].initial_position))
    hand = builder.AddSystem(HandScheduleSource(np.zeros(4)))
    palm = station.plant.GetFrameByName(PALM_FRAME)
    monitor = builder.AddSystem(OutcomeMonitor(int(station.plant.GetBodyByName("object").index()),
                                               int(palm.body().index()), palm.GetFixedPoseInBodyFrame(),
                                               station.object_mesh.centroid, scenario.trial))
    s = station.diagram
    builder.Connect(selection.get_output_port(), planner.GetInputPort("grasps"))
    builder.Connect(none.get_output_port(), planner.GetInputPort("shape_estimate"))
    builder.Connect(s.GetOutputPort("panda.position_measured"), planner.GetInputPort("panda.position_measured"))
    for system in (arm, hand, monitor):
        builder.Connect(planner.GetOutputPort("plan"), system.GetInputPort("plan"))
    builder.Connect(arm.get_output_port(), s.GetInputPort("panda.position"))
    builder.Connect(hand.get_output_port(), s.GetInputPort("barrett.command"))
    builder.Connect(s.GetOutputPort("body_poses"), monitor.GetInputPort("body_poses"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.05)
    context = simulator.get_context()
    plan = planner.GetOutputPort("plan").Eval(planner.GetMyContextFromRoot(context))
    assert plan.ok, plan.rejected
    # Run to the end of the lift: enough to judge.
    simulator.AdvanceTo(plan.start_time + plan.motion.stage("lift").end + 0.05)
    outcome = monitor.GetOutputPort("outcome").Eval(monitor.GetMyContextFromRoot(context))
    assert (outcome.status, outcome.reason) == ("failure", "never_grasped")
    assert outcome.object_rise < 0.01
