"""Objects, partial views and dataset shards."""

import json

import numpy as np
import pytest
import trimesh

from usn_drake.data import catalog, procedural
from usn_drake.data.dataset import DatasetError, DatasetSpec, build_dataset, jobs_for, load_split, make_example
from usn_drake.data.views import CameraIntrinsics, DepthNoise, look_at, render_partial_view


@pytest.mark.parametrize("family", list(procedural.FAMILIES))
def test_procedural_families_are_watertight_and_graspable(family):
    for seed in (0, 1, procedural.HOLDOUT_SEED_OFFSET):
        mesh = procedural.make_procedural(family, seed)
        assert mesh.is_watertight and mesh.volume > 0
        assert 0.04 <= mesh.extents.max() <= 0.25
        assert mesh.bounds[0][2] == pytest.approx(0.0)
    again = procedural.make_procedural(family, 0)
    np.testing.assert_allclose(again.vertices, procedural.make_procedural(family, 0).vertices)


def test_split_by_object():
    assert len(procedural.FAMILIES) >= 12
    train = set(catalog.procedural_training(3)) | set(catalog.ycb_training())
    hold = set(catalog.procedural_holdout(3)) | set(catalog.YCB_HOLDOUT)
    assert not train & hold
    assert all(not catalog.is_holdout(n) for n in train)
    assert all(catalog.is_holdout(n) for n in hold)
    train_families = {procedural.parse_procedural_name(n).family for n in train if n.startswith("proc_")}
    assert not train_families & set(procedural.HOLDOUT_FAMILIES) and len(procedural.HOLDOUT_FAMILIES) >= 2
    assert len(catalog.ycb_training()) + len(catalog.YCB_HOLDOUT) == 78


def test_partial_view_holds_only_the_visible_side():
    import trimesh

    mesh = trimesh.creation.box(extents=[0.06, 0.08, 0.12])
    centre = mesh.bounds.mean(axis=0)
    X_WC = look_at(centre + [0.6, 0.0, 0.0], centre)
    view = render_partial_view(mesh, X_WC)
    assert len(view.points_W) > 500
    # Only the face turned to the camera (+x) is seen.
    np.testing.assert_allclose(view.points_W[:, 0], mesh.bounds[1][0], atol=1e-6)
    np.testing.assert_allclose(view.points_C @ X_WC[:3, :3].T + X_WC[:3, 3], view.points_W, atol=1e-12)
    K = CameraIntrinsics()
    u = K.fx * view.points_C[:, 0] / view.points_C[:, 2] + K.cx
    np.testing.assert_allclose(u, view.pixels[:, 0], atol=1e-6)  # each point on its pixel's ray


def _plane(distance: float, yaw_deg: float = 0.0) -> trimesh.Trimesh:
    """A 20 cm square facing -x (towards a camera at the origin looking along +x at height 0.3),
    turned ``yaw_deg`` about z, centred ``distance`` ahead."""
    v = np.array([[0.0, -0.1, -0.1], [0.0, 0.1, -0.1], [0.0, 0.1, 0.1], [0.0, -0.1, 0.1]])
    plane = trimesh.Trimesh(v, [[0, 2, 1], [0, 3, 2]], process=False)
    plane.apply_transform(trimesh.transformations.rotation_matrix(np.deg2rad(yaw_deg), [0, 0, 1]))
    plane.apply_translation([distance, 0.0, 0.3])
    return plane


PLANE_CAMERA = look_at([0.0, 0.0, 0.3], [1.0, 0.0, 0.3])


