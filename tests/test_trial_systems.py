"""Each trial system alone, in a small diagram, with known answers."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantValueSource
from pydrake.trajectories import PiecewisePolynomial

from usn_drake.planning.grasp_motion import GraspMotion, Stage
from usn_drake.station.scenario import TrialConfig
from usn_drake.systems.outcome_monitor import OutcomeMonitor
from usn_drake.systems.records import ShapeEstimate, TrialPlan
from usn_drake.systems.trajectory_sources import ArmTrajectorySource, HandScheduleSource

POSE_TOLERANCE = 1e-9      # m: the monitor's arithmetic on exact poses
STAGE_TIMES = [("reach", 0.0, 1.0), ("approach", 1.0, 2.0), ("close", 2.0, 3.0), ("lift", 3.0, 4.0),
               ("return", 4.0, 5.0), ("rotate", 5.0, 6.0)]


def _motion(duration_scale: float = 1.0) -> GraspMotion:
    stages = [Stage(n, a * duration_scale, b * duration_scale) for n, a, b in STAGE_TIMES]
    end = stages[-1].end
    arm = PiecewisePolynomial.FirstOrderHold([0.0, end], np.array([np.zeros(7), np.ones(7)]).T)
    hand = PiecewisePolynomial.FirstOrderHold([0.0, end], np.array([[0.5, 0, 0, 0], [0.5, 2, 2, 2]]).T)
    return GraspMotion(arm, hand, stages, np.ones(7), np.eye(4))


class ScriptedPoses(LeafSystem):
    """Body poses over time from a function (palm body 0, object body 1): the monitor's input."""

    def __init__(self, script):
        super().__init__()
        self._script = script
        self.DeclareAbstractOutputPort("body_poses", lambda: AbstractValue.Make([RigidTransform()]), self._calc)

    def _calc(self, context, output):
        X_WPalm, X_WO = self._script(context.get_time())
        output.set_value([RigidTransform(X_WPalm), RigidTransform(X_WO)])


def _translation(p) -> np.ndarray:
    X = np.eye(4)
    X[:3, 3] = p
    return X


def _palm_height(t: float) -> float:
    """The planned palm: at 0.1 m until the lift (3-4 s) takes it to 0.3 m, back down during return."""
    return 0.1 + 0.2 * np.clip(t - 3.0, 0, 1) - 0.2 * np.clip(t - 4.0, 0, 1)


