"""The planner's closure against Drake's (issue 10, item 6), and failures made visible (item 5).

A 6 x 8 x 12 cm box, closed top-down and from the side by the planner and by
the simulated BH8-282 (the station's hand, driver and object model). With the
box welded in place, Drake's fingers first touch where the planner says they
stop, and then squeeze on into the compliant box; with the box free, as in
``bench fidelity``, the first finger to touch pushes it away before the others
arrive, which the planner's static-object closure does not model: kept as a
strict xfail.
"""

from __future__ import annotations

import logging
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from usn_drake.grasping.candidates import palm_pose
from usn_drake.grasping.closure import LINKS, ClosureResult, close_hand
from usn_drake.grasping.sdf import ShapeStats, sdf_from_mesh

BOX = (0.06, 0.08, 0.12)
POSES = {  # name: (palm position on the approach line, approach, roll about it); spread 0
    "top": ([0.0, 0.0, 0.15], [0.0, 0.0, -1.0], 0.0),
    "side": ([0.0, 0.15, 0.0], [0.0, -1.0, 0.0], np.pi / 2),
}
# Drake's first touch is sampled every FIRST_TOUCH_EVERY (10 ms) while the motors ramp at
# 2.2 rad/s: up to 1.3 deg late; the planner's 1 mm contact tolerance is 0.4-0.8 deg at the
# links' 7-13 cm levers. Measured: within 0.7 deg on both poses.
FIRST_TOUCH_TOL_DEG = 2.0
# After the first touch Drake's fingers squeeze on a little into the compliant box (the
# station's hydroelastic modulus, 5e6 Pa; up to 5 N m per proximal joint): measured -0.3 to
# 1.6 deg proximal, 0.7-3.5 deg distal on these poses (2-6 and 0.3-8 deg at 5e5 Pa, which
# fails this bound). Never less than the planner's angle (less the first-touch tolerance).
SQUEEZE_MAX_DEG = 5.0
FINGER_LINKS = [l for l in LINKS if l != "palm"]


@pytest.fixture(scope="module")
def box_closures():
    from usn_drake.benchmarks.fidelity import DrakeHandJudge

    mesh = trimesh.creation.box(extents=BOX)
    sdf = sdf_from_mesh(mesh)
    X = np.stack([palm_pose(np.array(p), np.array(a), r) for p, a, r in POSES.values()])
    planner = close_hand(X, np.zeros(len(X)), sdf)
    judge = DrakeHandJudge("fidelity_box_6x8x12", mesh, object_motion="welded")
    drake = {name: judge.close(planner.X_WP[k, 0], 0.0) for k, name in enumerate(POSES)}
    return SimpleNamespace(mesh=mesh, sdf=sdf, planner=planner, drake=drake)


@pytest.mark.parametrize("pose", list(POSES))
def test_planner_and_drake_touch_the_same_finger_links(box_closures, pose):
    k = list(POSES).index(pose)
    planner = {l for l, c in zip(LINKS, box_closures.planner.link_touching[k, 0]) if c and l != "palm"}
    drake = {l for l in FINGER_LINKS if box_closures.drake[pose].touching[l]}
    assert box_closures.planner.touched[k, 0]
    assert planner == drake, f"{pose}: planner {sorted(planner)}, Drake {sorted(drake)}"
    assert planner, "the pose must close on the box"


@pytest.mark.parametrize("pose", list(POSES))
def test_drake_fingers_first_touch_where_the_planner_stops(box_closures, pose):
    k = list(POSES).index(pose)
    planned = np.rad2deg(box_closures.planner.joints[k, 0, 1:])
    d = box_closures.drake[pose]
    first, closed = np.rad2deg(d.first_touch), np.rad2deg(d.joints)
    assert np.all(np.isfinite(first)), f"{pose}: a finger never touched in Drake"
    np.testing.assert_allclose(first, planned, atol=FIRST_TOUCH_TOL_DEG, err_msg=f"{pose}: at first touch")
    squeeze = closed - planned
    assert np.all(squeeze > -FIRST_TOUCH_TOL_DEG), f"{pose}: Drake stopped short of the planner: {squeeze}"
    assert np.all(squeeze < SQUEEZE_MAX_DEG), f"{pose}: Drake closed on by {squeeze} deg"


@pytest.mark.xfail(strict=True, reason="the planner closes on a static object (as GraspIt does); Drake's free "
                   "box, gravity off, moves 2 cm as the two fingers squeeze it against the thumb (even with the "
                   "fingers arriving together: docs/FIDELITY.md), so the closed angles part ways")