@pytest.mark.parametrize("depth", [0.5, 1.4])
def test_axial_noise_follows_the_sensor_model(depth):
    """A plane square to the camera has depth exactly ``depth`` at every pixel; the noisy depths
    scatter about it with sigma(z) = a + b (z - 0.4)^2 and stay on their pixels' rays."""
    plane = _plane(depth)
    noise = DepthNoise()
    clean = render_partial_view(plane, PLANE_CAMERA)
    np.testing.assert_allclose(clean.points_C[:, 2], depth, atol=1e-12)
    noisy = render_partial_view(plane, PLANE_CAMERA, noise=noise, rng=np.random.default_rng(0))
    n = len(noisy.points_C)
    residual = noisy.points_C[:, 2] - depth
    sigma = noise.sigma_a + noise.sigma_b * (depth - 0.4) ** 2
    # Statistical tolerances: 5 standard errors of the sample mean (sigma / sqrt(n)) and of the
    # sample standard deviation (sigma / sqrt(2 n)) of n normal draws.
    assert abs(residual.mean()) < 5 * sigma / np.sqrt(n)
    assert residual.std() == pytest.approx(sigma, rel=5 / np.sqrt(2 * n))
    # Each point moved along its own pixel's ray: it still projects onto that pixel.
    K = CameraIntrinsics()
    u = K.fx * noisy.points_C[:, 0] / noisy.points_C[:, 2] + K.cx
    v = K.fy * noisy.points_C[:, 1] / noisy.points_C[:, 2] + K.cy
    np.testing.assert_allclose(np.stack([u, v], axis=1), noisy.pixels, atol=1e-6)
    # Random pixel loss: the kept fraction is 1 - dropout, within 5 binomial standard errors.
    N, p = len(clean.points_C), noise.dropout
    assert abs((N - n) / N - p) < 5 * np.sqrt(p * (1 - p) / N)


def test_grazing_pixels_are_dropped_exactly():
    """Turned 80 deg, the plane is seen at incidence angles either side of arccos(0.15): exactly
    the pixels whose ray meets it more obliquely than that are lost."""
    plane = _plane(0.6, yaw_deg=80.0)
    noise = DepthNoise(dropout=0.0)
    clean = render_partial_view(plane, PLANE_CAMERA)
    normal = plane.face_normals[0]
    rays = clean.points_W - PLANE_CAMERA[:3, 3]
    cos = np.abs(rays @ normal) / np.linalg.norm(rays, axis=1)
    expected = clean.pixels[cos > noise.grazing_cos]
    assert 0 < len(expected) < len(clean.pixels)        # both kinds of pixel are present
    noisy = render_partial_view(plane, PLANE_CAMERA, noise=noise, rng=np.random.default_rng(0))
    assert {tuple(p) for p in noisy.pixels} == {tuple(p) for p in expected}


def test_noise_drops_some_pixels_of_an_object_and_nothing_behind_the_camera_is_seen():
    mesh = catalog.load_object("proc_can_0")
    centre = mesh.bounds.mean(axis=0)
    X_WC = look_at(centre + [0.5, 0.2, 0.3], centre)
    clean = render_partial_view(mesh, X_WC)
    noisy = render_partial_view(mesh, X_WC, noise=DepthNoise(), rng=np.random.default_rng(0))
    assert 0.8 * len(clean.points_W) < len(noisy.points_W) < len(clean.points_W)
    assert render_partial_view(mesh, look_at(centre + [0.5, 0, 0], centre + [1.5, 0, 0])).points_W.shape == (0, 3)


def test_example_grids_share_a_frame():
    spec = DatasetSpec()
    mesh = catalog.load_object("proc_bottle_1")
    ex = make_example(mesh, np.random.default_rng(3), spec)
    assert ex.inputs.shape == ex.targets.shape == (40, 40, 40)
    # Every observed voxel lies on the object: (almost) all inside or next to the target.
    from scipy import ndimage

    near_target = ndimage.binary_dilation(ex.targets, iterations=2)
    assert np.mean(near_target[ex.inputs]) > 0.97
    assert ex.targets.sum() > 2 * ex.inputs.sum()  # the back side is unseen
    np.testing.assert_allclose(ex.frame.R_WG, ex.X_WC[:3, :3])


def test_shards_round_trip_and_resume(tmp_path):
    spec = DatasetSpec(procedural_per_family=1, procedural_holdout_per_family=1, use_ycb=False, views_train=2,
                       views_holdout_view=1, views_holdout_model=1, shard_size=8)
    out = tmp_path / "ds"
    manifest = build_dataset(out, spec, workers=1, progress=False)
    assert manifest["complete"] and manifest["splits"]["train"]["examples"] == len(jobs_for(spec, "train"))
    train = load_split(out, "train")
    assert len(train) == 2 * len(procedural.TRAINING_FAMILIES)
    job = jobs_for(spec, "train")[5]
    again = make_example(catalog.load_object(job.object_name), np.random.default_rng(job.seed), spec)
    assert np.array_equal(train.unpack("inputs", 5), again.inputs)
    assert np.array_equal(train.unpack("targets", 5), again.targets)
    np.testing.assert_allclose(train.frame(5).X_WG(), again.frame.X_WG())
    assert train.object_names[5] == job.object_name
    # Interrupted build: a shard lost (or truncated) is rebuilt; the others are kept.
    shard0 = out / "train" / "shard-00000.npz"
    shard1 = out / "train" / "shard-00001.npz"
    shard0.unlink()
    shard1.write_bytes(b"truncated")
    kept = (out / "train" / "shard-00002.npz").stat().st_mtime_ns
    build_dataset(out, spec, workers=1, progress=False)
    assert np.array_equal(load_split(out, "train").inputs, train.inputs)
    assert (out / "train" / "shard-00002.npz").stat().st_mtime_ns == kept
    with pytest.raises(DatasetError, match=r"other settings .*: .*seed.* differ"):
        build_dataset(out, DatasetSpec(seed=5), workers=1, progress=False)
    assert json.loads((out / "dataset.json").read_text())["complete"]