def _run_monitor(script, plan_start: float = 0.0, until: float = 6.2):
    builder = DiagramBuilder()
    poses = builder.AddSystem(ScriptedPoses(script))
    trial = TrialConfig(lift_height=0.2, slip_tolerance=0.03, drop_distance=0.08)
    monitor = builder.AddSystem(OutcomeMonitor(1, 0, RigidTransform(), np.zeros(3), trial))
    plan = TrialPlan(1, plan_start, _motion())
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(plan)))
    builder.Connect(poses.get_output_port(), monitor.GetInputPort("body_poses"))
    builder.Connect(source.get_output_port(), monitor.GetInputPort("plan"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(until)
    return monitor.GetOutputPort("outcome").Eval(monitor.GetMyContextFromRoot(simulator.get_context()))


def test_monitor_held_object_is_a_success():
    def held(t):
        palm = _translation([0.5, 0.0, _palm_height(t)])
        return palm, _translation([0.5, 0.0, _palm_height(t) - 0.05])
    outcome = _run_monitor(held)
    assert outcome.status == "success" and outcome.reason is None
    assert outcome.object_rise == pytest.approx(0.2, abs=1e-6)
    assert outcome.max_shift_in_hand < POSE_TOLERANCE


def test_monitor_reports_forced_drop_in_rotation():
    def dropped(t):   # held, then falls 10 cm out of the hand at t = 5.5 s (the rotate stage)
        palm = _translation([0.5, 0.0, _palm_height(t)])
        fall = 0.1 if t >= 5.5 else 0.0
        return palm, _translation([0.5, 0.0, _palm_height(t) - 0.05 - fall])
    outcome = _run_monitor(dropped)
    assert (outcome.status, outcome.reason, outcome.stage) == ("failure", "dropped_during_rotation", "rotate")


def test_monitor_reports_drop_during_lift_and_slip():
    def dropped_in_lift(t):
        palm = _translation([0.5, 0.0, _palm_height(t)])
        obj = [0.5, 0.0, _palm_height(t) - 0.05] if t < 3.8 else [0.5, 0.0, 0.02]
        return palm, _translation(obj)
    outcome = _run_monitor(dropped_in_lift)
    assert (outcome.reason, outcome.stage) == ("dropped_during_lift", "lift")

    def slipped(t):  # 4 cm down in the hand during the return: more than the tolerance, still held
        palm = _translation([0.5, 0.0, _palm_height(t)])
        return palm, _translation([0.5, 0.0, _palm_height(t) - 0.05 - (0.04 if t > 4.5 else 0.0)])
    outcome = _run_monitor(slipped)
    assert (outcome.reason, outcome.stage) == ("slipped", "return")


def test_monitor_never_grasped_when_the_object_stays_on_the_table():
    def on_table(t):
        return _translation([0.5, 0.0, _palm_height(t)]), _translation([0.5, 0.0, 0.05])
    outcome = _run_monitor(on_table)
    assert (outcome.reason, outcome.stage) == ("never_grasped", "lift")
    assert outcome.object_rise < 1e-9


def test_monitor_waits_for_the_plan_start_and_reports_plan_failure():
    def held(t):
        return _translation([0.5, 0, _palm_height(t - 10.0)]), _translation([0.5, 0, _palm_height(t - 10.0) - 0.05])
    assert _run_monitor(held, plan_start=10.0, until=12.0).status == "running"
    builder = DiagramBuilder()
    poses = builder.AddSystem(ScriptedPoses(lambda t: (np.eye(4), np.eye(4))))
    monitor = builder.AddSystem(OutcomeMonitor(1, 0, RigidTransform(), np.zeros(3), TrialConfig()))
    failed = builder.AddSystem(ConstantValueSource(AbstractValue.Make(TrialPlan(1, 0.0, None, failure="none"))))
    builder.Connect(poses.get_output_port(), monitor.GetInputPort("body_poses"))
    builder.Connect(failed.get_output_port(), monitor.GetInputPort("plan"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    assert monitor.GetOutputPort("outcome").Eval(monitor.GetMyContextFromRoot(context)).reason == "plan_failed"


def test_trajectory_sources_hold_then_play_the_plan():
    plan = TrialPlan(1, 2.0, _motion())
    for system, initial, at_end in [(ArmTrajectorySource(np.full(7, 0.3)), np.full(7, 0.3), np.ones(7)),
                                    (HandScheduleSource(np.array([0.1, 0, 0, 0])), [0.1, 0, 0, 0], [0.5, 2, 2, 2])]:
        context = system.CreateDefaultContext()
        system.GetInputPort("plan").FixValue(context, AbstractValue.Make(None))
        np.testing.assert_allclose(system.get_output_port().Eval(context), initial)   # no plan yet
        system.GetInputPort("plan").FixValue(context, AbstractValue.Make(plan))
        context.SetTime(1.0)
        np.testing.assert_allclose(system.get_output_port().Eval(context), initial)   # before its start
        context.SetTime(2.0 + 3.0)
        np.testing.assert_allclose(system.get_output_port().Eval(context), plan.motion.arm.value(3.0).ravel()
                                   if system.get_output_port().size() == 7 else plan.motion.hand.value(3.0).ravel())
        context.SetTime(100.0)
        np.testing.assert_allclose(system.get_output_port().Eval(context), at_end)    # holds the end
    assert ArmTrajectorySource(np.zeros(7)).get_output_port().get_name() == "panda.position"
    assert HandScheduleSource(np.zeros(4)).get_output_port().get_name() == "barrett.command"
    with pytest.raises(ValueError, match="7 values"):
        ArmTrajectorySource(np.zeros(6))


def _cloud_of(mesh: trimesh.Trimesh, X_WC: np.ndarray, n: int = 3000) -> np.ndarray:
    """Surface points facing the camera (a one-sided view)."""
    points, faces = trimesh.sample.sample_surface_even(mesh, n, seed=0)
    towards = X_WC[:3, 3] - points
    return points[np.einsum("ij,ij->i", mesh.face_normals[faces], towards) > 0]


def _box_mesh() -> trimesh.Trimesh:
    return trimesh.creation.box([0.06, 0.08, 0.12]).apply_translation([0.55, 0.0, 0.06])


def _camera_pose() -> RigidTransform:
    from usn_drake.data.views import look_at

    return RigidTransform(look_at(np.array([0.55, 0.6, 0.4]), np.array([0.55, 0.0, 0.06])))


def _completion_diagram(system, points_W: np.ndarray, X_WC: RigidTransform):
    builder = DiagramBuilder()
    builder.AddSystem(system)
    cloud = PointCloud(len(points_W), Fields(BaseField.kXYZs))
    cloud.mutable_xyzs()[:] = points_W.T
    c = builder.AddSystem(ConstantValueSource(AbstractValue.Make(cloud)))
    p = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X_WC)))
    builder.Connect(c.get_output_port(), system.GetInputPort("object_cloud"))
    builder.Connect(p.get_output_port(), system.GetInputPort("camera_pose"))
    return builder.Build()


class CountingCompleter:
    """The shipped network, with a count of its forward passes."""

    def __init__(self, completer):
        self.inner, self.calls, self.method = completer, 0, completer.method

    def complete(self, *args, **kwargs):
        self.calls += 1
        return self.inner.complete(*args, **kwargs)


def test_shape_completion_runs_the_network_once_per_request():
    from usn_drake.completion.sampler import ShapeCompleter
    from usn_drake.systems.completion_system import ShapeCompletionSystem

    X_WC = _camera_pose()
    points = _cloud_of(_box_mesh(), X_WC.GetAsMatrix4())
    completer = CountingCompleter(ShapeCompleter.from_checkpoint("usn"))
    system = ShapeCompletionSystem(completer, samples=3, seed=0, request_time=0.05)
    diagram = _completion_diagram(system, points, X_WC)
    simulator = Simulator(diagram)
    context = system.GetMyContextFromRoot(simulator.get_context())
    simulator.AdvanceTo(0.04)
    assert system.GetOutputPort("shape_estimate").Eval(context) is None       # before the request time
    simulator.AdvanceTo(0.5)
    estimate = system.GetOutputPort("shape_estimate").Eval(context)
    for _ in range(5):  # output evaluations never re-run the network
        assert system.GetOutputPort("shape_estimate").Eval(context) is estimate
    assert completer.calls == 1
    assert estimate.method == "usn" and estimate.samples.shape == (3, 40, 40, 40)
    assert len(estimate.sample_meshes) == 3
    lo, hi = estimate.mean_mesh.bounds
    assert np.all(lo > [0.45, -0.1, -0.03]) and np.all(hi < [0.65, 0.1, 0.2])   # the box's place, world frame
    assert system.GetOutputPort("mean_mesh").Eval(context) is estimate.mean_mesh
    system.request(context)       # a new request: one more pass, a new estimate
    simulator.AdvanceTo(0.6)
    assert completer.calls == 2
    assert system.GetOutputPort("shape_estimate").Eval(context).request == 2


def test_shape_completion_refuses_an_empty_view():
    from usn_drake.systems.completion_system import ShapeCompletionSystem

    system = ShapeCompletionSystem(true_mesh_W=_box_mesh(), request_time=0.0, min_points=50)
    simulator = Simulator(_completion_diagram(system, np.zeros((10, 3)) + 0.5, _camera_pose()))
    with pytest.raises(RuntimeError, match="only 10 object points"):
        simulator.AdvanceTo(0.1)


def _oracle_estimate(mesh=None) -> ShapeEstimate:
    mesh = mesh or _box_mesh()
    return ShapeEstimate(1, "oracle", np.asarray(mesh.vertices), mesh)


def test_grasp_selector_ranks_grasps_clear_of_the_table():
    from usn_drake.grasping.robust import RobustGraspSettings
    from usn_drake.systems.grasp_selector import GraspSelectorSystem

    system = GraspSelectorSystem(RobustGraspSettings(candidates=120, top=10), table_z=0.0)
    context = system.CreateDefaultContext()
    system.GetInputPort("shape_estimate").FixValue(context, AbstractValue.Make(_oracle_estimate()))
    assert system.GetOutputPort("grasps").Eval(context) is None
    # Run the system's own event, as the simulator would.
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.02)
    selection = system.GetOutputPort("grasps").Eval(context)
    assert 0 < len(selection.grasps) <= 10
    means = [g.mean_epsilon for g in selection.grasps]
    assert means == sorted(means, reverse=True)
    best = system.GetOutputPort("X_WP").Eval(context).GetAsMatrix4()
    np.testing.assert_allclose(best, selection.grasps[0].X_WP)
    assert system.GetOutputPort("spread").Eval(context)[0] == selection.grasps[0].spread


