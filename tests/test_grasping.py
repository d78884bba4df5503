"""Barrett closure, signed distances, grasp quality and robust ranking, with known answers."""

import numpy as np
import pytest
import trimesh

from usn_drake.grasping.candidates import palm_pose, uniform_candidates
from usn_drake.grasping.closure import LINKS, close_hand, palm_points
from usn_drake.grasping.hand_model import default_hand, finger_link_poses
from usn_drake.grasping.planner import Scores, default_candidates, qhull_fallback, rank_candidates, score_closures
from usn_drake.grasping.quality import grasp_quality
from usn_drake.grasping.sdf import sdf_from_mesh, sdf_from_probability_grids
from usn_drake.robots import barrett as bh


@pytest.fixture(scope="module")
def cylinder():
    mesh = trimesh.creation.cylinder(radius=0.035, height=0.15, sections=96)
    mesh.apply_translation([0.5, 0.0, 0.075])
    return mesh, sdf_from_mesh(mesh)


def test_kinematics_come_from_the_model_file():
    hand = default_hand()
    assert hand.joints["bh_finger2_spread"].mimic_of == "bh_finger1_spread"
    spread, prox, dist = 0.4, np.array([0.2, 0.7, 1.3]), np.array([0.9, 0.5, 0.1])
    expected = bh.fingertip_positions(spread, prox, dist)
    for f in (1, 2, 3):
        X = finger_link_poses(hand, f, spread, prox[f - 1], dist[f - 1])
        np.testing.assert_allclose(X[f"bh_finger{f}_tip"][:3, 3], expected[f - 1], atol=1e-9)


# Signed distances of a mesh (sdf_from_mesh, 2 mm voxels): within 3 voxels of the surface they
# come from mesh samples h/5 apart (measured error 0.18 mm; the icosphere's faces lie 0.06 mm
# inside the sphere), which must stay well under the 0.5 mm contact tolerance; further out the
# distance transform of voxel centres is good to half a voxel (measured 1.01 mm with the faces).
SDF_NEAR_TOL = 0.00024      # m, |d| < 4 mm
SDF_FAR_TOL = 0.0011        # m, elsewhere: half a 2 mm voxel + the faces' 0.06 mm
NORMAL_NEAR_COS = 0.99      # normals within 8 deg of the true ones near the surface (measured 4 deg)