def test_load_split_errors(tmp_path):
    with pytest.raises(DatasetError, match="no dataset.json"):
        load_split(tmp_path, "train")


def test_partial_view_matches_station_camera(default_scenario):
    """The fast ray-cast view agrees with Drake's VTK depth camera to a few mm."""
    from scipy.spatial import cKDTree

    from usn_drake.station.builder import build_station

    from conftest import DEFAULT_SCENARIO, fixed_context

    station = build_station(default_scenario, DEFAULT_SCENARIO)
    cloud = station.diagram.GetOutputPort("object_cloud").Eval(fixed_context(station)).xyzs().T
    cam = default_scenario.cameras["camera_left"]
    K = CameraIntrinsics.from_fov_y(cam.width, cam.height, cam.focal.y)
    view = render_partial_view(station.object_mesh_in_world(), station.X_WC["camera_left"].GetAsMatrix4(), K)
    view_pts = view.points_W[view.points_W[:, 2] > 0.004]  # the station drops the table margin
    d_station, _ = cKDTree(view_pts).query(cloud)
    d_view, _ = cKDTree(cloud).query(view_pts)
    assert np.median(d_station) < 0.002 and np.percentile(d_station, 95) < 0.004
    assert np.median(d_view) < 0.002 and np.percentile(d_view, 95) < 0.004
    assert abs(len(view_pts) - len(cloud)) < 0.05 * len(cloud)


def test_convex_pieces_are_simplified_without_growing():
    """The collision hulls keep at most 64 vertices (each is a contact polygon source in SAP), only
    shrink, and stay within 2 mm of the full hull on a real YCB object."""
    from scipy.spatial import ConvexHull

    from usn_drake.data.object_model import simplify_hull
    from usn_drake.data.ycb import load_ycb

    hull = load_ycb("006_mustard_bottle").convex_hull
    small = simplify_hull(hull, 64)
    assert len(small.vertices) <= 64 < len(hull.vertices)
    # Every kept vertex is a vertex of the full hull: the piece cannot grow.
    d = np.min(np.linalg.norm(small.vertices[:, None] - hull.vertices[None], axis=2), axis=1)
    assert d.max() < 1e-12
    planes = ConvexHull(small.vertices).equations
    outside = (hull.vertices @ planes[:, :3].T + planes[:, 3]).max(axis=1)
    assert outside.max() < 0.002
    box = trimesh.creation.box([0.1, 0.2, 0.3])
    assert simplify_hull(box, 64) is box          # small hulls are kept as they are


# --- issue 11: families of thin, long, angular and hollow shapes; randomised training views ---

HOLLOW = ("mug", "bowl", "tube", "cup", "open_box", "mug_round")


def test_families_cover_thin_long_angular_and_hollow_shapes():
    for family in ("plate", "flat_box", "tube", "stick", "wedge", "l_profile", "t_profile", "cup", "open_box",
                   "mug_round", "union_blob", "shampoo"):
        assert family in procedural.FAMILIES
    assert set(procedural.HOLDOUT_FAMILIES) == {"spray_bottle", "bracket", "t_profile", "shampoo"}
    # Thin: a plate's smallest side is at most 2 cm; long: a stick is at least 5x longer than thick.
    for seed in range(5):
        assert procedural.make_procedural("plate", seed).bounding_box_oriented.primitive.extents.min() <= 0.02 + 1e-6
        stick = procedural.make_procedural("stick", seed)
        ext = np.sort(stick.bounding_box_oriented.primitive.extents)
        assert ext[2] >= 5 * ext[0]