def test_grasp_under_the_table_is_rejected_before_planning(monkeypatch):
    """The same box sunk 10 cm into the table: grasps at its lower half would put the hand under
    the top, and the table check drops them before any motion is planned. (With only the first
    stand-off: the ladder lifts every one of these hands clear of a 2 cm stub.)"""
    import usn_drake.grasping.robust as robust
    from usn_drake.grasping.clearance import check_table_clearance

    sunk = _box_mesh().apply_translation([0, 0, -0.1])
    mean_sdf, sample_sdf = robust.sdfs_from_mesh(sunk)
    settings = robust.RobustGraspSettings(candidates=120, top=50)
    for ladder in (robust.STANDOFF_LADDER[:1], robust.STANDOFF_LADDER):
        monkeypatch.setattr(robust, "STANDOFF_LADDER", ladder)
        ranked = robust.rank_executable_grasps(mean_sdf, sample_sdf, 0.0, settings)
        assert ranked.rejected or len(ladder) > 1, "some grasps must be rejected"
        assert {why for _, why in ranked.rejected} <= {"pregrasp_below_table", "approach_below_table",
                                                       "closed_hand_below_table"}
        for g in ranked.grasps:
            ok = check_table_clearance(g.X_WP[None], g.joints[None], np.array([g.spread]), 0.0, 0.01, 0.2).ok
            assert ok.all()


