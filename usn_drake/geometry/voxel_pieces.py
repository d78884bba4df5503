"""Convex pieces of an occupancy grid, fast enough for every sampled shape of a trial.

A physics engine needs a non-convex shape as convex pieces. CoACD takes seconds
a shape (``data.object_model``); a sampled shape only lives for one grasp
ranking, so its occupied voxels are split into compact clusters (k-means on
their centres) and each cluster becomes the convex hull of its voxels' corners.
The pieces cover every occupied voxel; a concavity narrower than a cluster is
filled in.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.cluster.vq import kmeans2

from usn_drake.geometry.grids import GridFrame

OCCUPIED = 0.5          # probability above which a voxel is the object's
VOXELS_PER_PIECE = 40   # fewer occupied voxels than this per cluster: fewer pieces


def occupied_voxels(probabilities: np.ndarray, frame: GridFrame, threshold: float = OCCUPIED) -> np.ndarray:
    """(M, 3) index coordinates of the occupied voxels' lower corners."""
    grid = np.asarray(probabilities, float).reshape((frame.size,) * 3)
    return np.argwhere(grid > threshold).astype(float)


def grid_convex_pieces(probabilities: np.ndarray, frame: GridFrame, max_pieces: int = 8, seed: int = 0,
                       threshold: float = OCCUPIED) -> list[trimesh.Trimesh]:
    """Convex pieces (world frame) covering the grid's occupied voxels; [] when none is occupied."""
    corners = occupied_voxels(probabilities, frame, threshold)
    if len(corners) == 0:
        return []
    k = int(np.clip(len(corners) // VOXELS_PER_PIECE, 1, max_pieces))
    if k == 1:
        labels = np.zeros(len(corners), int)
    else:
        _, labels = kmeans2(corners + 0.5, k, minit="++", seed=np.random.default_rng(seed))
    cube = np.array([[i, j, m] for i in (0, 1) for j in (0, 1) for m in (0, 1)], float)
    pieces = []
    for label in np.unique(labels):
        cells = corners[labels == label]
        points = (cells[:, None, :] + cube[None]).reshape(-1, 3)
        hull = trimesh.convex.convex_hull(frame.to_world(np.unique(points, axis=0)))
        if hull.volume > 0:
            pieces.append(hull)
    return pieces


def occupied_volume(probabilities: np.ndarray, frame: GridFrame, threshold: float = OCCUPIED) -> float:
    """m^3 of the grid's occupied voxels (an estimated shape's volume, for its estimated mass)."""
    return float(len(occupied_voxels(probabilities, frame, threshold)) * frame.voxel_size ** 3)