@pytest.mark.parametrize("family", HOLLOW)
def test_hollow_families_have_real_walls_and_an_opening(family):
    """A hollow shape fills well under its convex hull, and its cavity is open: a point
    in the middle of the hull (the cavity of a cup, the bore of a tube) is outside the solid."""
    for seed in (0, 7):
        mesh = procedural.make_procedural(family, seed)
        assert mesh.volume < 0.6 * mesh.convex_hull.volume
        if family != "bowl":  # a shallow bowl's hull centre can sit in its floor
            centre = mesh.convex_hull.center_mass
            assert not mesh.contains([centre])[0]


def test_new_families_did_not_change_older_ones():
    """A family's random stream is keyed by its place in FAMILIES: appending families keeps
    every older shape (here the holdout-only spray bottle, drawn from a fixed-size range)."""
    mesh = procedural.make_procedural("spray_bottle", 3)
    rng = np.random.default_rng([3, 11])  # spray_bottle is family 11
    assert list(procedural.FAMILIES).index("spray_bottle") == 11
    _r, h = rng.uniform(0.03, 0.045), rng.uniform(0.14, 0.2)  # r drawn first, as the family does
    assert mesh.bounds[1][2] == pytest.approx(h + 0.012 + 0.0175, abs=1e-7)  # manifold3d rounds to ~1e-8 m


def test_view_augmentation_draws_every_camera_effect():
    from usn_drake.data.views import ViewAugmentation, sample_viewpoint

    aug = ViewAugmentation()
    rng = np.random.default_rng(0)
    noises = [aug.noise(rng) for _ in range(200)]
    sig = np.array([n.sigma_a for n in noises])
    assert sig.min() < 0.8 * DepthNoise().sigma_a and sig.max() > 2.5 * DepthNoise().sigma_a
    assert max(n.dropout for n in noises) > 0.1 and min(n.dropout for n in noises) < 0.02
    scales = np.array([aug.object_scale(rng) for _ in range(200)])
    assert scales.min() < 0.8 and scales.max() > 1.25 and np.ptp(scales[:, 0] / scales[:, 1]) > 0.2
    target = np.zeros(3)
    poses = [aug.viewpoint(rng, target) for _ in range(200)]
    dist = np.array([np.linalg.norm(X[:3, 3]) for X in poses])
    assert dist.min() < 0.5 and dist.max() > 0.8
    elev = np.rad2deg(np.arcsin([X[2, 3] / np.linalg.norm(X[:3, 3]) for X in poses]))
    assert elev.min() < 10 and elev.max() > 60
    # Roll: the plain camera's x axis is horizontal; the augmented one's is tilted.
    assert max(abs(X[2, 0]) for X in poses) > 0.15
    assert max(abs(sample_viewpoint(rng, target)[2, 0]) for _ in range(50)) < 1e-9


@pytest.mark.parametrize("band", [False, True])
def test_occlusion_hides_a_contiguous_part_of_the_view(band):
    from usn_drake.data.views import occlude_view

    mesh = trimesh.creation.box(extents=[0.06, 0.12, 0.12])
    centre = mesh.bounds.mean(axis=0)
    view = render_partial_view(mesh, look_at(centre + [0.6, 0.0, 0.0], centre))
    # Draw until the wanted kind (edge or band) comes up; the first uniform decides it.
    for seed in range(50):
        rng = np.random.default_rng(seed)
        rng.uniform(0, 2 * np.pi)
        if (rng.random() >= 0.5) == band:
            break
    hidden = occlude_view(view, np.random.default_rng(seed), 0.3)
    assert len(hidden.points_W) == pytest.approx(0.7 * len(view.points_W), rel=0.02)
    kept = {tuple(p) for p in hidden.pixels}
    lost = np.array([p for p in view.pixels if tuple(p) not in kept])
    # The hidden pixels form one region separated by straight lines: a linear classifier
    # on the projection direction splits them exactly (edge: one threshold; band: two).
    angle = np.random.default_rng(seed).uniform(0, 2 * np.pi)
    d = np.array([np.cos(angle), np.sin(angle)])
    s_lost, s_kept = lost @ d, hidden.pixels @ d
    inside = (s_kept >= s_lost.min()) & (s_kept <= s_lost.max())
    assert not inside.any()
    if band:
        assert (s_kept < s_lost.min()).any() or (s_kept > s_lost.max()).any()


