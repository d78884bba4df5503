"""Jaccard similarity |A ∩ B| / |A ∪ B| of solid shapes, the paper's completion metric."""

from __future__ import annotations

import numpy as np
import trimesh

from usn_drake.geometry.grids import GridFrame, solid_voxelize


def jaccard_grids(a: np.ndarray, b: np.ndarray, threshold: float = 0.5) -> float:
    """Jaccard of two grids (booleans, or probabilities thresholded at ``threshold``).

    Two empty grids are identical: 1.0."""
    a = np.asarray(a)
    b = np.asarray(b)
    if a.shape != b.shape:
        raise ValueError(f"grid shapes differ: {a.shape} vs {b.shape}")
    a = a if a.dtype == bool else a >= threshold
    b = b if b.dtype == bool else b >= threshold
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union


def common_frame(meshes: list[trimesh.Trimesh], resolution: int) -> GridFrame:
    """World-aligned cubic grid covering every mesh, with a half-voxel margin."""
    lo = np.min([m.bounds[0] for m in meshes], axis=0)
    hi = np.max([m.bounds[1] for m in meshes], axis=0)
    extent = float(np.max(hi - lo))
    voxel = extent / (resolution - 1)
    centre = (lo + hi) / 2
    origin = centre - voxel * resolution / 2
    return GridFrame(origin_W=origin, R_WG=np.eye(3), voxel_size=voxel, size=resolution)


def jaccard_meshes(a: trimesh.Trimesh, b: trimesh.Trimesh, resolution: int = 40) -> float:
    """Jaccard of two watertight meshes' solid voxelizations over their common box.

    The paper reports 40^3; the authors' code used 80^3."""
    if len(a.faces) == 0 or len(b.faces) == 0:
        return 1.0 if len(a.faces) == len(b.faces) else 0.0
    frame = common_frame([a, b], resolution)
    return jaccard_grids(solid_voxelize(a, frame), solid_voxelize(b, frame))