def test_free_box_closes_as_planned(box_closures):
    from usn_drake.benchmarks.fidelity import DrakeHandJudge

    judge = DrakeHandJudge("fidelity_box_6x8x12", box_closures.mesh, hold=False)
    d = judge.close(box_closures.planner.X_WP[0, 0], 0.0)
    planner = {l for l, c in zip(LINKS, box_closures.planner.link_touching[0, 0]) if c and l != "palm"}
    assert planner == {l for l in FINGER_LINKS if d.touching[l]}
    np.testing.assert_allclose(np.rad2deg(d.joints), np.rad2deg(box_closures.planner.joints[0, 0, 1:]), atol=3.0)


def test_still_object_is_locked_while_closing_and_freed_for_the_hold_test(box_closures):
    """``bench fidelity --object-motion still``: the fingers close as on the welded box, the box
    does not move until it is freed, and then the hold test's load moves it a little (a joint
    left locked would give no shift at all) without dropping it."""
    from usn_drake.benchmarks.fidelity import DrakeHandJudge

    d = DrakeHandJudge("fidelity_box_6x8x12", box_closures.mesh, object_motion="still").close(
        box_closures.planner.X_WP[0, 0], 0.0)
    assert d.pushed < 1e-6
    np.testing.assert_allclose(np.rad2deg(d.joints), np.rad2deg(box_closures.drake["top"].joints), atol=0.5)
    assert d.held is True and set(d.hold_shift) == {"+x", "-x", "+y", "-y", "+z", "-z"}
    assert d.released_shift > 1e-5 and min(d.hold_shift.values()) > 1e-5
    assert d.touching_settled is not None and any(d.touching_settled.values())


def test_hold_ladder_goes_on_while_the_grasp_holds(box_closures):
    """``--hold-loads``: the box held at 1 g is tried at 1000 g (3 kN on a 0.3 kg box), which no
    grasp holds; ``held`` and the shifts stay the first load's, as with one load."""
    from usn_drake.benchmarks.fidelity import DrakeHandJudge

    d = DrakeHandJudge("fidelity_box_6x8x12", box_closures.mesh, object_motion="still",
                       hold_loads=(1.0, 1000.0)).close(box_closures.planner.X_WP[0, 0], 0.0)
    assert d.held_by_load == {1.0: True, 1000.0: False}
    assert d.max_load_held == 1.0 and d.held is True and d.failed_direction is None
    assert set(d.hold_shift) == {"+x", "-x", "+y", "-y", "+z", "-z"} and max(d.hold_shift.values()) < 0.01


@pytest.mark.parametrize("loads", [(), (1.0, 1.0), (2.0, 1.0), (0.0,), (-1.0,), (float("nan"),), (1.0, float("inf")),
                                   (1.0, 1.0000001)])
def test_bad_hold_loads_are_refused(loads):
    from usn_drake.benchmarks.fidelity import check_hold_loads

    with pytest.raises(ValueError, match="hold loads"):
        check_hold_loads(loads)
    assert check_hold_loads([1, 2.5, 64]) == (1.0, 2.5, 64.0)


def test_hold_ladder_summary_has_known_answers():
    """Four grasps, epsilon 0 to 0.3, holding at most 1, 2, 4 and 4 g of the ladder 1, 2, 4."""
    from usn_drake.benchmarks.fidelity import DrakeClosure, hold_ladder

    def row(eps, held):
        drake = DrakeClosure(np.zeros(6), {}, {}, [], 0.0, np.eye(4), held[1.0], held_by_load=held)
        return SimpleNamespace(planner_epsilon=eps, drake=drake)

    rows = [row(0.0, {1.0: True, 2.0: False}), row(0.1, {1.0: True, 2.0: True, 4.0: False}),
            row(0.2, {1.0: True, 2.0: True, 4.0: True}), row(0.3, {1.0: True, 2.0: True, 4.0: True})]
    ladder = hold_ladder(rows, (1.0, 2.0, 4.0, 8.0))
    assert ladder["per_load_g"]["1"] == {"held_fraction": 1.0, "closure_agreement": 0.75, "epsilon_auroc": None}
    assert ladder["per_load_g"]["2"] == {"held_fraction": 0.75, "closure_agreement": 1.0, "epsilon_auroc": 1.0}
    assert ladder["per_load_g"]["4"] == {"held_fraction": 0.5, "closure_agreement": 0.75, "epsilon_auroc": 1.0}
    # a load no grasp reached is in the table too: none held it
    assert ladder["per_load_g"]["8"] == {"held_fraction": 0.0, "closure_agreement": 0.25, "epsilon_auroc": None}
    assert ladder["epsilon_vs_max_load_spearman"] == pytest.approx(0.949, abs=1e-3)
    assert ladder["median_max_load_g"] == {"planner_closes": 4.0, "planner_open": 1.0}
    dropped = row(0.3, {1.0: False})
    assert dropped.drake.max_load_held == 0.0
    assert hold_ladder(rows[:3] + [dropped], (1.0, 2.0, 4.0))["per_load_g"]["4"]["epsilon_auroc"] == 0.667