def test_augmented_dataset_randomises_training_views_only(tmp_path):
    """``augment`` changes the train split (scaled objects, other cameras) and leaves the
    holdout splits, which keep the station's camera model, exactly as they were."""
    kw = dict(procedural_per_family=1, procedural_holdout_per_family=1, use_ycb=False, views_train=1,
              views_holdout_view=1, views_holdout_model=1, shard_size=64)
    plain = build_dataset(tmp_path / "plain", DatasetSpec(**kw), workers=1, progress=False)
    build_dataset(tmp_path / "aug", DatasetSpec(**kw, augment=True), workers=1, progress=False)
    assert plain["complete"]
    for split in ("holdout_view", "holdout_model"):
        a, b = load_split(tmp_path / "plain", split), load_split(tmp_path / "aug", split)
        assert np.array_equal(a.inputs, b.inputs) and np.array_equal(a.X_WC, b.X_WC)
    a, b = load_split(tmp_path / "plain", "train"), load_split(tmp_path / "aug", "train")
    assert len(a) == len(b)
    assert not np.array_equal(a.X_WC, b.X_WC)
    # The targets are the rescaled object: its solid volume in the grid changes with the scale.
    vol = lambda d: np.array([d.unpack("targets", i).sum() * d.frame(i).voxel_size ** 3 for i in range(len(d))])
    ratio = vol(b) / vol(a)
    assert np.ptp(ratio) > 0.2


def test_augment_fraction_randomises_that_share_of_the_training_views(tmp_path):
    """With ``augment_fraction`` each training view is either the fully augmented one or the plain
    one, example for example (the view's rendering stream is untouched), in about that share; the
    holdout splits are never randomised, and 1 is the dataset ``augment`` always made."""
    from usn_drake.data.dataset import is_augmented

    kw = dict(procedural_per_family=1, procedural_holdout_per_family=0, use_ycb=False, views_train=3,
              views_holdout_view=0, views_holdout_model=0, shard_size=64)
    for name, extra in (("plain", {}), ("all", dict(augment=True)), ("half", dict(augment=True, augment_fraction=0.5))):
        build_dataset(tmp_path / name, DatasetSpec(**kw, **extra), workers=1, progress=False, splits=("train",))
    plain, every, half = (load_split(tmp_path / n, "train") for n in ("plain", "all", "half"))
    spec = DatasetSpec(**kw, augment=True, augment_fraction=0.5)
    chosen = np.array([is_augmented(spec, job) for job in jobs_for(spec, "train")])
    assert 0 < chosen.sum() < len(chosen)
    for i, augmented in enumerate(chosen):
        like = every if augmented else plain
        assert np.array_equal(half.X_WC[i], like.X_WC[i]) and np.array_equal(half.inputs[i], like.inputs[i])
    many = [is_augmented(DatasetSpec(augment=True, augment_fraction=0.3), job)
            for job in jobs_for(DatasetSpec(augment=True, augment_fraction=0.3), "train")]
    assert abs(np.mean(many) - 0.3) < 0.03
    held = DatasetSpec(augment=True, augment_fraction=0.5, procedural_holdout_per_family=1)
    assert not any(is_augmented(held, job) for job in jobs_for(held, "holdout_model"))
    with pytest.raises(DatasetError, match="augment_fraction"):
        DatasetSpec(augment=True, augment_fraction=1.5)


@pytest.mark.parametrize("effect, expected", [("occlusion", 0.7), ("dropout", 0.5)])
def test_make_example_applies_the_augmentation_to_the_view(effect, expected):
    """A neutral augmentation (the plain camera band, no scale, no roll) with one effect on:
    hiding 30 % of the view, or losing half the pixels, leaves that share of the points."""
    from usn_drake.data.views import ViewAugmentation

    neutral = dict(noise_scale=(1.0, 1.0), dropout=(0.0, 0.0), grazing_cos=(0.15, 0.15), occlusion_probability=0.0,
                   distance=(0.6, 0.6), elevation_deg=(30.0, 30.0), target_jitter=0.0, roll_deg=0.0,
                   scale=(1.0, 1.0), anisotropy=0.0)
    on = {"occlusion": dict(occlusion_probability=1.0, occlusion_fraction=(0.3, 0.3)),
          "dropout": dict(dropout=(0.5, 0.5))}[effect]
    mesh = catalog.load_object("proc_box_0")
    spec = DatasetSpec()
    counts = {}
    for name, aug in (("plain", ViewAugmentation(**neutral)), ("on", ViewAugmentation(**{**neutral, **on}))):
        counts[name] = np.mean([len(make_example(mesh, np.random.default_rng(s), spec, augmentation=aug).points_W)
                                for s in range(6)])
    assert counts["on"] / counts["plain"] == pytest.approx(expected, abs=0.1)


