"""Drake rollouts of grasps (``planning.grasp_rollout``, ``planning.rollout_ranking``), the fast convex
pieces of sampled shapes, fingertips on the table, the top-down family, and the motion planner that
executes the first grasp Drake holds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

BOX_SIZE = (0.05, 0.07, 0.10)
BOX_CENTRE = (0.55, 0.0, 0.05)
BOX_MASS = 0.1     # kg: a light box, easily pushed
# A grasp the planner ranks on that box (rank 144 of its 816 candidates with the top-down family): the palm
# straight down on the top, spread 90 deg, the arm reaches it from its start.
HOLDING_X_WP = np.array([[1.0, 0.0, 0.0, 0.55],
                         [0.0, -1.0, 0.0, 0.01175],
                         [0.0, 0.0, -1.0, 0.110725],
                         [0.0, 0.0, 0.0, 1.0]])
HOLDING_SPREAD = np.pi / 2
HOLDING_JOINTS = np.array([np.pi / 2, 1.509377, 1.236164, 1.509377, 1.236164, 0.826828, 1.740521])


def pushing_pose() -> np.ndarray:
    """The same palm 6 cm aside (world -y): the fingers of one side meet the box's edge alone."""
    X = HOLDING_X_WP.copy()
    X[1, 3] -= 0.06
    return X


def box_mesh(size=BOX_SIZE, centre=BOX_CENTRE) -> trimesh.Trimesh:
    box = trimesh.creation.box(size)
    box.apply_translation(centre)
    return box


@pytest.fixture(scope="module")
def box_object(tmp_path_factory):
    from usn_drake.data.object_model import ObjectModelOptions, write_pieces_model
    from usn_drake.planning.grasp_rollout import RolloutObject

    folder = tmp_path_factory.mktemp("box")
    path = write_pieces_model(folder, "box", [box_mesh()], BOX_MASS, ObjectModelOptions(mass=BOX_MASS))
    return RolloutObject(path, np.eye(4))


@pytest.fixture(scope="module")
def scene(default_scenario):
    from usn_drake.planning.rollout_ranking import RolloutScene

    return RolloutScene.from_scenario(default_scenario, 0.0)