def test_monitor_takes_the_in_hand_reference_when_the_fingers_have_closed():
    """Pushed 4 cm by the approach (before the close ends), then held: a success, with the push
    reported as moved_before_grasp, not as a slip in the hand."""
    def pushed_then_held(t):
        palm = _translation([0.5, 0.0, _palm_height(t)])
        push = 0.04 * np.clip(t - 1.0, 0, 1)            # during the approach stage (1-2 s)
        return palm, _translation([0.5 + push, 0.0, _palm_height(t) - 0.05])
    outcome = _run_monitor(pushed_then_held)
    assert outcome.status == "success", outcome
    assert outcome.moved_before_grasp == pytest.approx(0.04, abs=1e-3)
    assert outcome.max_shift_in_hand < POSE_TOLERANCE


def test_low_box_gets_force_closure_grasps_from_a_stand_off():
    """A 6 cm cube on the table (the Rubik's cube's size) is lower than the open hand is deep:
    with the palm on it every grasp would put the open fingertips through the table. Stopped
    short where the open hand just clears, the hand closes its fingers from there: executable
    grasps with force closure, every one clear of the table, each palm at or above its stand-off."""
    import trimesh

    from usn_drake.grasping.clearance import check_table_clearance, hand_lowest_height, open_hand_joints
    from usn_drake.grasping.robust import RobustGraspSettings, rank_executable_grasps, sdfs_from_mesh

    cube = trimesh.creation.box(extents=(0.06, 0.06, 0.06)).apply_translation([0.55, 0.0, 0.03])
    mean_sdf, sample_sdf = sdfs_from_mesh(cube)
    settings = RobustGraspSettings(candidates=600, top=20)
    ranked = rank_executable_grasps(mean_sdf, sample_sdf, 0.0, settings)
    assert len(ranked.grasps) == 20
    assert sum(float(np.mean(g.epsilon)) > 0 for g in ranked.grasps) >= 3
    for g in ranked.grasps:
        assert check_table_clearance(g.X_WP[None], g.joints[None], np.array([g.spread]), 0.0,
                                     settings.table_clearance, settings.pregrasp_distance).ok.all()
        assert hand_lowest_height(g.X_WP, open_hand_joints(np.array([g.spread]))[0]) >= settings.table_clearance