def test_changing_stiffness_or_friction_reuses_the_convex_decomposition(tmp_path, monkeypatch):
    """The convex pieces depend only on the mesh and the decomposition settings: a model with
    another modulus or friction reuses them (CoACD takes tens of seconds an object) and gets the
    same collision meshes, with its own properties in its SDF."""
    import trimesh

    from usn_drake.data import object_model
    from usn_drake.data.object_model import ObjectModelOptions, build_object_model

    monkeypatch.setenv("USN_DRAKE_CACHE", str(tmp_path))
    # An L-shaped block: not convex, so it goes through CoACD.
    mesh = trimesh.boolean.union([trimesh.creation.box((0.08, 0.02, 0.02)),
                                  trimesh.creation.box((0.02, 0.02, 0.06)).apply_translation((0.03, 0, 0.02))],
                                 engine="manifold")
    soft = build_object_model("ell", mesh, ObjectModelOptions())

    def no_decomposition(*args, **kwargs):
        raise AssertionError("the decomposition ran again")

    monkeypatch.setattr(object_model, "convex_pieces", no_decomposition)
    stiff = build_object_model("ell", mesh, ObjectModelOptions(hydroelastic_modulus=2.0e7, friction=0.5))
    assert stiff.sdf_path != soft.sdf_path and len(stiff.collision_paths) == len(soft.collision_paths) > 1
    for a, b in zip(soft.collision_paths, stiff.collision_paths):
        np.testing.assert_allclose(trimesh.load_mesh(a).bounds, trimesh.load_mesh(b).bounds, atol=1e-9)
    assert "<drake:hydroelastic_modulus>2e+07<" in stiff.sdf_path.read_text()
    with pytest.raises(AssertionError, match="ran again"):   # other decomposition settings do re-run it
        build_object_model("ell", mesh, ObjectModelOptions(max_convex_pieces=4))


def _own_meshes(folder):
    """Three closed meshes in metres, as a user would export them: two to train on, one held out."""
    (folder / "mine").mkdir(parents=True)
    (folder / "held").mkdir()
    trimesh.creation.box((0.06, 0.04, 0.12)).export(folder / "mine" / "block.obj")
    trimesh.creation.cylinder(0.03, 0.10).export(folder / "mine" / "can.stl")
    trimesh.creation.icosphere(radius=0.04).export(folder / "held" / "ball.ply")
    (folder / "mine" / "notes.txt").write_text("not a mesh")


