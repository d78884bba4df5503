"""Shape-completion metrics with known answers (usn_drake.geometry.shape_metrics)."""

import numpy as np
import pytest
import trimesh

from usn_drake.geometry.grids import varley_fit
from usn_drake.geometry.shape_metrics import (
    completion_mesh,
    grid_jaccard,
    mesh_jaccard,
    near_shape_mask,
    variance_error_auroc,
    visible_hull_mesh,
)


def test_grid_jaccard_known_answer():
    a = np.zeros((4, 4, 4), dtype=bool)
    b = np.zeros_like(a)
    a[:2] = True          # 32 voxels
    b[1:3] = True         # 32 voxels, 16 shared
    assert grid_jaccard(a, b) == pytest.approx(16 / 48)
    assert grid_jaccard(a.astype(float) * 0.7, b) == pytest.approx(16 / 48)   # 0.7 >= 0.5
    assert grid_jaccard(a.astype(float) * 0.4, b) == 0.0
    assert grid_jaccard(np.zeros_like(a), np.zeros_like(a)) == 1.0


def test_mesh_jaccard_of_overlapping_boxes():
    """Two 10 cm cubes offset by 5 cm along x share half their volume: J = 1/3. At 40^3
    over the common 15 cm box the voxel staircase moves it by about a voxel's share."""
    a = trimesh.creation.box([0.1, 0.1, 0.1])
    b = trimesh.creation.box([0.1, 0.1, 0.1])
    b.apply_translation([0.05, 0, 0])
    assert mesh_jaccard(a, b) == pytest.approx(1 / 3, abs=0.02)
    assert mesh_jaccard(a, a.copy()) == 1.0
    assert mesh_jaccard(a, trimesh.Trimesh()) == 0.0


def test_visible_hull_of_a_box_cloud_is_the_box():
    box = trimesh.creation.box([0.04, 0.06, 0.08])
    points = trimesh.sample.sample_surface(box, 3000, seed=0)[0]
    points = np.concatenate([points, box.vertices])
    hull = visible_hull_mesh(points)
    assert hull.is_watertight and hull.volume == pytest.approx(box.volume, rel=1e-9)
    assert mesh_jaccard(hull, box) == 1.0
    # No volume: one face of the box, seen square on, or too few points.
    face = points[np.isclose(points[:, 0], 0.02)]
    assert len(visible_hull_mesh(face).faces) == 0
    assert len(visible_hull_mesh(points[:3]).faces) == 0
    with pytest.raises(ValueError, match=r"\(m, 3\)"):
        visible_hull_mesh(np.zeros((5, 2)))


def test_completion_mesh_merges_the_observed_points():
    """An empty prediction still gives a mesh through every observed point's upsampled cell
    (its surface within the cell's half-diagonal of each point, not a whole voxel swollen)."""
    points = np.array([[0.0, 0.0, 0.5], [0.01, 0.0, 0.5], [0.0, 0.01, 0.52]])
    frame = varley_fit(points, np.eye(3))
    empty = np.zeros((40, 40, 40), dtype=np.float32)
    assert len(completion_mesh(empty, frame).faces) == 0
    mesh = completion_mesh(empty, frame, points)
    assert mesh.is_watertight
    _, gap, _ = trimesh.proximity.closest_point(mesh, points)
    assert gap.max() <= np.sqrt(3) * frame.voxel_size / 4


def test_auroc_known_answers():
    wrong = np.array([True, True, False, False, False])
    assert variance_error_auroc(np.array([0.9, 0.8, 0.1, 0.2, 0.3]), wrong) == 1.0   # errors rank first
    assert variance_error_auroc(np.array([0.0, 0.1, 0.5, 0.6, 0.7]), wrong) == 0.0   # errors rank last
    assert variance_error_auroc(np.zeros(5), wrong) == 0.5                           # all tied: chance
    # 2 wrong x 3 right = 6 pairs; wrong 0.5 beats 0.1 and 0.2, ties 0.5 (one half), loses to 0.9;
    # wrong 0.3 beats 0.1 and 0.2: (2 + 0.5 + 2) / 6.
    assert variance_error_auroc(np.array([0.5, 0.3, 0.1, 0.2, 0.5]),
                                wrong) == pytest.approx(4.5 / 6)
    assert np.isnan(variance_error_auroc(np.ones(3), np.zeros(3, dtype=bool)))
    # Agrees with scipy's Mann-Whitney U on random data.
    from scipy.stats import mannwhitneyu

    rng = np.random.default_rng(0)
    v, w = rng.random(500).round(2), rng.random(500) < 0.3
    u = mannwhitneyu(v[w], v[~w]).statistic
    assert variance_error_auroc(v, w) == pytest.approx(u / (w.sum() * (~w).sum()))
    # The mask scores only its voxels: here exactly the perfectly ranked ones.
    mask = np.array([True, False, True, False, False])
    assert variance_error_auroc(np.array([0.9, 0.0, 0.1, 0.95, 0.95]), wrong, mask) == 1.0
    with pytest.raises(ValueError, match="shape"):
        variance_error_auroc(np.zeros(4), wrong)


def test_near_shape_mask_is_the_dilated_union():
    pred = np.zeros((9, 9, 9))
    target = np.zeros((9, 9, 9), dtype=bool)
    pred[2, 2, 2] = 0.9
    target[6, 6, 6] = True
    mask = near_shape_mask(pred, target, margin=1)
    assert mask.sum() == 2 * 7          # two 6-connected crosses of 7 voxels
    assert mask[2, 2, 3] and mask[6, 5, 6] and not mask[4, 4, 4]
    assert near_shape_mask(pred, target, margin=0).sum() == 2