def test_unknown_object_motion_is_refused():
    from usn_drake.benchmarks.fidelity import DrakeHandJudge

    with pytest.raises(ValueError, match="object_motion"):
        DrakeHandJudge("fidelity_box_6x8x12", trimesh.creation.box(extents=BOX), object_motion="stuck")


def test_planned_palm_pose_puts_no_hand_part_inside_the_box(box_closures):
    """Items 1-2: the planner's hand has the knuckles and the thumb housing (1 cm proud of the palm),
    densely sampled: at its top-down contact pose the open hand rests on the box with no part more
    than 0.5 mm inside it, and the knuckles, not the palm face, are what touch."""
    from usn_drake.benchmarks.fidelity import penetration
    from usn_drake.grasping.closure import CONTACT_TOL
    from usn_drake.grasping.hand_spheres import CONTACT_SAG
    from usn_drake.robots.barrett import DISTAL_COUPLING_OFFSET

    open_hand = np.array([0.0] + [0.0, DISTAL_COUPLING_OFFSET] * 3)
    X = box_closures.planner.X_WP[0, 0]
    depth = penetration(box_closures.sdf, X, open_hand)
    assert max(depth.values()) <= CONTACT_SAG + 0.0002, depth   # the box's faces are exact to 0.2 mm here
    # The knuckles' tops stop within the contact tolerance above the box top; the palm face 1 cm higher.
    gap = X[2, 3] - BOX[2] / 2
    assert 0.01 - 0.0002 <= gap <= 0.01 + CONTACT_TOL + 0.0002, gap


# --------------------------------------------------------------------------- item 5


def _sphere_grasp(contacts: int, radius: float = 0.05):
    """A ClosureResult of one pair with ``contacts`` point contacts spread over a sphere (force
    closure), and the matching shape statistics."""
    golden = np.pi * (3 - np.sqrt(5))
    i = np.arange(contacts) + 0.5
    z = 1 - 2 * i / contacts
    p = np.stack([np.sqrt(1 - z ** 2) * np.cos(golden * i), np.sqrt(1 - z ** 2) * np.sin(golden * i), z], 1)
    result = ClosureResult(np.eye(4)[None, None], np.zeros((1, 1, 7)), np.ones((1, 1), bool),
                           (radius * p)[None, None], p[None, None], np.ones((1, 1, contacts), bool))
    return result, SimpleNamespace(stats=[ShapeStats(np.zeros(3), radius)])


def test_degenerate_kernel_status_goes_to_qhull():
    """33 contacts are 264 cone-edge wrenches, more than the kernel's tables take (255): it answers
    DEGENERATE, and the planner must score the pair with qhull, not as no closure."""
    from scipy.spatial import ConvexHull

    from usn_drake.grasping import planner, wrench_space
    from usn_drake.grasping.quality import grasp_quality

    result, sdf = _sphere_grasp(33)
    _, status = wrench_space.epsilon_batch(result.contact_points[0], result.contact_normals[0],
                                           result.in_contact[0], np.zeros((1, 3)), np.array([0.05]), 1.0, 8)
    assert status[0] == wrench_space.DEGENERATE
    scores = planner.score_closures(result, sdf, volume=True)
    reference = grasp_quality(result.contact_points[0, 0], result.contact_normals[0, 0], np.zeros(3), 0.05)
    assert reference.epsilon > 0
    # qhull's own joggle (~1e-11) against the kernel's (1e-7 of the wrench scale): the same hull
    assert scores.epsilon[0, 0] == pytest.approx(reference.epsilon, rel=1e-5)
    assert scores.volume[0, 0] == pytest.approx(reference.volume, rel=1e-5)
    assert scores.epsilon_status["degenerate_to_qhull"] == 1 and scores.epsilon_status["qhull_positive"] == 1
    # ... and exactly the hull of the kernel's joggled wrenches, whose support bounds that epsilon
    joggled = wrench_space.joggled_wrenches(result.contact_points[0, 0], result.contact_normals[0, 0],
                                            result.in_contact[0, 0], np.zeros(3), 0.05, 1.0, 8)
    assert joggled.shape == (33 * 8, 6)
    hull = ConvexHull(joggled)
    assert scores.epsilon[0, 0] == pytest.approx((-hull.equations[:, -1]).min(), rel=1e-12)
    assert scores.volume[0, 0] == pytest.approx(hull.volume, rel=1e-12)