def test_stand_off_stops_the_palm_and_the_fingers_close_from_there():
    """``close_hand(stop_travel=...)``: a palm held back 3 cm short of where it would touch stops
    there (counted as placed) and its fingers still close; one whose touch comes first keeps it."""
    import trimesh

    from usn_drake.grasping.candidates import palm_pose
    from usn_drake.grasping.closure import START_BACK, close_hand
    from usn_drake.grasping.sdf import sdf_from_mesh

    sdf = sdf_from_mesh(trimesh.creation.box(extents=(0.06, 0.06, 0.06)))
    X = np.stack([palm_pose(np.array([0.0, 0.0, 0.12]), np.array([0.0, 0.0, -1.0]), 0.0)] * 2)
    free = close_hand(X, np.zeros(2), sdf)
    travel = START_BACK + 0.12 - free.X_WP[0, 0, 2, 3]      # the palm moves down from 0.32
    held = close_hand(X, np.zeros(2), sdf, stop_travel=np.array([travel - 0.03, travel + 0.05]))
    assert held.touched.all()
    assert held.X_WP[0, 0, 2, 3] == pytest.approx(free.X_WP[0, 0, 2, 3] + 0.03, abs=1e-9)
    np.testing.assert_allclose(held.X_WP[1, 0], free.X_WP[1, 0])       # touched before its stop
    # From 3 cm higher the fingers close onto the cube's top edges instead of down its sides.
    assert held.link_touching[0, 0, 1:].any() and not held.link_touching[0, 0, 0]     # fingers, not the palm
    assert np.abs(held.joints[0, 0, 1:] - free.joints[0, 0, 1:]).max() > 0.1
    # A palm put straight at a travel short of the touch (``palm_travel``: no approach traced,
    # the stand-off ladder's rungs) closes exactly as the one held back there.
    placed = close_hand(X[:1], np.zeros(1), sdf, palm_travel=np.array([travel - 0.03]))
    np.testing.assert_array_equal(placed.X_WP[0], held.X_WP[0])
    np.testing.assert_array_equal(placed.joints[0], held.joints[0])
    np.testing.assert_array_equal(placed.in_contact[0], held.in_contact[0])


def test_stand_off_grasps_rank_after_every_grasp_with_the_palm_on_the_object():
    """A 10 cm cube: some approaches need a stand-off, most do not. In Drake, fingertip grasps from a
    stand-off lifted estimated shapes less often (E3), so they come after every other executable grasp."""
    import trimesh

    from usn_drake.grasping.planner import default_candidates
    from usn_drake.grasping.robust import (
        CANDIDATE_FLOOR,
        RobustGraspSettings,
        rank_executable_grasps,
        sdfs_from_mesh,
        standoff_travel,
    )
    from usn_drake.grasping.sdf import occupied_bounds

    cube = trimesh.creation.box(extents=(0.10, 0.10, 0.10)).apply_translation([0.55, 0.0, 0.05])
    mean_sdf, sample_sdf = sdfs_from_mesh(cube)
    settings = RobustGraspSettings(top=None)
    ranked = rank_executable_grasps(mean_sdf, sample_sdf, 0.0, settings)
    cands = default_candidates(occupied_bounds(mean_sdf), settings.candidates, min_height=CANDIDATE_FLOOR)
    held_back = np.isfinite(standoff_travel(cands, mean_sdf, 0.0, settings.table_clearance))
    flags = [bool(held_back[g.candidate]) for g in ranked.grasps]
    assert any(flags) and not all(flags)
    assert flags == sorted(flags), "a stand-off grasp ranks above a grasp with the palm on the object"
    assert [g.rank for g in ranked.grasps] == sorted(g.rank for g in ranked.grasps)