def test_own_meshes_make_a_dataset_split_by_object(tmp_path):
    """``--meshes`` objects are trained on and seen again from new views; ``--meshes-holdout``
    ones only in holdout_model. Each example's target is the file's closed shape, re-centred on
    its footprint like the YCB objects."""
    from usn_drake.data.user_meshes import find_mesh_files

    _own_meshes(tmp_path)
    spec = DatasetSpec(procedural_per_family=0, procedural_holdout_per_family=0, use_ycb=False, views_train=2,
                       views_holdout_view=1, views_holdout_model=2,
                       meshes_train=find_mesh_files(str(tmp_path / "mine"), "--meshes"),
                       meshes_holdout=find_mesh_files(str(tmp_path / "held" / "ball.ply"), "--meshes-holdout"))
    build_dataset(tmp_path / "ds", spec, workers=1, progress=False)
    train, held = load_split(tmp_path / "ds", "train"), load_split(tmp_path / "ds", "holdout_model")
    block, can = (f"mesh:{(tmp_path / 'mine' / n).resolve()}" for n in ("block.obj", "can.stl"))
    assert train.object_names == [block, block, can, can]
    assert set(load_split(tmp_path / "ds", "holdout_view").object_names) == {block, can}
    assert held.object_names == [f"mesh:{(tmp_path / 'held' / 'ball.ply').resolve()}"] * 2
    mesh = catalog.load_object(block)
    np.testing.assert_allclose(mesh.bounds, [[-0.03, -0.02, 0.0], [0.03, 0.02, 0.12]], atol=1e-9)
    for data, volume in ((train, 0.06 * 0.04 * 0.12), (held, 4 / 3 * np.pi * 0.04 ** 3)):
        solid = data.unpack("targets", 0).sum() * data.frame(0).voxel_size ** 3
        assert abs(solid / volume - 1) < 0.15
    # The training log's own-mesh subset and evaluate's group know them apart from YCB objects.
    from usn_drake.app.completion_eval import object_family, object_group
    from usn_drake.completion.training import holdout_subsets

    assert set(holdout_subsets(held.object_names)) == {"holdout_own_meshes"}
    assert object_group(block) == object_family(block) == "own_mesh"
    assert object_group("025_mug") == "ycb"
    # --views-meshes weighs own meshes up in the train split only.
    heavy = DatasetSpec(**{**spec.__dict__, "views_meshes": 5, "procedural_per_family": 1})
    counts = {n: sum(j.object_name == n for j in jobs_for(heavy, "train")) for n in heavy.models("train")}
    assert counts[block] == counts[can] == 5
    assert {c for n, c in counts.items() if n.startswith("proc_")} == {2}
    assert len(jobs_for(heavy, "holdout_view")) == len(heavy.models("holdout_view")) * 1
    # --views-ycb does the same for the YCB training objects (and never for the holdout ones).
    real = DatasetSpec(**{**spec.__dict__, "use_ycb": True, "views_ycb": 4, "procedural_per_family": 1})
    counts = {n: sum(j.object_name == n for j in jobs_for(real, "train")) for n in real.models("train")}
    ycb_train = set(catalog.ycb_training())
    assert ycb_train <= set(counts) and {counts[n] for n in ycb_train} == {4}
    assert {c for n, c in counts.items() if n not in ycb_train} == {2}
    held_counts = {j.object_name for j in jobs_for(real, "holdout_model")} & ycb_train
    assert not held_counts and len(jobs_for(real, "holdout_view")) == len(real.models("holdout_view"))


def test_own_meshes_are_checked_before_any_example_and_on_resume(tmp_path):
    from usn_drake.data.user_meshes import find_mesh_files

    _own_meshes(tmp_path)
    mm = tmp_path / "mine_mm" / "block_mm.obj"
    mm.parent.mkdir()
    trimesh.creation.box((60, 40, 120)).export(mm)
    good = str((tmp_path / "mine" / "block.obj").resolve())
    with pytest.raises(DatasetError, match=r"block_mm\.obj: the mesh spans 120 m.*millimetres"):
        build_dataset(tmp_path / "bad", DatasetSpec(procedural_per_family=0, procedural_holdout_per_family=0,
                                                    use_ycb=False, views_train=1, shard_size=1,
                                                    meshes_train=(good, str(mm))), workers=1, progress=False)
    assert not (tmp_path / "bad").exists()     # not even the good mesh's shard or a manifest
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "block.txt").write_text("not a mesh")
    with pytest.raises(DatasetError, match=r"--meshes .*docs: no mesh files in this folder"):
        find_mesh_files(str(tmp_path / "mine_mm") + "," + str(tmp_path / "docs"), "--meshes")
    with pytest.raises(DatasetError, match="--meshes .*no such file"):
        find_mesh_files(str(tmp_path / "nowhere"), "--meshes")
    with pytest.raises(DatasetError, match="both a training mesh and a holdout mesh"):
        DatasetSpec(meshes_train=(str(mm),), meshes_holdout=(str(mm),))
    # A file edited between two runs of one build would put two shapes under one name.
    spec = DatasetSpec(procedural_per_family=0, procedural_holdout_per_family=0, use_ycb=False, views_train=1,
                       views_holdout_view=0, views_holdout_model=1,
                       meshes_train=find_mesh_files(str(tmp_path / "mine"), "--meshes"))
    build_dataset(tmp_path / "ds", spec, workers=1, progress=False)
    build_dataset(tmp_path / "ds", spec, workers=1, progress=False)       # unchanged: resumes
    trimesh.creation.box((0.05, 0.05, 0.05)).export(tmp_path / "mine" / "block.obj")
    with pytest.raises(DatasetError, match=r"block\.obj: changed since"):
        build_dataset(tmp_path / "ds", spec, workers=1, progress=False)
    from usn_drake.app.completion_eval import dataset_spec

    with pytest.raises(DatasetError, match=r"block\.obj: changed since"):
        dataset_spec(tmp_path / "ds")        # evaluate and E1 re-render views from the file
    (tmp_path / "mine" / "block.obj").unlink()
    with pytest.raises(DatasetError, match=r"block\.obj: a mesh of .* not found"):
        dataset_spec(tmp_path / "ds")
    # A copy of a training mesh among the holdout ones is the same object under another name.
    copy = tmp_path / "held" / "can_again.stl"
    copy.write_bytes((tmp_path / "mine" / "can.stl").read_bytes())
    with pytest.raises(DatasetError, match=r"can_again\.stl: the same file as the training mesh .*can\.stl"):
        build_dataset(tmp_path / "leak", DatasetSpec(procedural_per_family=0, procedural_holdout_per_family=0,
                                                     use_ycb=False, meshes_train=(str(tmp_path / "mine" / "can.stl"),),
                                                     meshes_holdout=(str(copy),)), workers=1, progress=False)
    with pytest.raises(DatasetError, match="spec.meshes_train: expected a list"):
        DatasetSpec(meshes_train=str(copy))


