"""Camera-aligned voxel grids and their frames (Varley et al.'s fit).

A grid of N^3 voxels travels with a ``GridFrame``: the pose of the grid in
the world (axes = the camera's axes), and the voxel size. Index coordinates
``g`` put voxel (i, j, k) over [i, i+1) x [j, j+1) x [k, k+1); a world point is
``p_W = origin_W + R_WG @ (g * voxel_size)``. Results therefore go back to the
world exactly, whatever the camera pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from usn_drake.errors import CloudError  # noqa: F401 (re-exported)

GRID_SIZE = 40
# Varley's fit: the partial cloud's largest side spans 80 % of the grid, and
# its box centre sits in voxel (20, 20, 18): 18 along the camera's z leaves room
# behind the visible surface for the unseen back of the object.
FILL_FRACTION = 0.8
CENTRE_VOXEL = (20, 20, 18)


@dataclass(frozen=True)
class GridFrame:
    origin_W: np.ndarray   # world position of the grid corner (index coordinates 0, 0, 0)
    R_WG: np.ndarray       # 3x3: grid axes in the world (the camera's axes)
    voxel_size: float      # metres
    size: int = GRID_SIZE

    def to_index(self, points_W: np.ndarray) -> np.ndarray:
        """World points -> continuous index coordinates."""
        return (np.asarray(points_W, dtype=float) - self.origin_W) @ self.R_WG / self.voxel_size

    def to_world(self, index_coords: np.ndarray) -> np.ndarray:
        """Continuous index coordinates -> world points."""
        return self.origin_W + (np.asarray(index_coords, dtype=float) * self.voxel_size) @ self.R_WG.T

    def voxel_centres_W(self) -> np.ndarray:
        """World positions of all voxel centres, shape (size^3, 3), C order (i, j, k)."""
        r = np.arange(self.size) + 0.5
        g = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
        return self.to_world(g)

    def X_WG(self) -> np.ndarray:
        """4x4 pose of the grid (scaled index coordinates, metres) in the world."""
        X = np.eye(4)
        X[:3, :3] = self.R_WG
        X[:3, 3] = self.origin_W
        return X

    def as_array(self) -> np.ndarray:
        """Flat float64 record (origin 3, rotation 9, voxel size 1, size 1) for shards."""
        return np.concatenate([self.origin_W, self.R_WG.reshape(-1), [self.voxel_size, self.size]])

    @staticmethod
    def from_array(a: np.ndarray) -> "GridFrame":
        a = np.asarray(a, dtype=float)
        return GridFrame(a[:3].copy(), a[3:12].reshape(3, 3).copy(), float(a[12]), int(a[13]))


def check_cloud(points: np.ndarray, name: str = "cloud") -> np.ndarray:
    """An Nx3 float array with at least one finite point; NaN/inf rows are dropped."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise CloudError(f"{name}: expected an Nx3 array of points, got shape {pts.shape}")
    finite = np.all(np.isfinite(pts), axis=1)
    pts = pts[finite]
    if len(pts) == 0:
        raise CloudError(f"{name}: no finite points (got {len(finite)} rows)")
    return pts


def varley_fit(points_W: np.ndarray, R_WC: np.ndarray, size: int = GRID_SIZE,
               min_extent: float = 0.01) -> GridFrame:
    """The grid frame that fits a partial cloud seen by a camera with axes ``R_WC``.

    The voxel size is the largest side of the cloud's camera-aligned box over
    ``0.8 * size``; the box centre lands in voxel (20, 20, 18) (scaled with the
    grid size). A cloud smaller than ``min_extent`` (a single point, say) is
    given a box of that size, so the grid stays well defined.
    """
    pts = check_cloud(points_W)
    R_WC = np.asarray(R_WC, dtype=float)
    p_C = pts @ R_WC  # camera-frame coordinates (up to the camera position, irrelevant here)
    lo, hi = p_C.min(axis=0), p_C.max(axis=0)
    extent = max(float(np.max(hi - lo)), min_extent)
    voxel = extent / (FILL_FRACTION * size)
    centre_C = (lo + hi) / 2
    centre_index = (np.array(CENTRE_VOXEL, dtype=float) * size / GRID_SIZE) + 0.5
    origin_C = centre_C - centre_index * voxel
    return GridFrame(origin_W=R_WC @ origin_C, R_WG=R_WC.copy(), voxel_size=voxel, size=size)


def occupancy_from_points(points_W: np.ndarray, frame: GridFrame) -> tuple[np.ndarray, int]:
    """Boolean grid of voxels holding at least one point; also how many points fell outside."""
    pts = check_cloud(points_W)
    idx = np.floor(frame.to_index(pts)).astype(np.int64)
    inside = np.all((idx >= 0) & (idx < frame.size), axis=1)
    grid = np.zeros((frame.size,) * 3, dtype=bool)
    i = idx[inside]
    grid[i[:, 0], i[:, 1], i[:, 2]] = True
    return grid, int((~inside).sum())


def solid_voxelize(mesh: trimesh.Trimesh, frame: GridFrame) -> np.ndarray:
    """Boolean grid of voxel centres inside a watertight mesh.

    Casts one ray per (i, j) column along the grid's k axis through the voxel
    centres and fills between entry and exit crossings (parity), so the cost is
    size^2 rays rather than size^3 point queries.
    """
    n = frame.size
    r = np.arange(n) + 0.5
    ii, jj = np.meshgrid(r, r, indexing="ij")
    # Rays run along the grid's k axis from outside the mesh (parity must
    # start outside). They are cast in the world frame, so the mesh's cached
    # ray-tracing scene is reused. A tiny irrational offset keeps rays off
    # mesh edges and vertices.
    axis_k = frame.R_WG[:, 2]
    corners = trimesh.bounds.corners(mesh.bounds)
    k0 = min(float(np.min((corners - frame.origin_W) @ axis_k)) / frame.voxel_size, 0.0) - 1.0
    start = np.stack([ii.ravel() + 1.3e-4, jj.ravel() + 2.7e-4, np.full(ii.size, k0)], axis=1)
    origins = frame.to_world(start)
    directions = np.tile(axis_k, (len(origins), 1))
    locations, ray_index, _ = mesh.ray.intersects_location(origins, directions, multiple_hits=True)
    if len(locations) == 0:
        return np.zeros((n, n, n), dtype=bool)
    k = k0 + np.einsum("ij,j->i", locations - origins[ray_index], axis_k) / frame.voxel_size
    # Sort hits by (ray, depth) into one key line: ray * span + depth. Hits
    # before the grid are clamped to just before it: parity is kept.
    span = float(n + 4)
    z = np.clip(k, -1.5, n + 1.5) + 2.0
    keys = np.sort(ray_index * span + z)
    repeated = np.concatenate([[False], np.diff(keys) < 1e-6])  # a ray through a shared edge
    keys = keys[~repeated]
    rays = np.arange(n * n)[:, None]
    below = np.searchsorted(keys, rays * span + (r + 2.0)[None, :]) - np.searchsorted(keys, rays * span)
    return (below % 2 == 1).reshape(n, n, n)
