"""Voxel grids, Varley's fit, meshing and Jaccard (plain numpy/trimesh, no Drake)."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from usn_drake.geometry.grids import (
    CloudError,
    GridFrame,
    check_cloud,
    occupancy_from_points,
    solid_voxelize,
    varley_fit,
)
from usn_drake.geometry.jaccard import jaccard_grids, jaccard_meshes
from usn_drake.geometry.meshing import grid_to_mesh, upsample2_linear


def _rotation(seed=0):
    return Rotation.random(random_state=seed).as_matrix()


def test_grid_world_round_trip():
    frame = GridFrame(np.array([0.3, -0.2, 0.5]), _rotation(1), 0.004)
    pts = np.random.default_rng(0).normal(size=(100, 3))
    np.testing.assert_allclose(frame.to_world(frame.to_index(pts)), pts, atol=1e-12)
    np.testing.assert_allclose(GridFrame.from_array(frame.as_array()).X_WG(), frame.X_WG())
    centres = frame.voxel_centres_W()
    assert centres.shape == (40 ** 3, 3)
    np.testing.assert_allclose(frame.to_index(centres[:1]), [[0.5, 0.5, 0.5]], atol=1e-12)


def test_varley_fit_centres_box_on_voxel_20_20_18():
    R = _rotation(2)
    pts = np.random.default_rng(1).uniform(-0.05, 0.05, size=(500, 3)) * [1.0, 0.6, 0.3] + [0.5, 0.1, 0.2]
    frame = varley_fit(pts, R)
    p_C = pts @ R
    centre_C = (p_C.min(0) + p_C.max(0)) / 2
    assert np.array_equal(np.floor(frame.to_index((R @ centre_C)[None])[0]), [20, 20, 18])
    # The largest side spans 80 % of the grid.
    assert frame.voxel_size == pytest.approx(np.max(np.ptp(p_C, axis=0)) / 32)
    np.testing.assert_allclose(frame.R_WG, R)


MESH_JACCARD_MIN = 0.96    # a mean surface error of ~0.7 mm on a 5 cm sphere (3.1 mm voxels)
MESH_VOLUME_RTOL = 0.02    # a uniform 0.3 mm shrink or swell


def test_sphere_grid_mesh_jaccard():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    sphere.apply_translation([0.4, 0.1, 0.3])
    frame = varley_fit(sphere.vertices, _rotation(3))
    grid = solid_voxelize(sphere, frame)
    inside = np.linalg.norm(frame.voxel_centres_W() - [0.4, 0.1, 0.3], axis=1) < 0.05
    assert np.mean(grid.ravel() != inside) < 0.001
    mesh = grid_to_mesh(grid.astype(float), frame)
    assert mesh.is_watertight and mesh.volume > 0
    # A surface off by d everywhere costs the sphere about 3 d / r of its Jaccard and volume: half a
    # voxel (1.6 mm) would score 0.90. Measured 0.978 and 0.6 % of the volume.
    assert jaccard_meshes(mesh, sphere, 40) >= MESH_JACCARD_MIN
    assert jaccard_meshes(mesh, sphere, 80) >= MESH_JACCARD_MIN
    assert mesh.volume == pytest.approx(sphere.volume, rel=MESH_VOLUME_RTOL)  # Taubin keeps the volume


def test_observed_points_are_trusted():
    """A point the network left empty still gets surface, in the upsampled cell that holds it."""
    frame = GridFrame(np.zeros(3), np.eye(3), 0.01)
    pts = np.array([[0.2074, 0.2074, 0.2074]])
    mesh = grid_to_mesh(np.zeros((40, 40, 40)), frame, observed_points_W=pts, smooth_iterations=0)
    assert len(mesh.faces) > 0 and mesh.is_watertight
    cell = 0.005                                    # the fine cell: half a voxel
    assert np.all(mesh.bounds[0] >= np.floor(pts[0] / cell) * cell - 1e-9)
    assert np.all(mesh.bounds[1] <= np.ceil(pts[0] / cell) * cell + 1e-9)
    assert len(grid_to_mesh(np.zeros((40, 40, 40)), frame).faces) == 0  # nothing occupied: empty mesh


def test_observed_points_keep_a_missed_part_and_do_not_swell_a_seen_one():
    """The visible half of a sphere merged into a grid: where the grid already has the sphere the
    mesh stays as good as unmerged (merging coarse voxels swelled it by up to a voxel), and where
    the grid misses it the points alone bring its surface back."""
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    sphere.apply_translation([0.4, 0.1, 0.3])
    frame = varley_fit(sphere.vertices, _rotation(3))
    grid = solid_voxelize(sphere, frame).astype(np.float32)
    points, _ = trimesh.sample.sample_surface_even(sphere, 4000, seed=0)
    visible = points[points[:, 2] > 0.3]
    unmerged = jaccard_meshes(grid_to_mesh(grid, frame), sphere)
    merged = jaccard_meshes(grid_to_mesh(grid, frame, observed_points_W=visible), sphere)
    assert merged >= unmerged - 0.005       # measured 0.978 and 0.978; merging coarse voxels gave 0.938
    # The grid without the sphere's upper half: the points alone give a surface within a fine
    # cell's diagonal of every one of them.
    upper = (frame.voxel_centres_W()[:, 2] > 0.3).reshape(grid.shape)
    mesh = grid_to_mesh(np.where(upper, 0.0, grid), frame, observed_points_W=visible[::8])
    _, gap, _ = trimesh.proximity.closest_point(mesh, visible[::8])
    assert gap.max() <= np.sqrt(3) * frame.voxel_size / 2


def test_upsample_matches_scipy_zoom():
    from scipy import ndimage

    a = np.random.default_rng(0).random((6, 7, 8)).astype(np.float32)
    expected = ndimage.zoom(a, 2, order=1, grid_mode=True, mode="nearest")
    np.testing.assert_allclose(upsample2_linear(a), expected, atol=1e-6)


def test_grid_jaccard():
    a = np.zeros((4, 4, 4), bool)
    b = np.zeros((4, 4, 4), bool)
    a[:2] = True
    b[1:3] = True
    assert jaccard_grids(a, b) == pytest.approx(16 / 48)
    assert jaccard_grids(a, a) == 1.0
    assert jaccard_grids(np.zeros((2, 2, 2)), np.zeros((2, 2, 2))) == 1.0
    with pytest.raises(ValueError, match="shapes differ"):
        jaccard_grids(a, np.zeros((3, 3, 3)))


def test_jaccard_of_shifted_boxes():
    a = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    b = a.copy()
    b.apply_translation([0.05, 0, 0])
    # 80 voxels over the 15 cm the two boxes span (1.9 mm): a one-voxel error in the 5 cm overlap
    # moves the Jaccard by ~0.017; measured 0.329.
    assert jaccard_meshes(a, b, 80) == pytest.approx(1 / 3, abs=0.01)


@pytest.mark.parametrize("bad,match", [
    (np.zeros((0, 3)), "no finite points"),
    (np.full((5, 3), np.nan), "no finite points"),
    (np.zeros((4, 2)), "Nx3"),
])
def test_bad_clouds_get_clear_errors(bad, match):
    with pytest.raises(CloudError, match=match):
        varley_fit(bad, np.eye(3))


def test_cloud_edge_cases_are_defined():
    # NaN rows are dropped, not propagated.
    pts = np.array([[0.0, 0.0, 0.5], [np.nan, 0, 0], [0.01, 0.02, 0.52]])
    assert len(check_cloud(pts)) == 2
    # A single point: a 1 cm box, the point in voxel (20, 20, 18).
    frame = varley_fit(np.array([[0.1, 0.2, 0.6]]), np.eye(3))
    assert frame.voxel_size == pytest.approx(0.01 / 32)
    assert np.array_equal(np.floor(frame.to_index([[0.1, 0.2, 0.6]])[0]), [20, 20, 18])
    # Points outside a given grid are counted, not silently wrapped.
    small = GridFrame(np.zeros(3), np.eye(3), 0.001)
    grid, outside = occupancy_from_points(np.array([[0.0105, 0.0105, 0.0105], [1.0, 1.0, 1.0]]), small)
    assert grid.sum() == 1 and grid[10, 10, 10] and outside == 1


def test_grid_values_exactly_at_the_level_still_give_a_closed_mesh():
    """Probabilities on a 0.05 lattice around 0.5 (thousands of voxels exactly at the level, as an
    untrained network's mean can give): the mesh is still watertight, with and without upsampling."""
    from usn_drake.geometry.grids import GridFrame
    from usn_drake.geometry.meshing import grid_to_mesh

    rng = np.random.default_rng(0)
    frame = GridFrame(np.zeros(3), np.eye(3), 0.005, 20)
    grid = (np.round(rng.uniform(0.4, 0.6, (20, 20, 20)) / 0.05) * 0.05).astype(np.float32)
    assert (grid == np.float32(0.5)).sum() > 1000
    for upsample in (1, 2):
        assert grid_to_mesh(grid, frame, upsample=upsample).is_watertight