def test_mesh_files_by_link_with_commas_and_beside_hidden_files(tmp_path):
    """A link named .obj to a file stored under a hash name keeps its type; a folder whose
    name has a comma is one path; macOS's ._ files are skipped."""
    from usn_drake.data.user_meshes import find_mesh_files, load_mesh_object, mesh_object_name

    store, folder = tmp_path / "store", tmp_path / "scans, 2026"
    store.mkdir()
    folder.mkdir()
    trimesh.creation.box((0.05, 0.05, 0.08)).export(store / "blob.obj")
    (store / "blob.obj").rename(store / "3f9a0c")
    (folder / "box.obj").symlink_to(store / "3f9a0c")
    (folder / "._box.obj").write_bytes(b"\x00\x05\x16\x07 resource fork")
    [path] = find_mesh_files(str(folder), "--meshes")
    assert path == str(folder / "box.obj") and mesh_object_name(path) == f"mesh:{folder / 'box.obj'}"
    assert load_mesh_object(path).extents == pytest.approx([0.05, 0.05, 0.08])


def test_a_dataset_made_before_own_meshes_still_resumes(tmp_path):
    """dataset.json files written before the spec had mesh lists resume, as the same spec."""
    spec = DatasetSpec(procedural_per_family=1, procedural_holdout_per_family=0, use_ycb=False, views_train=1,
                       views_holdout_view=0, views_holdout_model=0, shard_size=64)
    build_dataset(tmp_path / "ds", spec, workers=1, progress=False)
    path = tmp_path / "ds" / "dataset.json"
    manifest = json.loads(path.read_text())
    for key in ("meshes_train", "meshes_holdout"):
        del manifest["spec"][key]
    path.write_text(json.dumps(manifest))
    build_dataset(tmp_path / "ds", spec, workers=1, progress=False)
    with pytest.raises(DatasetError, match="other settings"):
        build_dataset(tmp_path / "ds", DatasetSpec(procedural_per_family=2, procedural_holdout_per_family=0,
                                                   use_ycb=False, views_train=1, views_holdout_view=0,
                                                   views_holdout_model=0, shard_size=64), workers=1, progress=False)


def test_building_other_splits_later_keeps_the_ones_built_before(tmp_path):
    """``--splits holdout_model`` into a dataset that has a train split adds the holdout split
    and leaves train listed and loadable (it used to drop it from dataset.json)."""
    spec = DatasetSpec(procedural_per_family=1, procedural_holdout_per_family=1, use_ycb=False, views_train=1,
                       views_holdout_view=1, views_holdout_model=1, shard_size=64)
    build_dataset(tmp_path / "ds", spec, splits=("train",), workers=1, progress=False)
    train = load_split(tmp_path / "ds", "train")
    # An interrupted run of train and holdout_model, then holdout_model alone: train stays.
    from usn_drake.data import dataset as dataset_module

    def interrupted(task):
        raise KeyboardInterrupt

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(dataset_module, "_build_shard", interrupted)
        with pytest.raises(KeyboardInterrupt):
            build_dataset(tmp_path / "ds", spec, splits=("train", "holdout_model"), workers=1, progress=False)
    manifest = build_dataset(tmp_path / "ds", spec, splits=("holdout_model",), workers=1, progress=False)
    assert list(manifest["splits"]) == ["train", "holdout_model"]
    assert np.array_equal(load_split(tmp_path / "ds", "train").inputs, train.inputs)
    assert len(load_split(tmp_path / "ds", "holdout_model")) == len(jobs_for(spec, "holdout_model"))