def test_qhull_failure_is_logged_not_silent(monkeypatch, caplog):
    from scipy.spatial import QhullError

    from usn_drake.grasping import planner, quality

    def broken(*args, **kwargs):
        raise QhullError("QH6154 qhull precision error: initial simplex is flat")

    monkeypatch.setattr(quality, "ConvexHull", broken)
    result, sdf = _sphere_grasp(33)
    with caplog.at_level(logging.WARNING):
        scores = planner.score_closures(result, sdf, volume=False)
    assert scores.epsilon[0, 0] == 0.0 and scores.epsilon_status["qhull_failed"] == 1
    messages = [r.getMessage() for r in caplog.records]
    assert any("qhull failed" in m and "QH6154" in m for m in messages), messages
    assert any(r.name == "usn_drake.grasping.planner" for r in caplog.records)


@pytest.mark.parametrize("command", [["grasp", "--cloud", "c.npy"], ["quality", "--mesh", "m.obj", "--grasps", "g.json"]])
@pytest.mark.parametrize("mu", ["nan", "NaN", "-0.5", "inf", "-inf", "1e400", "rubber"])
def test_bad_mu_is_refused_with_exit_status_2(command, mu, capsys):
    from usn_drake.cli import main

    with pytest.raises(SystemExit) as exc:
        main(command + ["--mu", mu])
    assert exc.value.code == 2
    assert "--mu" in capsys.readouterr().err


def test_good_mu_is_accepted():
    from usn_drake.cli import build_parser

    for mu in ("0", "0.5", "1", "2.5"):
        assert build_parser().parse_args(["quality", "--mesh", "m", "--grasps", "g", "--mu", mu]).mu == float(mu)


def test_core_refuses_nan_mu():
    from usn_drake.grasping import planner

    result, sdf = _sphere_grasp(4)
    with pytest.raises(ValueError, match="mu"):
        planner.score_closures(result, sdf, mu=float("nan"), volume=False)


def test_hold_prediction_from_the_planner_contacts():
    """``bench fidelity``'s hold prediction: a grasp with force closure resists the hold test's six
    loads as point contacts; torsional friction only adds (a pose held at one radius is held at
    every larger one); and on a can some pose without force closure holds once its contacts resist
    twists."""
    from usn_drake.benchmarks.fidelity import TORSION_RADII, planner_holds_with_torsion, planner_poses

    mesh = trimesh.creation.cylinder(radius=0.035, height=0.12)
    planned, _ = planner_poses(mesh, 12)
    radii = (0.0,) + TORSION_RADII
    verdicts = [planner_holds_with_torsion(planned, k, mesh, 1.0) for k in range(len(planned.index))]
    assert all(list(v) == list(radii) for v in verdicts)
    for eps, v in zip(planned.epsilon, verdicts):
        if eps > 0:
            assert v[0.0], "force closure resists any load"
        held = [v[r] for r in radii]
        assert held == sorted(held), f"torsion took a hold away: {v}"
    assert any(v[TORSION_RADII[-1]] and not v[0.0] for v in verdicts)


def test_soft_finger_closure_of_the_planner_contacts():
    """``bench fidelity``'s force-closure verdict with soft fingers: 0 is the planner's own
    (epsilon > 0); torsion only adds; and on a can some pose without point-contact force closure
    has it once its contacts resist twists."""
    from usn_drake.benchmarks.fidelity import TORSION_RADII, planner_closes_with_torsion, planner_poses

    mesh = trimesh.creation.cylinder(radius=0.035, height=0.12)
    planned, sdf = planner_poses(mesh, 12)
    radii = (0.0,) + TORSION_RADII
    verdicts = [planner_closes_with_torsion(planned, k, sdf, 1.0) for k in range(len(planned.index))]
    for eps, v in zip(planned.epsilon, verdicts):
        assert list(v) == list(radii) and v[0.0] == (eps > 0)
        closed = [v[r] for r in radii]
        assert closed == sorted(closed), f"torsion took force closure away: {v}"
    assert any(v[TORSION_RADII[-1]] and not v[0.0] for v in verdicts)