def test_only_hands_below_the_clearance_get_a_stand_off():
    """The stand-off margin sets how far back a held-back hand stops, not which hands are held back:
    an open hand that clears the table at its contact pose, even by less than the margin, keeps its
    palm-on grasp (so it is not ranked with the stand-offs)."""
    import trimesh

    from usn_drake.grasping.clearance import hand_lowest_height, open_hand_joints
    from usn_drake.grasping.closure import close_hand
    from usn_drake.grasping.planner import default_candidates
    from usn_drake.grasping.robust import (
        CANDIDATE_FLOOR,
        STANDOFF_MARGIN,
        STANDOFF_MIN_DESCENT,
        RobustGraspSettings,
        standoff_travel,
    )
    from usn_drake.grasping.sdf import occupied_bounds, sdf_from_mesh

    cube = trimesh.creation.box(extents=(0.10, 0.10, 0.10)).apply_translation([0.55, 0.0, 0.05])
    sdf = sdf_from_mesh(cube)
    cands = default_candidates(occupied_bounds(sdf), 600, min_height=CANDIDATE_FLOOR)
    closure = close_hand(cands.X_WP, cands.spread, sdf)
    lowest = hand_lowest_height(closure.X_WP[:, 0], open_hand_joints(cands.spread))
    could_back_off = closure.touched[:, 0] & (-closure.X_WP[:, 0, 2, 2] >= STANDOFF_MIN_DESCENT)
    clearance = RobustGraspSettings().table_clearance
    # Put the table where some touched hands clear it by less than the margin.
    table_z = float(np.median(lowest)) - clearance - STANDOFF_MARGIN / 2
    near = (lowest >= table_z + clearance) & (lowest < table_z + clearance + STANDOFF_MARGIN) & could_back_off
    assert near.sum() >= 3
    held_back = np.isfinite(standoff_travel(cands, sdf, table_z, clearance))
    assert not held_back[lowest >= table_z + clearance].any()
    assert held_back.any()


def test_a_low_can_gets_fingertip_grasps_in_force_closure_from_a_higher_stand_off(monkeypatch):
    """A tuna-can-sized cylinder (8.5 cm across, 3.3 cm tall): from the first stand-off the curling
    fingers cut the table or meet only the rim; backing the palm up the ladder finds fingertip
    pinches that clear the table and are in force closure. No executable grasp closes on air."""
    import trimesh

    import usn_drake.grasping.robust as robust

    can = trimesh.creation.cylinder(radius=0.0425, height=0.033, sections=48).apply_translation([0.55, 0.0, 0.0165])
    mean_sdf, sample_sdf = robust.sdfs_from_mesh(can)
    settings = robust.RobustGraspSettings(top=None)

    def executable() -> list:
        return robust.rank_executable_grasps(mean_sdf, sample_sdf, 0.0, settings).grasps

    laddered = executable()
    in_closure = sum(g.mean_epsilon > 0 for g in laddered)
    assert in_closure >= 3
    assert all(len(g.contacts) > 0 for g in laddered), "a grasp whose fingers close on air"
    monkeypatch.setattr(robust, "STANDOFF_LADDER", robust.STANDOFF_LADDER[:1])   # the first stand-off only
    assert sum(g.mean_epsilon > 0 for g in executable()) < in_closure


def test_a_motion_without_a_stage_says_which_it_lacks():
    """A motion made elsewhere (another planner, a test) may lack one: the monitor's lookup names it."""
    motion = _motion()
    motion.stages = [s for s in motion.stages if s.name != "close"]
    with pytest.raises(KeyError, match=r"no 'close' stage \(its stages: reach, approach, lift, return, rotate\)"):
        motion.stage("close")
    assert motion.stage("lift").name == "lift"