def box_grid(lo=(10, 12, 8), hi=(22, 30, 26), size=40):
    from usn_drake.geometry.grids import GridFrame

    grid = np.zeros((size,) * 3)
    grid[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = 0.9
    frame = GridFrame(np.array([0.50, -0.05, 0.0]), np.eye(3), 0.004, size)
    return grid, frame


# --------------------------------------------------------------------------- cores


def test_grid_pieces_cover_every_occupied_voxel_of_an_l_shape():
    from usn_drake.geometry.voxel_pieces import grid_convex_pieces, occupied_volume

    grid, frame = box_grid()
    grid[10:22, 12:16, 26:36] = 0.8          # an arm up one side: an L, not convex
    pieces = grid_convex_pieces(grid, frame, max_pieces=8)
    assert 2 <= len(pieces) <= 8
    centres = frame.to_world(np.argwhere(grid > 0.5) + 0.5)
    inside = np.zeros(len(centres), bool)
    for p in pieces:
        inside |= p.contains(centres)
    assert inside.all()
    # The L's notch is not filled by one hull: the pieces' volume stays near the voxels'.
    union = trimesh.util.concatenate(pieces).convex_hull.volume
    assert sum(p.volume for p in pieces) < union
    assert occupied_volume(grid, frame) == pytest.approx((grid > 0.5).sum() * 0.004 ** 3)
    assert grid_convex_pieces(np.zeros_like(grid), frame) == []


def test_pieces_model_refuses_no_pieces_or_no_mass(tmp_path):
    from usn_drake.data.object_model import write_pieces_model

    with pytest.raises(ValueError, match="'s0'"):
        write_pieces_model(tmp_path, "s0", [], 1.0)
    with pytest.raises(ValueError, match="positive mass"):
        write_pieces_model(tmp_path, "s0", [box_mesh()], 0.0)


def test_fingertips_may_land_on_the_table_only_when_allowed():
    from usn_drake.grasping.clearance import FINGERTIP_DEPTH, check_table_clearance, hand_lowest_height

    # Palm facing down, fingers closed to 90 deg: the distal links hang lowest.
    X = np.eye(4)
    X[:3, :3] = np.diag([1.0, -1.0, -1.0])
    q = np.array([0.0, 1.5, 0.9, 1.5, 0.9, 1.5, 0.9])
    tips = hand_lowest_height(X, q, links=("bh_finger1_distal", "bh_finger2_distal", "bh_finger3_distal"))
    rest = hand_lowest_height(X, q, links=("bh_base", "bh_finger1_proximal", "bh_finger2_proximal",
                                           "bh_finger3_proximal", "bh_finger1_knuckle", "bh_finger2_knuckle"))
    assert tips < rest
    # The table between the two: the tips 1 cm into it, everything else clear.
    table = tips + 0.01
    assert table < rest - 0.01
    # Clearance 0 and no pre-grasp distance: the open hand at the contact pose is well above it.
    strict = check_table_clearance(X[None], q[None], 0.0, table, 0.0, 0.0)
    relaxed = check_table_clearance(X[None], q[None], 0.0, table, 0.0, 0.0, fingertips_on_table=True)
    assert strict.reason[0] == "closed_hand_below_table"
    assert relaxed.ok[0] and relaxed.reason[0] is None
    assert relaxed.lowest[0] == pytest.approx(tips)     # the true lowest point, tips included
    # Deeper than FINGERTIP_DEPTH is refused even then, and so is a proximal link below the table.
    deep = check_table_clearance(X[None], q[None], 0.0, tips + FINGERTIP_DEPTH + 0.005, 0.0, 0.0,
                                 fingertips_on_table=True)
    assert deep.reason[0] == "closed_hand_below_table"
    low = check_table_clearance(X[None], q[None], 0.0, rest + 0.005, 0.0, 0.0, fingertips_on_table=True)
    assert low.reason[0] == "closed_hand_below_table"
    # Grasp by grasp: the same grasp twice, the tips allowed onto the table for the first only.
    each = check_table_clearance(np.stack([X, X]), np.stack([q, q]), 0.0, table, 0.0, 0.0,
                                 fingertips_on_table=np.array([True, False]))
    assert each.ok.tolist() == [True, False] and each.reason[1] == "closed_hand_below_table"


def test_fingertips_land_on_the_table_only_in_stand_off_grasps(monkeypatch):
    """The selector lets the tips onto the table for the grasps held back short of the shape (a low
    object's pinch), never for a grasp with the palm on the shape."""
    import usn_drake.grasping.clearance as clearance
    from usn_drake.grasping.robust import RobustGraspSettings, rank_executable_grasps, sdfs_from_mesh

    seen = []
    check = clearance.check_table_clearance

    def spy(X_WP, joints, spread, table_z, clearance_m, pregrasp, hand=None, fingertips_on_table=False):
        seen.append(np.broadcast_to(np.asarray(fingertips_on_table, bool), (len(np.reshape(X_WP, (-1, 4, 4))),)))
        return check(X_WP, joints, spread, table_z, clearance_m, pregrasp, hand, fingertips_on_table)

    monkeypatch.setattr(clearance, "check_table_clearance", spy)
    mean, samples = sdfs_from_mesh(trimesh.creation.box((0.16, 0.04, 0.03), trimesh.transformations.translation_matrix(
        [0.55, 0.0, 0.015])))
    for allowed in (True, False):
        seen.clear()
        ranked = rank_executable_grasps(mean, samples, 0.0, RobustGraspSettings(
            top=None, top_down=True, pinch=True, fingertips_on_table=allowed))
        assert ranked.grasps
        selector = seen[-1]    # the ranking's check (the stand-off search checks held-back ones only)
        assert selector.any() == allowed and not selector.all()


def test_top_down_family_faces_straight_down_over_the_footprint():
    from usn_drake.grasping.candidates import top_down_candidates
    from usn_drake.grasping.planner import default_candidates

    bounds = np.array([[0.4, -0.1, 0.0], [0.6, 0.1, 0.03]])
    c = top_down_candidates(bounds)
    assert len(c) == 216
    assert np.allclose(c.X_WP[:, :3, 2], [0.0, 0.0, -1.0])
    p = c.X_WP[:, :3, 3]
    assert (p[:, 0] >= 0.4).all() and (p[:, 0] <= 0.6).all() and (p[:, 1] >= -0.1).all() and (p[:, 1] <= 0.1).all()
    assert (p[:, 2] > 0.03).all()
    # A third of the half extents either side of the centre, on both horizontal axes.
    assert np.allclose(np.unique(p[:, 0].round(6)), [0.5 - 0.1 / 3, 0.5, 0.5 + 0.1 / 3])
    assert np.allclose(np.unique(p[:, 1].round(6)), [-0.1 / 3, 0.0, 0.1 / 3])
    both = default_candidates(bounds, 600, top_down=True)
    assert len(both) == 816 and np.array_equal(both.X_WP[600:], c.X_WP)


def test_pinch_family_closes_across_a_handle_centred_over_it():
    """A T of a thin handle (30 cm along x at y = 0) and a head (4 x 12 cm at the far end, off to
    one side): the
    first 30 pinch palms face down along the handle, over its slices or the head's, their fingers
    closing across it (palm y along world y, within the rolls), aimed at the slice's top; the next
    30 go along the head, closing along x."""
    from usn_drake.grasping.candidates import PINCH_ROLLS, pinch_candidates
    from usn_drake.grasping.planner import default_candidates

    rng = np.random.default_rng(0)
    handle = rng.uniform([0.40, -0.015, 0.0], [0.70, 0.015, 0.03], size=(3000, 3))
    head = rng.uniform([0.66, -0.03, 0.0], [0.70, 0.09, 0.035], size=(2000, 3))
    c = pinch_candidates(np.concatenate([handle, head]))
    assert len(c) == 60
    assert np.allclose(c.X_WP[:, :3, 2], [0.0, 0.0, -1.0])
    p = c.X_WP[:30, :3, 3]
    on_handle = p[:, 0] < 0.65
    assert on_handle.sum() >= 24                      # all but the last station fall on the handle
    assert np.abs(p[on_handle, 1]).max() < 0.01       # centred over it, not over the bounding box
    assert np.allclose(p[on_handle, 2], 0.03, atol=2e-3)
    limit = np.cos(max(np.abs(PINCH_ROLLS))) - 1e-3   # the rectangle of sampled points, a few mrad off
    assert np.abs(c.X_WP[:30, 1, 1]).min() >= limit   # palm y's share of world y: closing across
    assert np.abs(c.X_WP[30:, 0, 1]).min() >= limit   # along the head: closing along x
    assert (c.X_WP[30:, 0, 3] > 0.65).sum() >= 12     # the outer stations over the head alone
    bounds = np.array([[0.40, -0.015, 0.0], [0.70, 0.12, 0.035]])
    merged = default_candidates(bounds, 600, top_down=True, footprint=np.concatenate([handle, head]))
    assert len(merged) == 876 and np.array_equal(merged.X_WP[816:], c.X_WP)
    with pytest.raises(ValueError, match="occupied points"):
        pinch_candidates(np.zeros((2, 3)))


def test_grasp_json_keeps_the_rollout_scores():
    from usn_drake.grasping.grasp import Grasp

    g = Grasp(rank=3, candidate=7, X_WP=np.eye(4), spread=0.0, joints=np.zeros(7), epsilon=[0.1, 0.2],
              volume=[0.0, 0.0], rollout=[1.0, 0.25])
    d = g.to_json()
    assert d["rollout"] == [1.0, 0.25] and d["mean_rollout"] == pytest.approx(0.625)
    assert Grasp.from_json(d) == g
    assert "rollout" not in Grasp(rank=0, candidate=0, X_WP=np.eye(4), spread=0.0, joints=np.zeros(7)).to_json()
    with pytest.raises(ValueError, match="rollout has 3 scores"):
        Grasp(rank=0, candidate=0, X_WP=np.eye(4), spread=0.0, joints=np.zeros(7), epsilon=[0.1, 0.2],
              volume=[0.0, 0.0], rollout=[1.0, 1.0, 1.0])


def test_rollout_metric_and_its_settings_are_checked(tmp_path, default_scenario):
    from usn_drake.station.scenario import ScenarioError, load_scenario

    from conftest import DEFAULT_SCENARIO

    def overlay(text: str):
        p = tmp_path / "o.yaml"
        p.write_text(text)
        return load_scenario(DEFAULT_SCENARIO, p)

    s = overlay("grasping:\n  metric: rollout\n  rollout_grasps: 4\n")
    assert s.grasping.metric == "rollout" and s.grasping.rollout_grasps == 4
    with pytest.raises(ScenarioError, match="grasping.metric.*rollout"):
        overlay("grasping:\n  metric: physics\n")
    with pytest.raises(ScenarioError, match="grasping.rollout_grasps"):
        overlay("grasping:\n  metric: rollout\n  rollout_grasps: 0\n")
    with pytest.raises(ScenarioError, match="grasping.rollout_processes"):
        overlay("grasping:\n  metric: rollout\n  rollout_processes: 0\n")
    from usn_drake.app.trial import rollout_judge
    from usn_drake.station.builder import build_station

    two = overlay("grasping:\n  metric: rollout\n  rollout_processes: 2\n")
    assert rollout_judge(two, build_station(two)).ranking.processes == 2


# --------------------------------------------------------------------------- Drake


def test_a_holding_grasp_scores_high_and_a_pushing_one_low(box_object, scene):
    from usn_drake.planning.grasp_rollout import GraspRollouts

    judge = GraspRollouts(box_object, scene.table_z, scene.plant_config, scene.driver, scene.trial)
    held = judge.run(HOLDING_X_WP, HOLDING_SPREAD)
    assert held.held and held.score > 0.5 and held.max_shift < 0.01
    pushed = judge.run(pushing_pose(), HOLDING_SPREAD)
    assert not pushed.held and pushed.score < 0.5
    assert pushed.pushed > 0.02 > held.pushed      # the lone fingers shove the box before it drops
    assert pushed.failed_stage == "lift"


def test_the_motion_planner_passes_over_a_grasp_drake_drops(default_scenario, box_object, scene):
    """A real plan on the default robot: the pushing grasp ranks first, the holding one second;
    the planner tries both in Drake and executes the one that holds."""
    from usn_drake.grasping.grasp import Grasp
    from usn_drake.planning.robot_plant import RobotPlantFactory
    from usn_drake.planning.rollout_ranking import RolloutJudge, RolloutRanking
    from usn_drake.systems.motion_planner import MotionPlannerSystem
    from usn_drake.systems.records import GraspSelection, ShapeEstimate

    grasps = (Grasp(0, 0, pushing_pose(), HOLDING_SPREAD, HOLDING_JOINTS, epsilon=[0.4], volume=[0.0]),
              Grasp(1, 1, HOLDING_X_WP, HOLDING_SPREAD, HOLDING_JOINTS, epsilon=[0.3], volume=[0.0]))
    estimate = ShapeEstimate(1, "oracle", np.zeros((0, 3)), box_mesh())
    planner = MotionPlannerSystem(RobotPlantFactory(default_scenario), default_scenario.trial,
                                  judge=RolloutJudge(scene, RolloutRanking(grasps=4), box_object))
    q0 = np.asarray(default_scenario.model_drivers["panda"].initial_position)
    plan = planner.plan(GraspSelection(1, grasps, 2, 2), estimate, q0, 0.0)
    assert plan.ok and plan.chosen_rank == 1
    assert (0, "dropped_in_rollout") in plan.rejected
    assert len(plan.grasp.rollout) == 1 and plan.grasp.rollout[0] > 0.5    # held
    assert plan.timings["rollouts_run"] == 2
    # Without a judge the first executable grasp is executed, as before.
    plain = MotionPlannerSystem(RobotPlantFactory(default_scenario), default_scenario.trial)
    assert plain.plan(GraspSelection(1, grasps, 2, 2), estimate, q0, 0.0).chosen_rank == 0


def test_an_estimate_is_never_rolled_out_on_the_true_object(scene, box_object, tmp_path):
    """usn's scores come from its own sampled shapes: swapping the true object changes nothing,
    and an oracle estimate without the true object is refused."""
    from usn_drake.data.object_model import ObjectModelOptions, write_pieces_model
    from usn_drake.geometry.grids import GridFrame
    from usn_drake.grasping.grasp import Grasp
    from usn_drake.planning.grasp_rollout import RolloutObject
    from usn_drake.planning.rollout_ranking import RolloutJudge, RolloutRanking
    from usn_drake.systems.records import ShapeEstimate

    # The box itself as the sampled shape: 5 mm voxels, the grid's corner 2 cm off the box's.
    lo = np.asarray(BOX_CENTRE) - np.asarray(BOX_SIZE) / 2
    frame = GridFrame(lo - [0.02, 0.02, 0.0], np.eye(3), 0.005, 40)
    grid = np.zeros((40,) * 3)
    grid[4:14, 4:18, 0:20] = 0.9
    samples = np.stack([grid.reshape(-1), grid.reshape(-1)])
    estimate = ShapeEstimate(1, "usn", np.zeros((0, 3)), box_mesh(), (), frame, samples)
    other = RolloutObject(write_pieces_model(tmp_path, "other", [box_mesh((0.2, 0.2, 0.02))], 5.0,
                                             ObjectModelOptions(mass=5.0)), np.eye(4))
    grasp = Grasp(0, 0, HOLDING_X_WP, HOLDING_SPREAD, HOLDING_JOINTS, epsilon=[0.0, 0.0], volume=[0.0, 0.0])
    ranking = RolloutRanking(samples=1)
    scores = []
    for true_object in (box_object, other, None):
        with RolloutJudge(scene, ranking, true_object).for_estimate(estimate) as rollouts:
            assert rollouts.shapes == 1 and all(o.sdf_path.name == "object.sdf" for o in rollouts.objects)
            assert all("sample_" in str(o.sdf_path) for o in rollouts.objects)
            scores.append(rollouts.score(grasp).tolist())
    assert scores[0] == scores[1] == scores[2] and len(scores[0]) == 1 and scores[0][0] > 0.5   # held, whatever the truth
    oracle = ShapeEstimate(1, "oracle", np.zeros((0, 3)), box_mesh())
    with pytest.raises(ValueError, match="true object"):
        RolloutJudge(scene, ranking, None).for_estimate(oracle)


def test_shapes_rolled_out_in_processes_of_their_own_score_as_in_turn(scene, box_object, tmp_path):
    """Each shape in a process of its own, every shape at once: the same scores, to the bit, as
    trying them in turn, cut as that is at the first shape the grasp is not held on."""
    from usn_drake.data.object_model import ObjectModelOptions, write_pieces_model
    from usn_drake.grasping.grasp import Grasp
    from usn_drake.planning.grasp_rollout import RolloutObject
    from usn_drake.planning.rollout_ranking import ShapeRollouts

    heavy = RolloutObject(write_pieces_model(tmp_path, "heavy", [box_mesh()], 40.0, ObjectModelOptions(mass=40.0)),
                          np.eye(4))
    grasp = Grasp(0, 0, HOLDING_X_WP, HOLDING_SPREAD, HOLDING_JOINTS, epsilon=[0.0, 0.0], volume=[0.0, 0.0])
    for shapes, held in (([box_object, box_object], 2), ([heavy, box_object], 0)):
        with ShapeRollouts(shapes, scene) as in_turn, ShapeRollouts(shapes, scene, processes=2) as at_once:
            expected, got = in_turn.score(grasp), at_once.score(grasp)
        assert np.array_equal(expected, got), (expected, got)
        assert len(got) == max(held, 1) and (got > 0.5).sum() == held
        assert at_once.runs == 2 and in_turn.runs == len(expected)


def test_the_trial_gives_the_true_object_to_the_oracle_only(default_scenario):
    import dataclasses

    from usn_drake.app.trial import rollout_judge
    from usn_drake.station.builder import build_station

    rollout = dataclasses.replace(default_scenario, grasping=dataclasses.replace(default_scenario.grasping,
                                                                                 metric="rollout"))
    station = build_station(rollout)
    assert rollout_judge(default_scenario, station) is None
    assert rollout_judge(rollout, station).true_object is None
    oracle = dataclasses.replace(rollout, completion=dataclasses.replace(rollout.completion, method="oracle"))
    judge = rollout_judge(oracle, station)
    assert judge.true_object.sdf_path == station.object_model.sdf_path
    assert rollout_judge(oracle, station, hardware=True).true_object is None


def test_felt_loads_are_gravity_and_the_palms_acceleration(box_object, scene):
    from usn_drake.planning.grasp_motion import PalmState
    from usn_drake.planning.grasp_rollout import GraspRollouts

    judge = GraspRollouts(box_object, scene.table_z, scene.plant_config, scene.driver, scene.trial)
    R = HOLDING_X_WP[:3, :3]
    still = PalmState("lift", R, np.zeros(3), np.zeros(3), np.zeros(3))
    rising = PalmState("lift", R, np.array([0.0, 0.0, 9.81]), np.zeros(3), np.zeros(3))
    # The palm turned upside down (its approach up): the weight, as the palm sees it, points the other way.
    flipped = PalmState("rotate", R @ np.diag([1.0, -1.0, -1.0]), np.zeros(3), np.zeros(3), np.zeros(3))
    loads = judge._felt_loads(HOLDING_X_WP, [still, rising, flipped])
    assert [s for s, _, _ in loads] == ["lift", "lift", "rotate"]
    assert np.allclose(loads[0][1], [0.0, 0.0, -1.0])
    assert np.allclose(loads[1][1], [0.0, 0.0, -2.0], atol=1e-3)     # 1 g up: it weighs twice as much
    assert np.allclose(loads[2][1], [0.0, 0.0, 1.0])
    # A load within LOAD_STEP of the last one kept is merged (not the path's last).
    assert len(judge._felt_loads(HOLDING_X_WP, [still, still, still])) == 2


def test_palm_path_follows_the_planned_motion(default_scenario):
    from usn_drake.planning.grasp_motion import GraspMotionPlanner
    from usn_drake.planning.robot_plant import RobotPlantFactory

    robot = RobotPlantFactory(default_scenario)(box_mesh())
    planner = GraspMotionPlanner(robot, default_scenario.trial,
                                 np.asarray(default_scenario.model_drivers["panda"].initial_position))
    motion = planner.plan(HOLDING_X_WP, HOLDING_SPREAD)
    path = planner.palm_path(motion)
    assert {"lift", "return", "rotate"} <= {s.stage for s in path} and path[-1].stage == "rotate"
    assert np.allclose(path[0].R_WP, HOLDING_X_WP[:3, :3], atol=2e-2)   # where the fingers closed
    assert max(np.linalg.norm(s.a_W) for s in path) < 0.5 * 9.81        # a smooth motion: well under 1 g
    turning = [s for s in path if s.stage == "rotate" and np.linalg.norm(s.omega_P) > 0.2]
    assert turning
    for s in turning:   # the last joint turns about the flange axis, the palm's approach
        assert abs(s.omega_P[2]) / np.linalg.norm(s.omega_P) > 0.99


# --------------------------------------------------------------------------- the closing and the squeeze


@pytest.fixture(scope="module")
def heavy_box(tmp_path_factory):
    from usn_drake.data.object_model import ObjectModelOptions, write_pieces_model
    from usn_drake.planning.grasp_rollout import RolloutObject

    folder = tmp_path_factory.mktemp("heavy_box")
    return RolloutObject(write_pieces_model(folder, "box", [box_mesh()], 0.5, ObjectModelOptions(mass=0.5)),
                         np.eye(4))


def six_directions(seconds: float = 0.3) -> list:
    """The box's weight turned to each of the palm's six axis directions (in the world)."""
    R = HOLDING_X_WP[:3, :3]
    return [(f"{sign}{axis}", R @ (sign_value * np.eye(3)[i]), seconds)
            for i, axis in enumerate("xyz") for sign, sign_value in (("+", 1.0), ("-", -1.0))]


@pytest.mark.parametrize("timing", ["together", "same_speed"])
def test_the_squeeze_holds_half_a_kilo_against_1g_in_six_directions(heavy_box, scene, timing):
    """0.5 kg, the top-down grasp closed by the trial's rule, then 1 g along +-x, +-y, +-z of the
    palm; with a feeble grip (0.1 Nm) the same closing lets it go."""
    import dataclasses

    from usn_drake.planning.grasp_rollout import GraspRollouts

    trial = dataclasses.replace(scene.trial, finger_timing=timing)
    judge = GraspRollouts(heavy_box, scene.table_z, scene.plant_config, scene.driver, trial)
    held = judge.run(HOLDING_X_WP, HOLDING_SPREAD, joints=HOLDING_JOINTS, loads=six_directions())
    assert held.held and held.max_shift < 0.01
    feeble = GraspRollouts(heavy_box, scene.table_z, scene.plant_config,
                           dataclasses.replace(scene.driver, grip_torque=0.1), trial)
    assert not feeble.run(HOLDING_X_WP, HOLDING_SPREAD, joints=HOLDING_JOINTS, loads=six_directions()).held


def test_the_station_squeezes_with_the_drivers_grip_torque(tmp_path):
    from usn_drake.station.builder import build_station
    from usn_drake.station.scenario import load_scenario

    from conftest import DEFAULT_SCENARIO

    overlay = tmp_path / "grip.yaml"
    overlay.write_text("model_drivers:\n  barrett: !BarrettDriver\n    grip_torque: 3.0\n")
    plant = build_station(load_scenario(DEFAULT_SCENARIO, overlay)).plant
    limits = {plant.get_joint_actuator(i).joint().name(): plant.get_joint_actuator(i).effort_limit()
              for i in plant.GetJointActuatorIndices(plant.GetModelInstanceByName("barrett"))}
    assert limits["bh_finger1_proximal_joint"] == 3.0 and limits["bh_finger3_distal_joint"] == 1.5
    assert limits["bh_finger1_spread"] == 2.0          # the spread keeps the model's own limit


def test_the_planned_hand_schedule_brings_the_fingers_to_their_contacts_together(default_scenario):
    import dataclasses

    from usn_drake.planning.grasp_motion import GraspMotionPlanner
    from usn_drake.planning.hand_closing import ARRIVAL_FRACTION, contact_motors
    from usn_drake.planning.robot_plant import RobotPlantFactory

    robot = RobotPlantFactory(default_scenario)(box_mesh())
    q0 = np.asarray(default_scenario.model_drivers["panda"].initial_position)
    trial = dataclasses.replace(default_scenario.trial, finger_timing="together")
    motion = GraspMotionPlanner(robot, trial, q0).plan(HOLDING_X_WP, HOLDING_SPREAD, HOLDING_JOINTS)
    close = motion.stage("close")
    arrive = close.start + ARRIVAL_FRACTION * trial.close_duration
    assert motion.hand.value(arrive).ravel()[1:] == pytest.approx(np.minimum(contact_motors(HOLDING_JOINTS),
                                                                             trial.finger_close_angle))
    assert motion.hand.value(close.start).ravel()[1:] == pytest.approx([0.0, 0.0, 0.0])
    assert motion.hand.value(motion.duration).ravel() == pytest.approx([HOLDING_SPREAD] + [trial.finger_close_angle] * 3)
    same = GraspMotionPlanner(robot, default_scenario.trial, q0).plan(HOLDING_X_WP, HOLDING_SPREAD, HOLDING_JOINTS)
    fingers = same.hand.value(arrive).ravel()[1:]
    assert np.ptp(fingers) == 0.0 and fingers[0] == pytest.approx(ARRIVAL_FRACTION * trial.finger_close_angle)
    with pytest.raises(ValueError, match="contact angles"):
        GraspMotionPlanner(robot, trial, q0).plan(HOLDING_X_WP, HOLDING_SPREAD)


def test_finger_timing_and_grip_torque_are_checked(tmp_path):
    from usn_drake.station.scenario import ScenarioError, load_scenario

    from conftest import DEFAULT_SCENARIO

    def overlay(text: str):
        p = tmp_path / "o.yaml"
        p.write_text(text)
        return load_scenario(DEFAULT_SCENARIO, p)

    assert overlay("trial:\n  finger_timing: together\n").trial.finger_timing == "together"
    with pytest.raises(ScenarioError, match="trial.finger_timing.*same_speed, together"):
        overlay("trial:\n  finger_timing: fast\n")
    with pytest.raises(ScenarioError, match="model_drivers.barrett.grip_torque"):
        overlay("model_drivers:\n  barrett: !BarrettDriver\n    grip_torque: 0.0\n")


@pytest.mark.slow
def test_a_flat_bar_is_lifted_in_a_trial(tmp_path):
    """A bar 3 cm tall lying on the table (16 x 4 cm, 150 g): the oracle's plan with rollouts,
    the top-down family and the fingers timed to touch together lifts it through the whole trial
    (reach, close, lift, return, rotate) with a palm straight down."""
    from usn_drake.app.trial_run import run_scenario
    from usn_drake.station.scenario import SCENARIO_DIR, load_scenario

    from conftest import DEFAULT_SCENARIO

    bar = trimesh.creation.box((0.16, 0.04, 0.03))
    bar.export(tmp_path / "bar.obj")
    overlay = tmp_path / "bar.yaml"
    overlay.write_text("object:\n  source: mesh\n  name: flat_bar\n  mesh_file: bar.obj\n  mass: 0.15\n"
                       "  yaw_deg: 0.0\ncompletion:\n  method: oracle\n")
    rollout = Path(SCENARIO_DIR) / "overlays" / "rollout.yaml"     # its fingers touch together
    scenario = load_scenario(DEFAULT_SCENARIO, rollout, overlay)
    result = run_scenario(scenario, DEFAULT_SCENARIO, tmp_path / "run", overlays=(rollout, overlay)).result
    assert result["status"] == "success", result["monitor"]
    assert result["monitor"]["object_rise"] > 0.15
    approach = np.array(result["chosen_grasp"]["X_WP"])[:3, 2]
    assert approach @ [0.0, 0.0, -1.0] > np.cos(np.radians(10.0))


def test_a_rollout_drake_cannot_finish_counts_as_a_drop(box_object, scene, monkeypatch):
    """Drake's solver meeting a NaN in one rollout ends that rollout as dropped, not the trial."""
    from usn_drake.planning.grasp_rollout import GraspRollouts

    judge = GraspRollouts(box_object, scene.table_z, scene.plant_config, scene.driver, scene.trial)

    def diverge(*args):
        raise RuntimeError("The Hessian of the momentum cost along the search direction is NaN.")

    monkeypatch.setattr(judge, "_simulate", diverge)
    result = judge.run(HOLDING_X_WP, HOLDING_SPREAD)
    assert not result.held and result.failed_stage == "simulation_failed" and result.score == 0.0


def test_the_rollout_score_falls_with_the_shift_and_a_hold_scores_above_any_drop():
    from usn_drake.cli import HELD_SCORE as cli_held_score
    from usn_drake.planning.grasp_rollout import HELD_SCORE, RolloutResult, held_score

    def result(shift, held):
        return RolloutResult(held, None if held else "lift", shift, 0.0, 1.0, 1.0, slip_tolerance=0.015,
                             drop_distance=0.08)

    held = [result(s, True).score for s in (0.0, 0.003, 0.0075, 0.015)]
    dropped = [result(s, False).score for s in (0.015, 0.04, 0.08, 0.2)]
    assert held == pytest.approx([1.0, 0.9, 0.75, 0.5]) and dropped == pytest.approx([0.5, 0.5 * 40 / 65, 0.0, 0.0])
    assert all(held_score(s) for s in held[:3]) and not any(held_score(s) for s in dropped)
    assert cli_held_score == HELD_SCORE


def test_auroc_counts_ties_half_and_needs_both_outcomes():
    from usn_drake.benchmarks.rollout_grading import auroc

    assert auroc([0.9, 0.8, 0.1], [True, True, False]) == 1.0
    assert auroc([1.0, 1.0, 1.0, 0.2], [True, False, True, False]) == pytest.approx(0.75)
    assert np.isnan(auroc([0.3, 0.4], [True, True]))


@pytest.mark.slow
def test_grading_scores_an_offered_grasp_and_runs_its_trial():
    """One offered grasp of the tuna can (low and round: the top-down family's), rolled out and
    executed in a trial of its own with the rollout overlay's closing."""
    from usn_drake.benchmarks.rollout_grading import grade_object

    graded = grade_object("007_tuna_fish_can", grasps=1)
    (row,) = graded["rows"]
    assert row["object"] == "007_tuna_fish_can" and row["graded"]
    assert row["trial_status"] in ("success", "failure") and 0.0 <= row["rollout_score"] <= 1.0
    assert row["rollout_held"] == (row["rollout_score"] > 0.5)