def test_signed_distance_of_a_sphere():
    from usn_drake.grasping.closure import CONTACT_TOL

    assert SDF_NEAR_TOL < CONTACT_TOL / 2
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    sdf = sdf_from_mesh(sphere, voxel_size=0.002)
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(2000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    pts = dirs * rng.uniform(0.02, 0.08, (2000, 1))
    d, n = sdf.query(pts[None])
    d, n = d[0].numpy(), n[0].numpy()
    true = np.linalg.norm(pts, axis=1) - 0.05
    near = np.abs(true) < 0.004
    assert near.sum() > 200
    assert np.abs(d - true)[near].max() < SDF_NEAR_TOL
    assert np.abs(d - true).max() < SDF_FAR_TOL
    assert np.all((n * dirs).sum(1)[near] > NORMAL_NEAR_COS)  # outward normals
    # Outside the grid: the way to the grid's outermost voxel centres, a safe lower bound of the true 0.45.
    f = sdf.frame
    to_box = 0.5 - (f.origin_W[0] + (f.size - 0.5) * f.voxel_size)
    far = float(sdf.query(np.array([[[0.5, 0.0, 0.0]]]))[0])
    assert far == pytest.approx(to_box, abs=1e-6) and far < 0.45


def test_compiled_distance_is_the_batch_query():
    """The closure kernels' compiled distance and ``SignedDistanceBatch.query`` (used to measure
    penetration) are the same function, inside and outside the grid, to float32 rounding."""
    from usn_drake.grasping import closure_kernels as kernels

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    sphere.apply_translation([0.3, -0.1, 0.2])
    sdf = sdf_from_mesh(sphere, voxel_size=0.003)
    rng = np.random.default_rng(1)
    pts = [0.3, -0.1, 0.2] + rng.uniform(-0.11, 0.11, (500, 3))
    d_query = sdf.query(pts[None])[0][0].numpy()
    grid = sdf.volume[0, 0].numpy()
    f = sdf.frame
    frame = (np.asarray(f.origin_W, float), np.asarray(f.R_WG, float), float(f.voxel_size))
    d_kernel = np.array([kernels.grid_distance(grid, 0.0, *frame, *p) for p in pts])
    outside = np.any(np.abs(pts - f.origin_W - f.size * f.voxel_size / 2) > f.size * f.voxel_size / 2, axis=1)
    assert 50 < outside.sum() < 450          # both kinds are exercised
    np.testing.assert_allclose(d_kernel, d_query, atol=2e-6)   # float32 grids, float64 kernel
    # With the grid border's least distance as the floor (what the closure passes), the bound
    # outside is tighter and still a lower bound: a sphere centred outside cannot "touch".
    from usn_drake.grasping.closure import _grid_args

    floor = float(_grid_args(sdf)[1][0])
    assert floor > 0.02                      # sdf_from_mesh leaves a 3 cm margin
    d_floor = np.array([kernels.grid_distance(grid, floor, *frame, *p) for p in pts])
    true = np.linalg.norm(pts - [0.3, -0.1, 0.2], axis=1) - 0.05
    assert np.all(d_floor[outside] >= d_kernel[outside]) and np.all(d_floor[outside] <= true[outside] + 1e-4)
    assert np.mean(d_floor[outside] - d_kernel[outside]) > 0.01
    np.testing.assert_array_equal(d_floor[~outside], d_kernel[~outside])


def test_two_opposed_frictionless_contacts_have_zero_epsilon():
    pts = np.array([[0.03, 0, 0], [-0.03, 0, 0]])
    normals = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    q = grasp_quality(pts, normals, np.zeros(3), 0.03, mu=0.0)
    assert q.epsilon == 0.0


def test_symmetric_three_finger_grasp_on_a_cylinder():
    angles = np.deg2rad([90, 210, 330])
    normals = np.stack([np.cos(angles), np.sin(angles), np.zeros(3)], axis=1)
    pts = 0.035 * normals
    q = grasp_quality(pts, normals, np.zeros(3), 0.075, mu=1.0)
    assert q.epsilon > 0 and q.volume > 0


def test_quality_is_invariant_to_rigid_motion_and_grows_with_friction():
    rng = np.random.default_rng(2)
    normals = rng.normal(size=(4, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    pts = 0.04 * normals
    q = grasp_quality(pts, normals, np.zeros(3), 0.04, mu=1.0)
    R = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
    t = np.array([0.3, -0.2, 0.7])
    q2 = grasp_quality(pts @ R.T + t, normals @ R.T, t, 0.04, mu=1.0)
    assert q2.epsilon == pytest.approx(q.epsilon, rel=1e-6, abs=1e-9)
    assert q2.volume == pytest.approx(q.volume, rel=1e-6)
    volumes = [grasp_quality(pts, normals, np.zeros(3), 0.04, mu=mu).volume for mu in (0.3, 0.6, 1.0)]
    assert volumes[0] < volumes[1] < volumes[2]


def test_closure_stops_where_the_surface_is(cylinder):
    """The approach stops within half a voxel of the exact ray-mesh hit (trimesh)."""
    from usn_drake.grasping.closure import CONTACT_TOL, approach_travel

    mesh, sdf = cylinder
    rng = np.random.default_rng(4)
    for trial in range(5):
        # On the curved side, away from the caps' edges (where any sampled distance field is least exact).
        X = palm_pose(np.array([0.25, rng.uniform(-0.02, 0.02), rng.uniform(0.07, 0.08)]),
                      np.array([1.0, rng.uniform(-0.2, 0.2), 0.0]), rng.uniform(0, np.pi))
        palm = palm_points(default_hand()) @ X[:3, :3].T + X[:3, 3]
        a = X[:3, 2]
        hits, ray, _ = mesh.ray.intersects_location(palm, np.tile(a, (len(palm), 1)))
        exact = np.min(np.linalg.norm(hits - palm[ray], axis=1))
        travel, touched = approach_travel(palm_points(default_hand())[None], np.zeros(len(palm)), X[None], sdf)
        assert bool(touched[0, 0])
        # It stops once within the contact tolerance of the surface, give or take half a voxel.
        gap = exact - float(travel[0, 0])
        assert -sdf.frame.voxel_size / 2 <= gap <= CONTACT_TOL + sdf.frame.voxel_size / 2, (trial, gap)
    # The whole hand: fingertips lead the palm, so it never travels further than the palm alone.
    X = palm_pose(np.array([0.3, 0.0, 0.075]), np.array([1.0, 0.0, 0.0]), np.pi / 2)
    r = close_hand(X[None], np.array([0.0]), sdf)
    assert r.touched[0, 0]
    assert r.X_WP[0, 0, 0, 3] <= 0.465 + 1e-3


def test_closed_fingers_wrap_without_penetrating(cylinder):
    mesh, sdf = cylinder
    X = palm_pose(np.array([0.3, 0.0, 0.075]), np.array([1.0, 0.0, 0.0]), np.pi / 2)
    r = close_hand(X[None], np.array([0.0]), sdf)
    links = r.link_touching[0, 0]
    for f in range(3):  # every finger touches with its proximal or distal link
        assert links[1 + 2 * f] or links[2 + 2 * f], LINKS[1 + 2 * f]
    pts = r.contact_points[0, 0][r.in_contact[0, 0]]
    radial = np.linalg.norm(pts[:, :2] - [0.5, 0.0], axis=1)
    # Contacts lie on the surface: on the distance field's zero level, good to SDF_NEAR_TOL (the
    # 96-gon's faces are within 0.02 mm of the circle); measured 0.18 mm. A link touches anywhere
    # within CONTACT_TOL (0.5 mm) of the surface, so a contact point that were not brought down
    # onto the surface would be off by up to that.
    assert np.all(np.abs(radial - 0.035) < SDF_NEAR_TOL + 2e-5)
    scores = score_closures(r, sdf)
    assert scores.epsilon[0, 0] > 0.05


def test_every_candidate_points_at_the_object(cylinder):
    mesh, _ = cylinder
    c = uniform_candidates(mesh.bounds, min_height=0.02)
    assert len(c) == 600
    centre = mesh.bounds.mean(axis=0)
    to_centre = centre - c.X_WP[:, :3, 3]
    to_centre /= np.linalg.norm(to_centre, axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", c.X_WP[:, :3, 2], to_centre)
    lifted = c.X_WP[:, 2, 3] > 0.02 + 1e-9
    assert np.all(cos[lifted] > 0.999)
    assert np.all(cos > 0.9)
    assert np.all(c.X_WP[:, 2, 3] >= 0.02 - 1e-9)


def test_ranking_is_by_mean_with_deterministic_ties():
    scores = Scores(epsilon=np.array([[0.1, 0.3], [0.2, 0.2], [0.4, 0.0], [0.05, 0.05]]), volume=np.ones((4, 2)))
    assert list(rank_candidates(scores, "epsilon")) == [0, 1, 2, 3]
    assert list(rank_candidates(scores, "volume")) == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="unknown metric"):
        rank_candidates(scores, "beauty")


def test_probability_grid_shapes(cylinder):
    """Distances on shapes known only through a 40^3 grid (4.7 mm voxels here): right to within
    one of those voxels (measured 3.5 mm at the centre, where the staircase is worst)."""
    from usn_drake.geometry.grids import solid_voxelize, varley_fit

    mesh, _ = cylinder
    frame = varley_fit(mesh.vertices, np.eye(3))
    grid = solid_voxelize(mesh, frame).astype(np.float32)
    batch = sdf_from_probability_grids(np.stack([grid, grid]), frame)
    assert len(batch) == 2 and batch.frame.voxel_size == frame.voxel_size / 2
    # The cylinder (radius 35 mm, height 150 mm, axis x = 0.5, y = 0): its centre, 5 mm in from the
    # side, 25 mm out from it, 10 mm above the top.
    pts = np.array([[0.5, 0.0, 0.075], [0.53, 0.0, 0.075], [0.56, 0.0, 0.075], [0.5, 0.0, 0.16]])
    true = np.array([-0.035, -0.005, 0.025, 0.01])
    d, _ = batch.query(np.stack([pts, pts]))
    np.testing.assert_array_equal(d[0].numpy(), d[1].numpy())
    np.testing.assert_allclose(d[0].numpy(), true, atol=frame.voxel_size)
    # Above the grid's box: a lower bound, positive and short of the true 50 mm.
    above = float(batch.query(np.array([[[0.5, 0.0, 0.2]]] * 2))[0][0, 0])
    assert 0 < above <= 0.05
    assert batch.stats[0].max_radius == pytest.approx(np.hypot(0.035, 0.075), abs=batch.frame.voxel_size)
    np.testing.assert_allclose(batch.stats[0].centroid, [0.5, 0.0, 0.075], atol=batch.frame.voxel_size)


# The annealed chains must beat where they started by a clear margin: over 8 chains from seed 1 on
# the cylinder, 6 steps lift the mean epsilon from 0.25 to 0.35 (measured, radial approach points;
# 0.26 to 0.35 with the authors'); without the annealing
# steps the gain is exactly 0.
ANNEAL_MIN_GAIN = 0.05     # mean epsilon (dimensionless, torque scaled by the object's radius)


def test_annealing_improves_on_its_starting_states(cylinder):
    from usn_drake.grasping.planner import anneal_candidates

    mesh, sdf = cylinder

    def epsilon(c):
        r = close_hand(c.X_WP, c.spread, sdf)
        assert r.touched.all()
        return score_closures(r, sdf).epsilon[:, 0]

    # steps=0 returns the chains' random starting states (the same draws: the same seed).
    start = anneal_candidates(sdf, mesh.bounds, chains=8, steps=0, seed=1, min_height=0.02)
    annealed = anneal_candidates(sdf, mesh.bounds, chains=8, steps=6, seed=1, min_height=0.02)
    assert len(annealed) == 8
    e0, e1 = epsilon(start), epsilon(annealed)
    # Each chain returns its best state, never worse than its start (to rounding: the closure's
    # sphere clusters follow the batch it is called with, which can move a stop by ~1e-9 m).
    assert np.all(e1 >= e0 - 1e-6)
    assert (e1 > e0).sum() >= 6                # most chains moved to a better grasp
    assert e1.mean() - e0.mean() >= ANNEAL_MIN_GAIN, (e0.mean(), e1.mean())
    assert e1.min() > 0.05                     # every chain ends in force closure
    again = anneal_candidates(sdf, mesh.bounds, chains=8, steps=6, seed=1, min_height=0.02)
    np.testing.assert_array_equal(again.X_WP, annealed.X_WP)   # the seed fixes the result


def _random_grasps(n: int, seed: int):
    """Contacts on a sphere of radius 4 cm: 2-7 per grasp, some all on one side (no closure)."""
    rng = np.random.default_rng(seed)
    grasps = []
    for i in range(n):
        k = rng.integers(2, 8)
        normals = rng.normal(size=(k, 3))
        if i % 5 == 0:
            normals[:, 2] = np.abs(normals[:, 2]) + 0.5  # a hemisphere: often no force closure
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        grasps.append((0.04 * normals + [0.5, 0.1, 0.2], normals))
    return grasps


def _kernel_arrays(grasps, L=7):
    P = len(grasps)
    pts, nrm, mask = np.zeros((P, L, 3)), np.ones((P, L, 3)), np.zeros((P, L), bool)
    for i, (p, n) in enumerate(grasps):
        pts[i, :len(p)], nrm[i, :len(p)], mask[i, :len(p)] = p, n, True
    return pts, nrm, mask


def _kernel_epsilon(grasps, mu=1.0, centroid=(0.5, 0.1, 0.2), radius=0.05, directions=0):
    from usn_drake.grasping import wrench_space as E

    P = len(grasps)
    return E.epsilon_batch(*_kernel_arrays(grasps), np.tile(centroid, (P, 1)), np.full(P, radius), mu, 8,
                           directions=directions)


def test_fast_epsilon_matches_qhull():
    """The expanding-polytope kernel gives qhull's epsilon (to the joggle, ~1e-7) and the same verdict."""
    from usn_drake.grasping import wrench_space as E

    grasps = _random_grasps(300, seed=5)
    eps, status = _kernel_epsilon(grasps)
    ref = np.array([grasp_quality(p, n, np.array([0.5, 0.1, 0.2]), 0.05).epsilon for p, n in grasps])
    decided = status != E.FAILED
    assert decided.mean() > 0.97  # qhull is only the fallback
    assert np.all(status[[len(p) == 2 for p, _ in grasps]] == E.DEGENERATE)  # two octagons span 5 dimensions
    assert (ref > 0).sum() > 50 and (ref == 0).sum() > 20  # both kinds are exercised
    np.testing.assert_allclose(eps[decided], ref[decided], atol=2e-6)
    assert np.all((eps[decided] > 0) == (ref[decided] > 2e-6))


def test_support_bounds_are_upper_bounds_tight_in_the_nearest_facets_directions():
    """epsilon is at most the wrench space's support in any unit direction: in the directions of a
    grasp's own nearest facets that bound is its epsilon (to the margin), in those of another
    grasp it is larger; no direction gives no bound, fewer than two contacts give 0."""
    from usn_drake.grasping import wrench_space as E

    grasps = [g for g in _random_grasps(300, seed=5) if len(g[0]) >= 3]
    eps, status, dirs = _kernel_epsilon(grasps, directions=4)
    answered = (status == E.OK) | (status == E.NO_CLOSURE)
    assert answered.mean() > 0.97 and (eps > 0).sum() > 50
    np.testing.assert_allclose(np.linalg.norm(dirs[answered], axis=-1), 1.0, atol=1e-9)   # unit normals
    pts, nrm, mask = _kernel_arrays(grasps)
    P = len(grasps)
    args = (pts, nrm, mask, np.tile([0.5, 0.1, 0.2], (P, 1)), np.full(P, 0.05), 1.0, 8)
    own = E.support_bounds(*args, dirs)
    scale = 3.0   # the wrenches' largest entry is about 1 + mu (the cone edges), under 3
    assert np.all(own[answered] >= eps[answered])
    assert np.all(own[answered & (eps > 0)] - eps[answered & (eps > 0)] <= E.BOUND_MARGIN * scale + 1e-6)
    others = E.support_bounds(*args, np.roll(dirs, 1, axis=0))
    assert np.all(others[answered] >= eps[answered]) and np.median(others[eps > 0] - eps[eps > 0]) > 0.01
    assert np.all(np.isinf(E.support_bounds(*args, np.zeros_like(dirs))))
    # Every grasp, those the kernel hands to qhull included (two contacts: five dimensions), in
    # random directions: above the epsilon the planner uses (the kernel's, else qhull's).
    every = _random_grasps(300, seed=8)
    eps_all, status_all = _kernel_epsilon(every)
    handed = (status_all == E.DEGENERATE) | (status_all == E.FAILED)
    assert handed.sum() > 20
    pts, nrm, mask = _kernel_arrays(every)
    for i in np.flatnonzero(handed):
        q = qhull_fallback(pts[i], nrm[i], mask[i], np.array([0.5, 0.1, 0.2]), 0.05, 1.0)
        eps_all[i] = q.epsilon if q is not None else 0.0
    random_dirs = np.random.default_rng(2).normal(size=(len(every), 6, 6))
    random_dirs /= np.linalg.norm(random_dirs, axis=-1, keepdims=True)
    bound = E.support_bounds(pts, nrm, mask, np.tile([0.5, 0.1, 0.2], (len(every), 1)), np.full(len(every), 0.05),
                             1.0, 8, random_dirs)
    assert np.all(bound >= eps_all) and (eps_all > 0).sum() > 50
    with pytest.raises(ValueError, match="one set per grasp"):
        E.support_bounds(*args, dirs[:1])
    two = [(p[:1], n[:1]) for p, n in grasps[:3]]
    assert np.all(E.support_bounds(*_kernel_arrays(two), np.tile([0.5, 0.1, 0.2], (3, 1)), np.full(3, 0.05), 1.0, 8,
                                   dirs[:3]) == 0.0)


def test_exact_prefix_orders_the_kept_candidates_exactly_and_measures_few():
    """With bounds above the true means, the ranking as far as the ``top``-th accepted candidate
    (held-back ones last, ties by index) is the exact one, and candidates whose bound cannot
    reach it are never measured."""
    from usn_drake.grasping.planner import _exact_prefix

    rng = np.random.default_rng(3)
    for trial in range(20):
        C = 200
        true = rng.choice(rng.random(60), size=C)          # repeated values: ties by index count
        bound = true + rng.exponential(0.05, C) * (rng.random(C) < 0.8)   # some bounds exact
        held = rng.random(C) < 0.2
        accepted = rng.random(C) < 0.6
        measured_rows = []

        def measure(rows):
            measured_rows.extend(rows.tolist())
            return true[rows]

        top = int(rng.integers(1, 30))
        if trial == 1:
            bound[:50] = np.inf          # no bound for some: always measured
        if trial == 2:
            top = 10_000                 # more than are accepted: up to the last accepted one
        if trial == 3:
            accepted[:] = False          # none accepted: nothing needs measuring
        if trial == 4:
            top = 0
        order, measured, length = _exact_prefix(bound, held, accepted, top, measure)
        exact = np.lexsort((np.arange(C), -true, held))
        np.testing.assert_array_equal(order[:length], exact[:length])
        assert accepted[exact[:length]].sum() == min(top, accepted.sum())
        assert length == 0 or accepted[exact[length - 1]]
        assert len(measured_rows) == len(set(measured_rows)) == measured.sum()
        assert measured.sum() < C or trial == 2
        assert trial not in (3, 4) or (length == 0 and not measured_rows)
        assert sorted(order.tolist()) == list(range(C))


def test_fast_wrenches_are_the_reference_wrenches():
    from usn_drake.grasping import wrench_space as E
    from usn_drake.grasping.quality import contact_wrenches

    for p, n in _random_grasps(20, seed=6):
        np.testing.assert_allclose(E.cone_wrenches(p, n, np.array([0.5, 0.1, 0.2]), 0.05, 0.7, 8),
                                   contact_wrenches(p, n, np.array([0.5, 0.1, 0.2]), 0.05, 0.7), atol=1e-12)


def test_fast_epsilon_known_answers():
    """Opposed frictionless contacts: no closure; symmetric three fingers: closure, unchanged by rigid motion."""
    from usn_drake.grasping import wrench_space as E

    opposed = (np.array([[0.03, 0, 0], [-0.03, 0, 0]]), np.array([[1.0, 0, 0], [-1.0, 0, 0]]))
    eps, status = _kernel_epsilon([opposed], mu=0.0, centroid=(0, 0, 0), radius=0.03)
    assert eps[0] == 0.0  # (decided by the kernel or handed to qhull as degenerate: never positive)
    angles = np.deg2rad([90, 210, 330])
    normals = np.stack([np.cos(angles), np.sin(angles), np.zeros(3)], axis=1)
    eps, status = _kernel_epsilon([(0.035 * normals, normals)], centroid=(0, 0, 0), radius=0.075)
    assert status[0] == E.OK and eps[0] > 0
    R = trimesh.transformations.random_rotation_matrix(np.random.default_rng(3).random(3))[:3, :3]
    t = np.array([0.3, -0.2, 0.7])
    moved, _ = _kernel_epsilon([(0.035 * normals @ R.T + t, normals @ R.T)], centroid=t, radius=0.075)
    assert moved[0] == pytest.approx(eps[0], abs=1e-6)


def test_fast_volume_matches_qhull():
    from usn_drake.grasping import wrench_space as E

    grasps = [g for g in _random_grasps(120, seed=8) if len(g[0]) >= 3]
    L, P = 7, len(grasps)
    pts, nrm, mask = np.zeros((P, L, 3)), np.ones((P, L, 3)), np.zeros((P, L), bool)
    for i, (p, n) in enumerate(grasps):
        pts[i, :len(p)], nrm[i, :len(p)], mask[i, :len(p)] = p, n, True
    vol, status = E.volume_batch(pts, nrm, mask, np.tile([0.5, 0.1, 0.2], (P, 1)), np.full(P, 0.05), 1.0, 8)
    ref = np.array([grasp_quality(p, n, np.array([0.5, 0.1, 0.2]), 0.05).volume for p, n in grasps])
    ok = status == E.OK
    assert ok.mean() > 0.95
    np.testing.assert_allclose(vol[ok], ref[ok], rtol=1e-5)


def test_score_closures_volumes_only_where_asked(cylinder):
    mesh, sdf = cylinder
    c = uniform_candidates(mesh.bounds, n_azimuth=3, elevations_deg=(0.0, 40.0), min_height=0.02)
    r = close_hand(c.X_WP, c.spread, sdf)
    wanted = np.zeros(len(c), bool)
    wanted[:4] = True
    s = score_closures(r, sdf, volume=wanted)
    assert np.all(np.isfinite(s.volume[:4])) and np.all(np.isnan(s.volume[4:]))
    full = score_closures(r, sdf, volume=True)
    np.testing.assert_array_equal(full.epsilon, s.epsilon)
    np.testing.assert_allclose(full.volume[:4], s.volume[:4])
    for i in np.flatnonzero(r.in_contact[:, 0].sum(1) >= 2)[:6]:  # the same as scoring each grasp with qhull
        m = r.in_contact[i, 0]
        q = grasp_quality(r.contact_points[i, 0][m], r.contact_normals[i, 0][m], sdf.stats[0].centroid,
                          sdf.stats[0].max_radius)
        assert full.epsilon[i, 0] == pytest.approx(q.epsilon, abs=2e-6)
        assert full.volume[i, 0] == pytest.approx(q.volume, rel=1e-5)


def test_plan_keeps_the_top_grasps_with_volumes(cylinder):
    from usn_drake.grasping.planner import plan_grasps

    mesh, sdf = cylinder
    c = uniform_candidates(mesh.bounds, n_azimuth=4, elevations_deg=(0.0, 40.0), min_height=0.02)
    top = plan_grasps(sdf, sdf, c, top=5)
    assert len(top.grasps) == 5 and top.reached >= 5
    assert all(np.isfinite(g.mean_volume) for g in top.grasps)
    every = plan_grasps(sdf, sdf, c, top=None)
    assert len(every.grasps) == every.reached
    assert [g.candidate for g in every.grasps[:5]] == [g.candidate for g in top.grasps]
    by_volume = plan_grasps(sdf, sdf, c, metric="volume", top=3)
    volumes = [g.mean_volume for g in by_volume.grasps]
    assert volumes == sorted(volumes, reverse=True)
    with pytest.raises(ValueError, match="unknown metric"):
        plan_grasps(sdf, sdf, c, metric="beauty")


def test_approach_over_many_shapes_matches_each_alone(cylinder):
    """The approach runs first on the union of the shapes (a shortcut): it must stop where
    the approach on each shape by itself stops, to within the contact tolerance."""
    from usn_drake.geometry.grids import solid_voxelize, varley_fit
    from usn_drake.grasping.closure import CONTACT_TOL, approach_travel

    mesh, _ = cylinder
    frame = varley_fit(mesh.vertices, np.eye(3))
    shapes = []
    for radius in (0.025, 0.035, 0.045):
        m = trimesh.creation.cylinder(radius=radius, height=0.15, sections=64)
        m.apply_translation([0.5, 0.0, 0.075])
        shapes.append(solid_voxelize(m, frame).astype(np.float32))
    batch = sdf_from_probability_grids(np.stack(shapes), frame)
    c = uniform_candidates(mesh.bounds, n_azimuth=6, elevations_deg=(0.0, 30.0, 60.0), min_height=0.02)
    start = c.X_WP.copy()
    start[:, :3, 3] -= 0.2 * start[:, :3, 2]
    palm = palm_points(default_hand())
    together, hit = approach_travel(np.broadcast_to(palm, (len(c),) + palm.shape), np.zeros(len(palm)), start, batch)
    for s in range(3):
        alone, hit_alone = approach_travel(np.broadcast_to(palm, (len(c),) + palm.shape), np.zeros(len(palm)), start,
                                           batch.select([s]))
        np.testing.assert_array_equal(hit[:, s], hit_alone[:, 0])
        assert np.abs(together[hit[:, s], s] - alone[hit[:, s], 0]).max() <= CONTACT_TOL
    assert hit.any() and np.all(together[:, 0] >= together[:, 2] - CONTACT_TOL)  # the thinnest is reached last


# --- Typed grasps (grasping.grasp) --------------------------------------------------------------

GRASP_KEYS = ["rank", "candidate", "X_WP", "spread", "joints", "joint_names", "contacts", "epsilon", "volume",
              "mean_epsilon", "mean_volume", "X_WP_start"]   # grasps.json's keys, in the file's order


@pytest.fixture(scope="module")
def planned(cylinder):
    from usn_drake.grasping.planner import plan_grasps

    mesh, sdf = cylinder
    c = uniform_candidates(mesh.bounds, n_azimuth=4, elevations_deg=(0.0, 40.0), min_height=0.02)
    return plan_grasps(sdf, sdf, c, top=3)


def test_planner_returns_typed_grasps_that_round_trip_through_json(planned):
    import json

    from usn_drake.grasping.closure import START_BACK
    from usn_drake.grasping.grasp import JOINT_NAMES, Contact, Grasp

    assert len(planned.grasps) == 3
    for rank, g in enumerate(planned.grasps):
        assert isinstance(g, Grasp) and g.rank == rank
        assert g.contacts and all(isinstance(c, Contact) and c.link in LINKS for c in g.contacts)
        assert g.X_WP.shape == (4, 4) and g.joints.shape == (7,) and g.joints[0] == g.spread
        assert g.mean_epsilon == pytest.approx(g.epsilon.mean()) and np.isfinite(g.mean_volume)
        d = g.to_json()
        assert list(d) == GRASP_KEYS and d["joint_names"] == list(JOINT_NAMES)
        start = np.asarray(d["X_WP_start"])
        np.testing.assert_array_equal(start[:3, :3], g.X_WP[:3, :3])
        np.testing.assert_allclose(start[:3, 3], g.X_WP[:3, 3] - START_BACK * g.X_WP[:3, 2], atol=1e-15)
        again = Grasp.from_json(json.loads(json.dumps(d)))
        assert again == g   # bit for bit: json keeps every float's 17 digits
        assert json.dumps(again.to_json()) == json.dumps(d)


def test_grasp_json_writes_nan_volumes_as_before(planned):
    """Volumes not computed are NaN in the arrays and ``NaN`` in grasps.json (Python's json), both ways."""
    import json

    from usn_drake.grasping.grasp import Grasp

    g = planned.grasps[0]
    g = Grasp(g.rank, g.candidate, g.X_WP, g.spread, g.joints, g.contacts, epsilon=[0.1, 0.3],
              volume=[float("nan"), 0.5])
    assert np.isnan(g.mean_volume) and g.mean_epsilon == pytest.approx(0.2)
    text = json.dumps(g.to_json())
    assert '"volume": [NaN, 0.5]' in text and '"mean_volume": NaN' in text
    back = Grasp.from_json(json.loads(text))
    assert back == g and np.isnan(back.volume[0])


def _bad(**change):
    def edit(d):
        for key, value in change.items():
            if value is KeyError:
                del d[key]
            elif callable(value):
                d[key] = value(d[key])
            else:
                d[key] = value
        return d
    return edit


@pytest.mark.parametrize("edit,message", [
    (_bad(X_WP=KeyError), "missing 'X_WP'"),
    (_bad(X_WP=lambda X: [row[:3] for row in X[:3]]), "X_WP must be 4x4"),
    (_bad(X_WP=lambda X: [[float("nan")] + row[1:] for row in X]), "X_WP must be finite"),
    (_bad(X_WP=lambda X: [[2 * v for v in row[:3]] + row[3:] for row in X[:3]] + [X[3]]), "rigid transform"),
    (_bad(X_WP=lambda X: X[:3] + [[0.0, 0.0, 1.0, 1.0]]), "bottom row"),
    (_bad(X_WP=lambda X: [[-row[0]] + row[1:] for row in X[:3]] + [X[3]]), "proper rotation"),
    (_bad(X_WP="eye"), "X_WP must be"),
    (_bad(spread=float("inf")), "spread must be finite"),
    (_bad(spread=lambda s: s + 0.1), "differs from joints"),
    (_bad(joints=lambda q: q[:6]), "joints must be 7 numbers"),
    (_bad(joint_names=lambda n: n[::-1]), "joint_names must be"),
    (_bad(contacts=lambda cs: cs + [{"link": "thumb", "point": [0, 0, 0], "normal": [1, 0, 0]}]), "not one of"),
    (_bad(contacts=lambda cs: cs + [{"link": "palm", "point": [0, 0, 0], "normal": [2, 0, 0]}]), "unit vector"),
    (_bad(contacts=lambda cs: cs + [{"link": "palm", "point": [0, 0]}]), r"contacts\[\d+\] must have"),
    (_bad(volume=lambda v: v[1:]), "samples but epsilon has"),
    (_bad(epsilon=lambda e: [float("nan")] + e[1:]), "epsilon must be finite"),
    (_bad(rank=1.5), "rank must be an integer"),
])
def test_grasp_from_json_rejects_bad_data(planned, edit, message):
    import copy

    from usn_drake.grasping.grasp import Grasp

    d = edit(copy.deepcopy(planned.grasps[0].to_json()))
    with pytest.raises(ValueError, match=message):
        Grasp.from_json(d)


def test_read_grasps_names_the_file_and_the_grasp(tmp_path, planned):
    import json

    from usn_drake.app.grasp_files import read_grasps
    from usn_drake.errors import GraspFileError

    grasps = [g.to_json() for g in planned.grasps]
    path = tmp_path / "grasps.json"
    path.write_text(json.dumps({"grasps": grasps}))
    assert read_grasps(path) == planned.grasps
    # A hand-written grasp: a pose and a spread; the open hand, no samples, its place as rank.
    path.write_text(json.dumps({"grasps": [{"X_WP": np.eye(4).tolist(), "spread": 0.3}]}))
    (g,) = read_grasps(path)
    assert g.rank == 0 and g.joints.tolist() == [0.3] + [0.0] * 6 and np.isnan(g.mean_epsilon)
    grasps[1]["X_WP"] = grasps[1]["X_WP"][:3]
    path.write_text(json.dumps({"grasps": grasps}))
    with pytest.raises(GraspFileError, match=r"grasps\.json: grasps\[1\]: X_WP must be 4x4"):
        read_grasps(path)
    path.write_text("{not json")
    with pytest.raises(GraspFileError, match="grasps.json: not a grasps file"):
        read_grasps(path)


# --- Candidates honour "up" ---------------------------------------------------------------------

BOUNDS = np.array([[0.0, 0.0, 0.0], [0.2, 0.1, 0.3]])   # centre (0.1, 0.05, 0.15), x1.5 half (0.15, 0.075, 0.225)


def _world_z_grid(bounds, n_azimuth=10, elevations_deg=(0.0, 20.0, 40.0, 60.0, 80.0), rolls=4,
                  spreads=(0.0, np.pi / 3, np.pi / 2), scale=1.5, min_height=None):
    """The grid as it was written for world z up (the authors' parametrisation), as the reference."""
    lo, hi = bounds
    centre, half = (lo + hi) / 2, (hi - lo) / 2 * scale
    poses = []
    for el in np.deg2rad(elevations_deg):
        for az in np.linspace(0, 2 * np.pi, n_azimuth, endpoint=False):
            p = centre + half * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
            if min_height is not None:
                p[2] = max(p[2], min_height)
            poses += [palm_pose(p, centre - p, r) for r in np.linspace(0, np.pi, rolls, endpoint=False)
                      for _ in spreads]
    return np.stack(poses)


def test_uniform_candidates_for_world_z_are_unchanged():
    """``approach_points="ellipsoid"`` (the default) is the authors' grid, bit for bit."""
    np.testing.assert_array_equal(uniform_candidates(BOUNDS).X_WP, uniform_candidates(BOUNDS, approach_points="ellipsoid").X_WP)
    c = uniform_candidates(BOUNDS, approach_points="ellipsoid")
    # Known poses: the first approaches along -x from (0.25, 0.05, 0.15), palm x down -y.
    first = np.array([[0.0, 0.0, -1.0, 0.25], [-1.0, 0.0, 0.0, 0.05], [0.0, 1.0, 0.0, 0.15], [0, 0, 0, 1]])
    np.testing.assert_allclose(c.X_WP[0], first, atol=1e-15)
    np.testing.assert_array_equal(c.spread[:3], [0.0, np.pi / 3, np.pi / 2])
    last = c.X_WP[-1]   # elevation 80 deg, azimuth 324 deg
    d = np.array([np.cos(np.deg2rad(80)) * np.cos(np.deg2rad(324)), np.cos(np.deg2rad(80)) * np.sin(np.deg2rad(324)),
                  np.sin(np.deg2rad(80))])
    np.testing.assert_allclose(last[:3, 3], [0.1, 0.05, 0.15] + np.array([0.15, 0.075, 0.225]) * d, atol=1e-15)
    lifted = uniform_candidates(BOUNDS, min_height=0.2, approach_points="ellipsoid")
    np.testing.assert_allclose(lifted.X_WP[0, :3, 3], [0.25, 0.05, 0.2], atol=1e-15)
    np.testing.assert_allclose(lifted.X_WP[0, :3, 2], np.array([-0.15, 0.0, -0.05]) / np.hypot(0.15, 0.05), atol=1e-15)
    # The whole grid, bit for bit, with and without lifting, for default and explicit "up".
    for kwargs in ({}, {"min_height": 0.2}, {"n_azimuth": 3, "elevations_deg": (10.0, 70.0), "rolls": 2}):
        ref = _world_z_grid(BOUNDS, **kwargs)
        np.testing.assert_array_equal(uniform_candidates(BOUNDS, approach_points="ellipsoid", **kwargs).X_WP, ref)
        np.testing.assert_array_equal(uniform_candidates(BOUNDS, up=(0.0, 0.0, 1.0), approach_points="ellipsoid",
                                                         **kwargs).X_WP, ref)


def test_radial_approaches_follow_the_grid_directions_on_a_flat_long_box():
    """The hammer's box on the table (18 x 33 x 3.3 cm): the authors' points tilt every approach
    towards the long axes (the steepest comes in at 46 degrees), the radial ones approach along the
    grid's own directions, up to 80 degrees of elevation; both lie on the same ellipsoid, and on a
    cube (a sphere) they are the same candidates."""
    from usn_drake.grasping.candidates import candidates_from_params

    bounds = np.array([[0.46, -0.165, 0.0], [0.64, 0.165, 0.033]])
    centre, half = bounds.mean(axis=0), (bounds[1] - bounds[0]) / 2 * 1.5
    radial, authors = uniform_candidates(bounds, approach_points="radial"), uniform_candidates(bounds)
    for c in (radial, authors):
        np.testing.assert_allclose(np.sum(((c.X_WP[:, :3, 3] - centre) / half) ** 2, axis=1), 1.0, atol=1e-12)
    descent = -radial.X_WP[:, 2, 2]
    assert descent.max() == pytest.approx(np.sin(np.deg2rad(80)), abs=1e-12)
    np.testing.assert_allclose(np.unique(descent.round(12)), np.sin(np.deg2rad([0, 20, 40, 60, 80])), atol=1e-12)
    authors_descent = -authors.X_WP[:, 2, 2]
    assert authors_descent.max() < 0.73 and (authors_descent < 0.3).sum() == 456     # 46 degrees at the steepest
    # Same directions in the same order as the authors' grid: only where each approach starts moved.
    np.testing.assert_array_equal(radial.spread, authors.spread)
    cube = np.array([[0.0, 0.0, 0.0], [0.1, 0.1, 0.1]])
    np.testing.assert_allclose(uniform_candidates(cube, approach_points="radial").X_WP, uniform_candidates(cube).X_WP,
                               atol=1e-15)
    params = np.array([[0.3, np.deg2rad(80), 0.0, 0.0]])
    c = candidates_from_params(centre, half, params, approach_points="radial")
    assert -c.X_WP[0, 2, 2] == pytest.approx(np.sin(np.deg2rad(80)), abs=1e-12)
    with pytest.raises(ValueError, match="approach_points must be one of ellipsoid, radial"):
        uniform_candidates(bounds, approach_points="sphere")
    with pytest.raises(ValueError, match="positive size on every axis"):
        uniform_candidates(np.array([[0.0, 0.0, 0.1], [0.1, 0.1, 0.1]]), approach_points="radial")


def test_both_approach_points_offer_the_authors_grid_then_the_new_radial_candidates():
    """``"both"``: the authors' 600 first, unchanged and in their order, then the radial
    candidates that are not among them (on the hammer's box the two grids share the 24 level
    candidates along its long axis; on a cube they are the same 600); the other sizes of grid
    keep about that many of each, and the annealing planner, one placement a chain, refuses it."""
    from usn_drake.grasping.candidates import candidates_from_params

    bounds = np.array([[0.46, -0.165, 0.0], [0.64, 0.165, 0.033]])
    both, authors = uniform_candidates(bounds, approach_points="both"), uniform_candidates(bounds)
    radial = uniform_candidates(bounds, approach_points="radial")
    assert len(both) == 1176
    np.testing.assert_array_equal(both.X_WP[:600], authors.X_WP)
    np.testing.assert_array_equal(both.spread[:600], authors.spread)
    shared = np.abs(radial.X_WP - authors.X_WP).max(axis=(1, 2)) <= 1e-9
    assert shared.sum() == 24 and np.allclose(radial.X_WP[shared, 2, 2], 0.0)   # level, along the long axis
    np.testing.assert_array_equal(both.X_WP[600:], radial.X_WP[~shared])
    cube = np.array([[0.0, 0.0, 0.0], [0.1, 0.1, 0.1]])
    assert len(uniform_candidates(cube, approach_points="both")) == 600
    small = default_candidates(bounds, 300, approach_points="both")
    np.testing.assert_array_equal(small.X_WP[:288], default_candidates(bounds, 300).X_WP)
    assert 288 < len(small) <= 576
    centre, half = bounds.mean(axis=0), (bounds[1] - bounds[0]) / 2 * 1.5
    with pytest.raises(ValueError, match="uniform grid"):
        candidates_from_params(centre, half, np.zeros((1, 4)), approach_points="both")


def test_uniform_candidates_come_from_above_along_up():
    """A camera-frame box (up = -y): every approach is level or downward along up, and the
    authors' approach points sit at the elevation grid's heights above the centre (radial ones
    approach at the grid's angles)."""
    up = np.array([0.0, -1.0, 0.0])
    centre, half = BOUNDS.mean(axis=0), (BOUNDS[1] - BOUNDS[0]) / 2 * 1.5
    elevations = (0.0, 20.0, 40.0, 60.0, 80.0)
    c = uniform_candidates(BOUNDS, up=up)
    assert len(c) == 600
    approach, p = c.X_WP[:, :3, 2], c.X_WP[:, :3, 3]
    assert np.all(approach @ up <= 1e-12)
    assert np.all(approach[-120:] @ up < -0.8)          # the last elevation (80 deg): from well above
    heights = (p - centre) @ up
    np.testing.assert_allclose(np.unique(heights.round(12)), half[1] * np.sin(np.deg2rad(elevations)), atol=1e-12)
    radial = uniform_candidates(BOUNDS, up=up, approach_points="radial").X_WP[:, :3, 2]   # at the grid's own angles
    np.testing.assert_allclose(np.unique((-radial @ up).round(12)), np.sin(np.deg2rad(elevations)), atol=1e-12)
    to_centre = (centre - p) / np.linalg.norm(centre - p, axis=1, keepdims=True)
    np.testing.assert_allclose(np.einsum("ij,ij->i", approach, to_centre), 1.0, atol=1e-12)
    # min_height is measured along up: nothing below it, and only the low ones moved.
    floor = centre @ up + 0.05
    lifted = uniform_candidates(BOUNDS, up=up, min_height=floor)
    assert np.all(lifted.X_WP[:, :3, 3] @ up >= floor - 1e-12)
    moved = np.any(lifted.X_WP[:, :3, 3] != p, axis=1)
    assert moved.any() and np.all(heights[moved] < 0.05)
    np.testing.assert_allclose((lifted.X_WP[moved, :3, 3] - p[moved]) @ np.eye(3)[[0, 2]].T, 0.0, atol=1e-15)


def test_grasps_from_a_camera_frame_cloud_come_from_above(tmp_path):
    """End to end: a can seen by the station's camera, saved in the camera frame (.npy): every
    planned approach is level or downward along the camera's up (-y), none from behind or below."""
    from usn_drake.app.grasp_files import plan_from_cloud, read_grasps
    from usn_drake.data.views import look_at, render_partial_view

    can = trimesh.creation.cylinder(radius=0.035, height=0.12, sections=64)
    can.apply_translation([0.55, 0.0, 0.06])
    view = render_partial_view(can, look_at([0.55, 0.65, 0.40], [0.55, 0.0, 0.06]))
    cloud = tmp_path / "can.npy"
    np.save(cloud, view.points_C)
    doc = plan_from_cloud(cloud, tmp_path / "grasps.json", samples=3, candidates=120, plot=False)
    grasps = read_grasps(tmp_path / "grasps.json")
    assert doc["frame"] == "camera" and len(grasps) >= 5
    approach = np.array([g.X_WP[:3, 2] for g in grasps])
    up_C = np.array([0.0, -1.0, 0.0])
    assert np.all(approach @ up_C <= 1e-9)
    assert np.any(approach @ up_C < -0.9)   # some straight down onto the can's top
    assert grasps[0].mean_epsilon > 0


# --- Hand clearance against a table (grasping.clearance) ----------------------------------------

TABLE_Z = 0.1
OPEN = np.zeros(7)


def _palm_down(height_above_table: float) -> np.ndarray:
    return palm_pose(np.array([0.5, 0.0, TABLE_Z + height_above_table]), np.array([0.0, 0.0, -1.0]), 0.3)


def _palm(x_axis, y_axis, height) -> np.ndarray:
    X = np.eye(4)
    X[:3, 0], X[:3, 1] = x_axis, y_axis
    X[:3, 2] = np.cross(x_axis, y_axis)
    X[:3, 3] = [0.5, 0.0, height]
    return X


def test_hand_model_reads_the_base_cylinder():
    (cyl,) = default_hand().cylinders
    assert (cyl.link, cyl.radius, cyl.length) == ("bh_base", 0.042, 0.015)
    np.testing.assert_array_equal(cyl.X_LC[:3, 3], [0.0, 0.0, 0.0075])


def test_lowest_point_of_the_hand_known_answers():
    """From the SDF's dimensions. Palm down: the knuckles and proximal links stand 10 mm proud
    of the palm face. Palm down, tilted 30 deg towards the thumb: the thumb's distal corner,
    178 mm out and 8 mm proud. Palm up, tilted 20 deg: the base cylinder's rim, 99 mm behind
    the palm face and 42 mm off the axis."""
    from usn_drake.grasping.clearance import hand_lowest_height

    h = 0.3
    assert float(hand_lowest_height(_palm_down(h - TABLE_Z), OPEN)) == pytest.approx(h - 0.010, abs=1e-9)
    b = np.deg2rad(30)
    tilted_down = _palm([0.0, 1.0, 0.0], [np.cos(b), 0.0, -np.sin(b)], h)
    expected = h - (0.05 + 0.07 + 0.058) * np.sin(b) - 0.016 / 2 * np.cos(b)
    assert float(hand_lowest_height(tilted_down, OPEN)) == pytest.approx(expected, abs=1e-9)
    b = np.deg2rad(20)
    tilted_up = _palm([0.0, -1.0, 0.0], [np.cos(b), 0.0, -np.sin(b)], h)
    assert tilted_up[2, 2] > 0.9
    expected = h - (0.099 * np.cos(b) + 0.042 * np.sin(b))
    assert float(hand_lowest_height(tilted_up, OPEN)) == pytest.approx(expected, abs=1e-9)
    # Batched, and along another "up": the same numbers.
    X = np.stack([_palm_down(h - TABLE_Z), tilted_down, tilted_up])
    low = hand_lowest_height(X, np.zeros((3, 7)))
    assert low.shape == (3,) and low[2] == pytest.approx(expected, abs=1e-9)
    R = trimesh.transformations.rotation_matrix(0.7, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(hand_lowest_height(R @ X, OPEN, up=R[:3, 2]), low, atol=1e-12)


def test_table_clearance_known_answers():
    from usn_drake.grasping.clearance import check_table_clearance

    def check(X, joints, spread=0.0):
        return check_table_clearance(X, joints, spread, TABLE_Z, clearance=0.01, pregrasp_distance=0.2)

    # Palm straight down, its face 6 cm above the table. The open hand, as the driver holds it,
    # has its distal links at the coupling's 42 deg: their far lower corners (58 mm along the
    # link, 8 mm half-thickness) hang 58 sin 42 + 8 cos 42 = 44.75 mm below the palm face.
    dip = 0.058 * np.sin(np.deg2rad(42)) + 0.008 * np.cos(np.deg2rad(42))
    r = check(_palm_down(0.06), OPEN)
    assert r.ok.tolist() == [True] and r.reason == [None]
    assert r.lowest[0] == pytest.approx(TABLE_Z + 0.06 - dip, abs=1e-12)
    # 2 mm above: the curled fingertips are through the table at contact (not at the pre-grasp).
    r = check(_palm_down(0.002), OPEN)
    assert r.ok.tolist() == [False] and r.reason == ["approach_below_table"]
    assert r.lowest[0] == pytest.approx(TABLE_Z + 0.002 - dip, abs=1e-12)
    # From below the table, upwards: the pre-grasp pose is already under it.
    r = check(palm_pose(np.array([0.5, 0.0, TABLE_Z + 0.15]), np.array([0.0, 0.0, 1.0]), 0.0), OPEN)
    assert r.reason == ["pregrasp_below_table"]
    # Horizontal approach, thumb up, fingers 1 and 2 spread level: open, the palm's lower edge
    # (55 mm) is 15 mm above the table; closed, the thumb curls over (proximal 140 deg, distal
    # 50 deg) and its distal link reaches 63 mm below the palm centre: under the clearance.
    X = palm_pose(np.array([0.5, 0.0, TABLE_Z + 0.07]), np.array([1.0, 0.0, 0.0]), 0.0)
    assert X[2, 1] == pytest.approx(1.0)   # palm +y (the thumb) is world up
    closed = np.r_[np.pi / 2, np.tile([np.deg2rad(140), np.deg2rad(50)], 3)]
    r = check(X, closed, np.pi / 2)
    assert r.reason == ["closed_hand_below_table"] and r.lowest[0] < TABLE_Z + 0.01
    r_open = check(X, np.r_[np.pi / 2, np.zeros(6)], np.pi / 2)
    assert r_open.ok[0] and r_open.lowest[0] == pytest.approx(TABLE_Z + 0.015, abs=1e-9)
    # All at once: the same verdicts, in order.
    r = check(np.stack([_palm_down(0.06), _palm_down(0.002), X]), np.stack([OPEN, OPEN, closed]),
              np.array([0.0, 0.0, np.pi / 2]))
    assert r.ok.tolist() == [True, False, False]
    assert r.reason == [None, "approach_below_table", "closed_hand_below_table"]


def test_contacts_on_a_mesh_take_its_faces_normals():
    """Issue 10 item 3: with the mesh given, contacts move onto its faces and take their normals.
    On a box the grid's normals near edges are averages (measured up to ~20 deg off); the mesh's are
    exact axis directions, and every point lies on the box's surface."""
    from usn_drake.grasping.mesh_contacts import contacts_on_mesh

    half = np.array([0.03, 0.04, 0.06])
    box = trimesh.creation.box(extents=2 * half)
    sdf = sdf_from_mesh(box)
    c = uniform_candidates(box.bounds, n_azimuth=8, elevations_deg=(0.0, 40.0, 80.0))
    grid = close_hand(c.X_WP, c.spread, sdf)
    snapped = contacts_on_mesh(grid, box)
    m = snapped.in_contact[:, 0]
    assert m.sum() > 100
    n, p = snapped.contact_normals[:, 0][m], snapped.contact_points[:, 0][m]
    assert np.all(np.isclose(np.abs(n).max(axis=1), 1.0, atol=1e-9))          # axis directions
    on_face = np.isclose(np.abs(p), half, atol=1e-9)
    assert np.all(on_face.any(axis=1)) and np.all(np.abs(p) <= half + 1e-9)   # on the surface
    grid_n = grid.contact_normals[:, 0][m]
    assert np.degrees(np.arccos(np.clip((grid_n * n).sum(1), -1, 1))).max() > 5.0   # the grid's are not
    np.testing.assert_array_equal(snapped.in_contact, grid.in_contact)


# --- Cheaper signed distances and set-up (issue 10: Algorithm 1 end to end) ------------------------


@pytest.mark.parametrize("shape, fill", [((80, 80, 80), 0.002), ((17, 23, 31), 0.05), ((17, 23, 31), 0.6),
                                         ((5, 6, 7), 0.9), ((1, 9, 4), 0.3), ((40, 3, 40), 0.97)])
def test_distance_transform_is_scipys(shape, fill):
    """The compiled transforms give scipy's signed distances (to float32 rounding)."""
    from usn_drake.grasping.sdf import _signed_distance_scipy, signed_distance_from_occupancy

    occupied = np.random.default_rng(sum(shape)).random(shape) < fill
    np.testing.assert_allclose(signed_distance_from_occupancy(occupied, 0.0015),
                               _signed_distance_scipy(occupied, 0.0015), rtol=1e-6, atol=1e-9)


def test_distance_transform_of_solids_touching_the_border():
    from usn_drake.grasping.sdf import _signed_distance_scipy, signed_distance_from_occupancy

    ball = np.sum(np.square(np.indices((30, 30, 30)) - np.array([4, 15, 26])[:, None, None, None]), axis=0) < 81
    slab = np.zeros((12, 10, 8), bool)
    slab[0] = True
    for occupied in (ball, slab, np.pad(np.ones((4, 4, 4), bool), 1)):
        out = np.full(occupied.shape, np.nan, np.float32)
        signed_distance_from_occupancy(occupied, 0.002, out=out)     # every voxel written
        np.testing.assert_allclose(out, _signed_distance_scipy(occupied, 0.002), rtol=1e-6, atol=1e-9)
    # All inside: negative everywhere, deepest in the middle (the way out of the grid).
    solid = signed_distance_from_occupancy(np.ones((6, 6, 6), bool), 0.002)
    assert solid.max() < 0 and solid[2:4, 2:4, 2:4].min() == solid.min()


def test_a_batch_of_shapes_gets_each_shapes_own_distances():
    """All shapes at once (one inside box shared by the batch): every shape's distances are still
    scipy's for that shape alone, whether it is small, touches the border, is empty or all inside."""
    from usn_drake.grasping.sdf import _signed_distance_scipy, signed_distance_from_occupancy, signed_distances

    rng = np.random.default_rng(7)
    shape = (24, 20, 28)
    small = np.zeros(shape, bool)
    small[10:13, 8:10, 5:9] = True
    corner = np.sum(np.square(np.indices(shape) - np.array([0, 19, 27])[:, None, None, None]), axis=0) < 60
    block = np.zeros(shape, bool)
    block[9:14, 7:11, 4:10] = True                # a box of its own: the shared box is its box grown
    tight = np.stack([small, block, np.zeros(shape, bool)])
    wide = np.stack([corner, rng.random(shape) < 0.3, np.ones(shape, bool)])
    for batch in (tight, wide):
        out = np.full(batch.shape, np.nan, np.float32)
        signed_distances(batch, 0.002, out)
        for s in range(len(batch)):
            if batch[s].any() and not batch[s].all():
                np.testing.assert_allclose(out[s], _signed_distance_scipy(batch[s], 0.002), rtol=1e-6, atol=1e-9)
    assert np.all(signed_distances(tight, 0.002, np.empty(tight.shape, np.float32))[2] == 1.0)  # empty: far
    solid = out[2]
    np.testing.assert_array_equal(solid, signed_distance_from_occupancy(np.ones(shape, bool), 0.002))
    # Each centre is as deep as its way out of the grid: 1 voxel at a corner, 10 in the middle.
    assert solid[0, 0, 0] == pytest.approx(-0.5 * 0.002) and solid[12, 10, 14] == pytest.approx(-9.5 * 0.002)
    assert solid.min() == solid[12, 10, 14]


def test_kernel_normals_are_the_interpolated_gradient(cylinder):
    """Contact normals come from the distance's central differences, taken where needed: exactly the
    trilinear interpolation of np.gradient's grids (which the batch no longer keeps)."""
    import numba

    from usn_drake.grasping import closure_kernels as kernels

    _, sdf = cylinder
    grid, f = sdf.volume[0, 0].numpy(), sdf.frame
    gradient = np.stack(np.gradient(grid, f.voxel_size)).astype(np.float32)
    origin, R, h = np.asarray(f.origin_W, float), np.asarray(f.R_WG, float), float(f.voxel_size)

    @numba.njit
    def both(points):
        out = np.empty((len(points), 2, 3))
        for p in range(len(points)):
            x, y, z = points[p, 0], points[p, 1], points[p, 2]
            out[p, 0, 0], out[p, 0, 1], out[p, 0, 2] = kernels._grid_normal(grid, origin, R, h, x, y, z)
            i0, j0, k0, fi, fj, fk, _ = kernels._cell(grid.shape[0], origin, R, h, x, y, z)
            g = np.array([kernels._trilinear(gradient[a], i0, j0, k0, fi, fj, fk) for a in range(3)])
            n = R @ g
            out[p, 1] = n / max(np.sqrt(np.sum(n * n)), 1e-9)
        return out

    rng = np.random.default_rng(4)
    points = f.to_world(rng.uniform(-2, f.size + 2, (3000, 3)))     # faces, edges and outside too
    normals = both(points)
    np.testing.assert_allclose(normals[:, 0], normals[:, 1], rtol=0, atol=1e-12)


def test_query_normals_are_central_differences(cylinder):
    """``query``'s normals: inside the grid the same interpolated gradient (to float32 rounding)."""
    import torch

    _, sdf = cylinder
    f = sdf.frame
    rng = np.random.default_rng(5)
    u = rng.uniform(1, f.size - 2, (2000, 3))            # voxel-centre coordinates, off the grid's faces
    points = f.to_world(u + 0.5).astype(np.float32)
    d, n = sdf.query(points[None])
    gradient = torch.from_numpy(np.stack(np.gradient(sdf.volume[0, 0].numpy(), f.voxel_size))[None])
    grid = torch.as_tensor((sdf._centre_coords(points[None])[0] / (f.size - 1) * 2 - 1).flip(-1)[:, :, None, None])
    g = torch.nn.functional.grid_sample(gradient, grid, mode="bilinear", padding_mode="border",
                                        align_corners=True)[0, :, :, 0, 0].T.numpy() @ np.asarray(f.R_WG).T
    expected = g / np.linalg.norm(g, axis=1, keepdims=True)
    np.testing.assert_allclose(n[0].numpy(), expected, atol=2e-5)


def test_a_run_of_shapes_is_selected_without_a_copy(cylinder):
    mesh, _ = cylinder
    from usn_drake.geometry.grids import solid_voxelize, varley_fit

    frame = varley_fit(mesh.vertices, np.eye(3))
    grid = solid_voxelize(mesh, frame).astype(np.float32)
    batch = sdf_from_probability_grids(np.stack([grid, grid * 0.6, grid]), frame)
    tail = batch.select([1, 2])
    assert np.shares_memory(tail.volume.numpy(), batch.volume.numpy()) and len(tail) == 2
    np.testing.assert_array_equal(tail.volume.numpy(), batch.volume.numpy()[1:])
    picked = batch.select([2, 0])
    np.testing.assert_array_equal(picked.volume.numpy(), batch.volume.numpy()[[2, 0]])


def test_closing_again_reuses_the_hand_set_up_only_for_the_same_spreads(cylinder):
    """The mean and the samples are closed from the same candidates: the second closure reuses the
    hand's spheres and clusters, and other spreads get their own."""
    from usn_drake.grasping import closure

    mesh, sdf = cylinder
    c = uniform_candidates(mesh.bounds, n_azimuth=4, elevations_deg=(0.0, 40.0), min_height=0.02)
    first = close_hand(c.X_WP, c.spread, sdf)
    setup = closure._hand_setup(default_hand(), np.asarray(c.spread, float))
    again = close_hand(c.X_WP, c.spread, sdf)
    assert closure._hand_setup(default_hand(), np.asarray(c.spread, float)) is setup
    for name in ("X_WP", "joints", "contact_points", "contact_normals", "in_contact"):
        np.testing.assert_array_equal(getattr(first, name), getattr(again, name))
    other = np.roll(c.spread, 1)
    cached = close_hand(c.X_WP, other, sdf)
    closure._SETUPS.clear()
    fresh = close_hand(c.X_WP, other, sdf)
    assert not np.array_equal(other, c.spread)
    for name in ("joints", "contact_points", "in_contact"):
        np.testing.assert_array_equal(getattr(cached, name), getattr(fresh, name))


def test_batched_epsilon_and_volume_do_not_depend_on_the_batch():
    """Grasps are shared out over the workers in strides; each answer is that grasp's own."""
    from usn_drake.grasping import wrench_space as E

    grasps = [g for g in _random_grasps(90, seed=9) if len(g[0]) >= 3]
    L, P = 7, len(grasps)
    pts, nrm, mask = np.zeros((P, L, 3)), np.ones((P, L, 3)), np.zeros((P, L), bool)
    for i, (p, n) in enumerate(grasps):
        pts[i, :len(p)], nrm[i, :len(p)], mask[i, :len(p)] = p, n, True
    args = (np.tile([0.5, 0.1, 0.2], (P, 1)), np.full(P, 0.05), 1.0, 8)
    for kernel in (E.epsilon_batch, E.volume_batch):
        together, status = kernel(pts, nrm, mask, *args)
        alone = [kernel(pts[i:i + 1], nrm[i:i + 1], mask[i:i + 1], args[0][:1], args[1][:1], 1.0, 8) for i in range(P)]
        np.testing.assert_array_equal(together, [a[0][0] for a in alone])
        np.testing.assert_array_equal(status, [a[1][0] for a in alone])



def test_resisting_given_loads_with_and_without_torsional_friction():
    """Two fingertips pinching a sphere across x (mu = 1) hold its weight in any direction, but
    point contacts on the pinch axis cannot resist a twist about it; soft fingers can. One contact
    cannot even resist a push away from it."""
    from usn_drake.grasping.quality import resists_loads

    r = 0.04
    points = np.array([[r, 0, 0], [-r, 0, 0]])
    normals = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    weights = np.hstack([np.vstack([np.eye(3), -np.eye(3)]), np.zeros((6, 3))])
    twist = np.array([[0, 0, 0, 1.0, 0, 0]])
    assert resists_loads(points, normals, np.zeros(3), weights)
    assert not resists_loads(points, normals, np.zeros(3), twist)
    assert resists_loads(points, normals, np.zeros(3), twist, torsion_radius=0.005)
    assert not resists_loads(points[:1], normals[:1], np.zeros(3), weights)
    # The contact at +x pushes towards -x: it balances a load along +x, not one along -x.
    assert resists_loads(points[:1], normals[:1], np.zeros(3), weights[:1])
    assert not resists_loads(points[:1], normals[:1], np.zeros(3), weights[3:4])
    assert resists_loads(np.vstack([points, [[0, r, 0]]]), np.vstack([normals, [[0, 0, 0]]]), np.zeros(3), weights)
    assert not resists_loads(points, normals, np.zeros(3), weights, mu=0.0)   # frictionless: not along y
    with pytest.raises(ValueError, match="torsion_radius"):
        resists_loads(points, normals, np.zeros(3), weights, torsion_radius=-1.0)


def test_soft_finger_epsilon_of_a_pinch():
    """The same pinch has no force closure as point contacts (nothing resists a twist about the
    pinch axis: epsilon 0) but has it as soft fingers, and a larger torsion radius only grows the
    wrench space. The twist a soft finger can take is mu * radius per unit normal force: with two
    fingers and unit forces the pure twist about x reaches 2 mu r / max_radius, and epsilon (the
    nearest boundary) is no larger than that."""
    from usn_drake.grasping.quality import contact_wrenches, grasp_quality

    r, R = 0.04, 0.04
    points = np.array([[r, 0, 0], [-r, 0, 0]])
    normals = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    assert grasp_quality(points, normals, np.zeros(3), R).epsilon == 0.0
    soft = [grasp_quality(points, normals, np.zeros(3), R, torsion_radius=t).epsilon for t in (0.002, 0.005, 0.01)]
    assert 0 < soft[0] < soft[1] < soft[2]
    for t, eps in zip((0.002, 0.005, 0.01), soft):
        assert eps <= 2 * 1.0 * t / R + 1e-9
    assert len(contact_wrenches(points, normals, np.zeros(3), R, torsion_radius=0.005)) == 2 * (8 + 2)
    with pytest.raises(ValueError, match="torsion_radius"):
        grasp_quality(points, normals, np.zeros(3), R, torsion_radius=float("nan"))


def test_hand_set_up_built_once_per_spread_is_each_candidates_own():
    """Candidates share a few spreads: the set-up built once per spread and handed out must equal
    the one built candidate by candidate, clusters included (the first candidate's spread is not
    the smallest, so the order of first use matters)."""
    from usn_drake.grasping import closure

    hand = default_hand()
    spread = np.array([1.2, 0.0, 0.5, 1.2, 0.0, 0.3, 0.5])
    closure._SETUPS.clear()
    shared = closure._hand_setup(hand, spread)
    own = closure._build_setup(hand, spread)
    for name in ("open_points", "open_radii", "palm", "palm_radii"):
        np.testing.assert_array_equal(getattr(shared, name), getattr(own, name))
    for groups in ("open_groups", "palm_groups"):
        a, b = getattr(shared, groups), getattr(own, groups)
        for field in ("order", "starts", "centres", "spread", "radius", "offset"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert shared.fingers.keys() == own.fingers.keys()
    for name in shared.fingers:
        np.testing.assert_array_equal(shared.fingers[name], own.fingers[name])
    for f in own.geoms:
        for field in ("joint", "radial", "up", "normal"):
            np.testing.assert_array_equal(getattr(shared.geoms[f], field), getattr(own.geoms[f], field))


def test_plan_closes_on_the_samples_only_the_candidates_that_reach_the_mean(cylinder, monkeypatch):
    """Candidates that miss the mean shape are not closed on the samples, and the plan (ranks,
    refusals, stand-offs, epsilon and volumes) is the one that closing every candidate on every
    sample gives."""
    from usn_drake.grasping import planner
    from usn_drake.grasping.candidates import Candidates

    mesh, sdf = cylinder
    c = uniform_candidates(mesh.bounds, n_azimuth=4, elevations_deg=(0.0, 40.0), min_height=0.02)
    X = c.X_WP.copy()
    X[::3, :3, 3] += 0.3 * X[::3, :3, 0]          # every third candidate aims 30 cm to the side: it misses
    stop = np.full(len(c), np.nan)
    stop[1::4] = 0.12                              # and some stop short (stand-offs), as the table makes them
    cands = Candidates(X, c.spread, stop)
    samples = sdf.select([0, 0])
    closed = []

    def spy(X_WP, spread, shapes, *args, only=None, **kwargs):
        closed.append((len(shapes), len(X_WP) if only is None else len(only)))
        return close_hand(X_WP, spread, shapes, *args, only=only, **kwargs)

    monkeypatch.setattr(planner, "close_hand", spy)
    everything = close_hand(cands.X_WP, cands.spread, samples, stop_travel=stop)
    mean = close_hand(cands.X_WP, cands.spread, sdf, stop_travel=stop)
    reach = mean.touched[:, 0] & mean.in_contact[:, 0].any(axis=-1)
    assert 0 < reach.sum() < len(cands) and not reach[::3].any() and reach[1::4].any()
    held = np.isfinite(stop)
    for metric in ("epsilon", "volume"):
        scores = score_closures(everything, samples, volume=metric == "volume")
        ranked = [int(i) for i in rank_candidates(scores, metric) if reach[i]]
        ranked = [i for i in ranked if not held[i]] + [i for i in ranked if held[i]]

        def no_wide_spread(X_WP, joints, spread, held_back):   # a verdict per grasp, as the table check's
            ok = spread < 1.5
            return ok, ["refused" if not k else "" for k in ok]

        closed.clear()
        plan = planner.plan_grasps(sdf, samples, cands, metric=metric, top=None, accept=no_wide_spread)
        assert closed == [(1, len(cands)), (len(samples), reach.sum())]
        assert plan.pairs_closed == reach.sum() * len(samples) and plan.reached == reach.sum()
        refused = [r for r in range(len(ranked)) if cands.spread[ranked[r]] >= 1.5]
        assert 0 < len(refused) < len(ranked)
        assert [(g.rank, g.candidate) for g in plan.grasps] == [(r, ranked[r]) for r in range(len(ranked))
                                                                if r not in refused]
        assert [r for r, _ in plan.rejected] == refused
        volumes = score_closures(everything, samples, volume=True).volume
        for g in plan.grasps:
            np.testing.assert_array_equal(g.epsilon, scores.epsilon[g.candidate])
            np.testing.assert_array_equal(g.volume, volumes[g.candidate])
            np.testing.assert_array_equal(g.joints, mean.joints[g.candidate, 0])
    with pytest.raises(ValueError, match="indices, not a mask"):
        close_hand(cands.X_WP, cands.spread, sdf, only=reach)


def test_bounded_plan_keeps_the_grasps_ranks_and_scores_of_scoring_every_pair(cylinder):
    """``plan_grasps`` measures epsilon only for candidates that could be kept; on five different
    sampled shapes, with stand-offs and a per-grasp refusal, the kept grasps, their ranks, per-sample
    epsilon and volumes, and the refusals as far as the ranking is exact, are those of scoring
    every pair, with fewer pairs scored."""
    from usn_drake.geometry.grids import solid_voxelize, varley_fit
    from usn_drake.grasping import planner
    from usn_drake.grasping.candidates import Candidates

    mesh, _ = cylinder
    frame = varley_fit(mesh.vertices, np.eye(3))
    shapes = []
    for radius, height in ((0.03, 0.15), (0.035, 0.14), (0.04, 0.15), (0.033, 0.16), (0.037, 0.13)):
        m = trimesh.creation.cylinder(radius=radius, height=height, sections=64)
        m.apply_translation([0.5, 0.0, height / 2])
        shapes.append(solid_voxelize(m, frame).astype(np.float32))
    samples = sdf_from_probability_grids(np.stack(shapes), frame)
    mean = sdf_from_probability_grids(np.mean(shapes, axis=0), frame)
    c = uniform_candidates(mesh.bounds, n_azimuth=8, elevations_deg=(0.0, 30.0, 60.0), min_height=0.02)
    stop = np.full(len(c), np.nan)
    stop[5::7] = 0.12
    cands = Candidates(c.X_WP, c.spread, stop)

    def no_wide_spread(X_WP, joints, spread, held_back):
        ok = spread < 1.5
        return ok, np.where(ok, "", "refused")

    closures = planner.close_hand(cands.X_WP, cands.spread, samples, stop_travel=stop)
    mean_closure = planner.close_hand(cands.X_WP, cands.spread, mean, stop_travel=stop)
    every = np.arange(len(cands))
    bounds = planner.epsilon_bounds(closures, samples, planner._bound_directions(mean_closure, mean, every, 1.0))
    assert np.all(bounds >= score_closures(closures, samples, volume=False).epsilon)   # every pair, not just the kept
    for accept in (None, no_wide_spread):
        full = planner.plan_grasps(mean, samples, cands, top=6, accept=accept, bounded=False)
        bounded = planner.plan_grasps(mean, samples, cands, top=6, accept=accept)
        assert len(bounded.grasps) == 6 and bounded.pairs_scored < full.pairs_scored == full.pairs_closed
        assert [(g.rank, g.candidate) for g in bounded.grasps] == [(g.rank, g.candidate) for g in full.grasps]
        for g, h in zip(bounded.grasps, full.grasps):
            np.testing.assert_array_equal(g.epsilon, h.epsilon)
            np.testing.assert_array_equal(g.volume, h.volume)
        exact = bounded.ranked_exactly
        assert exact >= bounded.grasps[-1].rank + 1
        assert [x for x in bounded.rejected if x[0] < exact] == [x for x in full.rejected if x[0] < exact]
        assert len(bounded.rejected) == len(full.rejected) and bounded.reached == full.reached
    assert full.rejected


def test_shape_statistics_are_those_of_the_surface_voxels():
    """Centroid of the occupied centres and the farthest surface centre (plus half a voxel), as
    listing the voxels and eroding the solid gives them, on random grids, balls and slabs."""
    from scipy import ndimage
    from scipy.spatial.transform import Rotation

    from usn_drake.geometry.grids import GridFrame
    from usn_drake.grasping.sdf import _grown_box, _stats_from_occupancy

    rng = np.random.default_rng(3)
    for trial in range(60):
        n = int(rng.integers(4, 30))
        if trial % 3 == 0:
            occupied = rng.random((n, n, n)) < rng.uniform(0.02, 0.9)
        elif trial % 3 == 1:
            index = np.indices((n, n, n)).transpose(1, 2, 3, 0) + 0.5
            occupied = ((index - rng.uniform(0, n, 3)) ** 2).sum(-1) < rng.uniform(1, n / 2) ** 2
        else:
            occupied = np.zeros((n, n, n), bool)
            a, b = sorted(rng.integers(0, n, 2))
            occupied[a:b + 1, :rng.integers(1, n + 1), rng.integers(0, n):] = True
        if not occupied.any():
            continue
        frame = GridFrame(rng.normal(size=3), Rotation.random(random_state=trial).as_matrix(), 0.003, n)
        centroid = frame.to_world(np.argwhere(occupied) + 0.5).mean(axis=0)
        box = _grown_box(occupied)
        surface = occupied[box] & ~ndimage.binary_erosion(occupied[box])
        surface_W = frame.to_world(np.argwhere(surface) + [s.start for s in box] + 0.5)
        radius = np.linalg.norm(surface_W - centroid, axis=1).max() + frame.voxel_size / 2
        stats = _stats_from_occupancy(occupied, frame)
        np.testing.assert_allclose(stats.centroid, centroid, rtol=0, atol=1e-12)
        assert stats.max_radius == pytest.approx(radius, rel=1e-12)
    empty = _stats_from_occupancy(np.zeros((5, 5, 5), bool), GridFrame(np.zeros(3), np.eye(3), 0.01, 5))
    assert empty.max_radius == 1e-3
