"""Shape-completion metrics: Jaccard of grids and meshes, the visible-hull baseline,
and how well the samples' spread flags the mean's errors.

These are the numbers of the model card and of the paper's Jaccard experiment
(other experiments import them): keep the names and signatures stable.

- ``grid_jaccard``: the 40^3 grid metric, in the completion's own frame.
- ``completion_mesh``: the paper's mesh of a completion, with the observed
  points merged in and trusted (``usn_drake.geometry.meshing.grid_to_mesh``).
- ``mesh_jaccard``: Jaccard of two watertight meshes, voxelized together in one
  world-aligned box (the paper's mesh-level number; 40^3 as in the paper).
- ``visible_hull_mesh``: the trivial baseline, the convex hull of what the
  camera saw. A completion worth having scores at least as well.
- ``variance_error_auroc``: the probability that a voxel the mean gets wrong has
  a larger sample variance than one it gets right (ties count one half): 1.0
  when the spread flags every error, 0.5 when it is no better than chance.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy import ndimage, stats
from scipy.spatial import ConvexHull, QhullError

from usn_drake.geometry.grids import GridFrame
from usn_drake.geometry.jaccard import jaccard_grids, jaccard_meshes
from usn_drake.geometry.meshing import grid_to_mesh


def grid_jaccard(prediction: np.ndarray, target: np.ndarray, threshold: float = 0.5) -> float:
    """|A ∩ B| / |A ∪ B| of two grids of one frame.

    prediction : (n, n, n) float probabilities (thresholded at ``threshold``) or bool
    target : (n, n, n) bool (or probabilities)
    Two empty grids give 1.0."""
    return float(jaccard_grids(prediction, target, threshold))


def completion_mesh(probabilities: np.ndarray, frame: GridFrame,
                    observed_points_W: np.ndarray | None = None) -> trimesh.Trimesh:
    """The surface of a completed grid in the world, with the observed points merged in.

    probabilities : (n, n, n) float, the mean of the samples (or one sample)
    observed_points_W : (m, 3) float, the partial view; the upsampled cells holding them count as occupied
    The paper's post-processing: upsampled, marching cubes at 0.5, Taubin smoothing.
    An empty Trimesh when nothing is occupied."""
    return grid_to_mesh(probabilities, frame, observed_points_W)


def mesh_jaccard(a: trimesh.Trimesh, b: trimesh.Trimesh, resolution: int = 40) -> float:
    """Jaccard of two watertight meshes' solid voxelizations in their common world-aligned
    box at ``resolution``^3 (the paper: 40^3; the authors' code: 80^3).

    An empty mesh against a non-empty one gives 0.0; two empty meshes 1.0."""
    return float(jaccard_meshes(a, b, resolution))


def visible_hull_mesh(points_W: np.ndarray) -> trimesh.Trimesh:
    """Convex hull of the visible points: the completion baseline.

    points_W : (m, 3) float. A cloud with no volume (fewer than four points, or all
    on one plane, as a box face seen square on) gives an empty Trimesh: the baseline
    then has zero volume and a Jaccard of 0 against any solid."""
    pts = np.asarray(points_W, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points_W: expected an (m, 3) array, got shape {pts.shape}")
    if len(pts) < 4:
        return trimesh.Trimesh()
    try:
        hull = ConvexHull(pts)
    except QhullError:
        return trimesh.Trimesh()
    if hull.volume <= 1e-12:
        return trimesh.Trimesh()
    mesh = trimesh.Trimesh(pts[hull.vertices], np.searchsorted(hull.vertices, hull.simplices))
    trimesh.repair.fix_normals(mesh)
    return mesh


def variance_error_auroc(variance: np.ndarray, wrong: np.ndarray, mask: np.ndarray | None = None) -> float:
    """AUROC of the per-voxel variance as a detector of the mean's wrong voxels.

    variance : (...) float, the samples' per-voxel variance
    wrong : (...) bool, same shape: voxels where the thresholded mean differs from the truth
    mask : optional (...) bool: score only these voxels (e.g. ``near_shape_mask``)
    Returns P(variance of a wrong voxel > variance of a right one) + 0.5 P(equal),
    the Mann-Whitney U statistic over (wrong count x right count); NaN when there is
    no wrong voxel or no right one (nothing to rank)."""
    variance = np.asarray(variance, dtype=float)
    wrong = np.asarray(wrong, dtype=bool)
    if variance.shape != wrong.shape:
        raise ValueError(f"variance and wrong differ in shape: {variance.shape} vs {wrong.shape}")
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != wrong.shape:
            raise ValueError(f"mask shape {mask.shape} differs from {wrong.shape}")
        variance, wrong = variance[mask], wrong[mask]
    variance, wrong = variance.ravel(), wrong.ravel()
    n_wrong = int(wrong.sum())
    n_right = wrong.size - n_wrong
    if n_wrong == 0 or n_right == 0:
        return float("nan")
    ranks = stats.rankdata(variance)  # average ranks: ties count one half
    u = ranks[wrong].sum() - n_wrong * (n_wrong + 1) / 2.0
    return float(u / (n_wrong * n_right))


def near_shape_mask(prediction: np.ndarray, target: np.ndarray, margin: int = 2, threshold: float = 0.5) -> np.ndarray:
    """Voxels within ``margin`` voxels of the predicted or the true shape.

    Far from both, every voxel is right and its variance zero, which makes an
    all-voxel AUROC look better than the spread is where it matters; this mask
    keeps the region where errors can happen."""
    pred = np.asarray(prediction)
    pred = pred if pred.dtype == bool else pred >= threshold
    union = pred | np.asarray(target, dtype=bool)
    return ndimage.binary_dilation(union, iterations=margin) if margin > 0 else union
