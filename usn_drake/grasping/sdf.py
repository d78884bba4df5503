"""Signed-distance grids for fast shape queries: distance and outward normal at any point.

Built from a probability grid (a sampled shape) or a mesh, as exact Euclidean
distance transforms (``distance_kernels``: all shapes at once) of the solid on a fine voxel grid,
with the half-voxel correction that puts the zero level between inside and
outside voxel centres. Only the distances are kept (float32, one channel);
normals are their central differences where asked for. Queries interpolate
trilinearly with torch's ``grid_sample``, batched over many shapes that share
one grid frame; outside the grid the distance is extended by the distance to
the grid's box, so a query far away is still a safe (lower-bound) distance.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import torch
import trimesh
from scipy import ndimage

from usn_drake.geometry.grids import GridFrame, solid_voxelize
from usn_drake.geometry.meshing import upsample2_linear


def signed_distance_from_occupancy(occupied: np.ndarray, voxel_size: float, out: np.ndarray | None = None
                                   ) -> np.ndarray:
    """Signed distance (metres, negative inside) at voxel centres of a boolean grid, float32
    (into ``out`` if given: a float32 array of the grid's shape).

    Exact Euclidean distance transforms to the nearest inside centre for outside voxels and to
    the nearest outside centre for inside ones, less half a voxel (``signed_distances``)."""
    occupied = np.asarray(occupied, dtype=bool)
    if occupied.ndim != 3:
        raise ValueError(f"occupied must be a 3-D grid, got shape {occupied.shape}")
    if out is None:
        out = np.empty(occupied.shape, dtype=np.float32)
    signed_distances(occupied[None], voxel_size, out[None])   # a view: written in place
    return out


def signed_distances(occupied: np.ndarray, voxel_size: float, out: np.ndarray) -> np.ndarray:
    """``signed_distance_from_occupancy`` of a batch of grids (S x A x B x C bool) into ``out``
    (float32, the same shape), all shapes at once on every core (``distance_kernels``).

    An empty grid is 1 m from everything. A grid that is all inside has no outside centre:
    the way out of the grid stands in for it."""
    from usn_drake.grasping import distance_kernels as kernels

    occupied = np.ascontiguousarray(occupied, dtype=bool)
    if occupied.ndim != 4:
        raise ValueError(f"occupied must be a batch of 3-D grids (S x A x B x C), got shape {occupied.shape}")
    if out.shape != occupied.shape or out.dtype != np.float32:
        raise ValueError(f"out must be float32 of shape {occupied.shape}, got {out.dtype} {out.shape}")
    flat = occupied.reshape(len(occupied), -1)
    if not flat.any():
        out[...] = 1.0
        return out
    outside_sq = kernels.squared_distances(occupied)          # to the nearest inside centre
    # To the nearest outside centre: only inside voxels need it, and on the box of every shape's
    # inside grown by one voxel it is exact (that ring of outside voxels is closer than anything
    # beyond); elsewhere it is never read.
    box = (slice(None),) + _grown_box(occupied.any(axis=0))
    inside_sq = np.empty(occupied.shape, dtype=np.float32)
    inside_sq[box] = kernels.squared_distances(np.ascontiguousarray(~occupied[box]))
    for s in np.flatnonzero(flat.all(axis=1)):
        inside_sq[s] = np.square(_way_out(occupied.shape[1:]))
    kernels.combine_signed(occupied, outside_sq, inside_sq, voxel_size, out)
    out[~flat.any(axis=1)] = 1.0
    return out


def _way_out(shape: tuple[int, ...]) -> np.ndarray:
    """Voxel distance from each centre of a grid to the nearest centre just outside it."""
    axes = [np.minimum(np.arange(n) + 1, n - np.arange(n)) for n in shape]
    return np.minimum.reduce(np.meshgrid(*axes, indexing="ij")).astype(np.float32)


def _signed_distance_scipy(occupied: np.ndarray, voxel_size: float) -> np.ndarray:
    """``signed_distance_from_occupancy`` with scipy's transforms (float64): the reference."""
    outside = ndimage.distance_transform_edt(~occupied)
    box = _grown_box(occupied)
    inside = np.zeros(occupied.shape)
    inside[box] = ndimage.distance_transform_edt(occupied[box])
    return (np.where(occupied, -(inside - 0.5), outside - 0.5) * voxel_size).astype(np.float32)


def _grown_box(occupied: np.ndarray, grow: int = 1) -> tuple[slice, ...]:
    """Slices of the occupied voxels' bounding box, grown by ``grow`` and clipped to the grid."""
    box = []
    for axis in range(occupied.ndim):
        filled = np.flatnonzero(occupied.any(axis=tuple(a for a in range(occupied.ndim) if a != axis)))
        box.append(slice(max(filled[0] - grow, 0), min(filled[-1] + grow + 1, occupied.shape[axis])))
    return tuple(box)


@dataclass
class ShapeStats:
    centroid: np.ndarray    # world
    max_radius: float       # largest centroid-to-surface distance (GraspIt's torque scale)


class SignedDistanceBatch:
    """S shapes on one grid frame; ``query`` takes S x P points and returns distances and normals."""

    def __init__(self, sdf: np.ndarray, frame: GridFrame, stats: list[ShapeStats]):
        sdf = np.asarray(sdf, dtype=np.float32)
        if sdf.ndim == 5:      # already S x 1 x n^3
            sdf = sdf[:, 0]
        if sdf.ndim == 3:
            sdf = sdf[None]
        self.frame = frame
        self.stats = stats
        self.n = sdf.shape[-1]
        # The distances alone (no copy): normals are their central differences, taken where they
        # are needed (``query``; ``closure_kernels._grid_normal``). Layout for grid_sample: (S, 1, D, H, W)
        # with D the grid's i axis; grid_sample's (x, y, z) coordinates index (W, H, D) = (k, j, i).
        self.volume = torch.from_numpy(sdf[:, None])
        self.box_lo = frame.origin_W
        self.R = frame.R_WG

    def __len__(self) -> int:
        return self.volume.shape[0]

    def select(self, shape_index) -> "SignedDistanceBatch":
        """The shapes ``shape_index`` (in that order) as a batch of their own."""
        index = np.asarray(shape_index)
        if np.array_equal(index, np.arange(len(self))):
            return self
        out = object.__new__(SignedDistanceBatch)
        out.__dict__.update(self.__dict__)
        if index.ndim == 1 and len(index) and np.array_equal(index, np.arange(index[0], index[0] + len(index))):
            out.volume = self.volume[int(index[0]):int(index[0]) + len(index)]   # a run of shapes: a view
        else:
            out.volume = self.volume[torch.as_tensor(index)]
        out._flat = None
        out.stats = [self.stats[i] for i in index]
        return out

    def _centre_coords(self, points_W) -> tuple[torch.Tensor, torch.Tensor]:
        """Voxel-centre coordinates (0..n-1 inside the grid), clamped to the grid, and
        each point's distance to the grid's box (0 inside)."""
        p = torch.as_tensor(points_W, dtype=torch.float32)
        R = torch.as_tensor(self.R, dtype=torch.float32)
        u = (p - torch.as_tensor(self.box_lo, dtype=torch.float32)) @ R / self.frame.voxel_size - 0.5
        clamped = u.clamp(0, self.n - 1)
        return clamped, ((u - clamped) * self.frame.voxel_size).norm(dim=-1)

    @staticmethod
    def _lower_bound(inner: torch.Tensor, outside: torch.Tensor) -> torch.Tensor:
        """Outside the grid, a lower bound on the true distance (sphere tracing must never
        overshoot): at least the way to the box, and at least what is left of the
        distance at the nearest box point."""
        return torch.where(outside > 0, torch.maximum(outside, inner - outside), inner)

    def distance(self, points_W: torch.Tensor, shape_ids: torch.Tensor) -> torch.Tensor:
        """Distances at P points (P x 3), point p on shape ``shape_ids[p]``: any mix of shapes.

        The shapes' distance grids are stacked along one axis of a single
        volume, so one ``grid_sample`` call serves a ragged set of queries (only
        the still-moving hand parts, during closure)."""
        n, S = self.n, len(self)
        if getattr(self, "_flat", None) is None:
            self._flat = self.volume[:, 0].reshape(1, 1, S * n, n, n).contiguous()
        clamped, outside = self._centre_coords(points_W)
        i = clamped[:, 0] + shape_ids.to(torch.float32) * n
        grid = torch.stack([clamped[:, 2] / (n - 1) * 2 - 1, clamped[:, 1] / (n - 1) * 2 - 1,
                            i / (S * n - 1) * 2 - 1], dim=-1)
        inner = torch.nn.functional.grid_sample(self._flat, grid.view(1, -1, 1, 1, 3), mode="bilinear",
                                                padding_mode="border", align_corners=True).view(-1)
        return self._lower_bound(inner, outside)

    def query(self, points_W: np.ndarray | torch.Tensor, shape_index: np.ndarray | None = None
              ) -> tuple[torch.Tensor, torch.Tensor]:
        """Distances (S x P) and unit outward normals (S x P x 3, world) at points (S x P x 3).

        With ``shape_index`` (length S'), row s of the points is queried on shape
        ``shape_index[s]`` instead of shape s (a copy per call: prefer ``select``)."""
        clamped, outside = self._centre_coords(points_W)
        vol = self.volume if shape_index is None else self.volume[torch.as_tensor(shape_index)]
        # Each point and its neighbours a voxel away along each grid axis (clamped to the grid):
        # the normal is the distance's central difference, which inside the grid is exactly the
        # trilinear interpolation of its voxels' central differences (np.gradient), as the
        # closure kernels take it.
        offsets = torch.cat([torch.zeros(1, 3), torch.eye(3), -torch.eye(3)])
        at = (clamped[:, :, None, :] + offsets).clamp(0, self.n - 1)           # S x P x 7 x 3
        # grid_sample (align_corners=True) maps -1..1 onto voxel centres 0..n-1.
        grid = (at / (self.n - 1) * 2 - 1).flip(-1)[:, :, :, None, :]           # (k, j, i) order
        sampled = torch.nn.functional.grid_sample(vol, grid, mode="bilinear", padding_mode="border",
                                                  align_corners=True)[:, 0, :, :, 0]  # S x P x 7
        dist = self._lower_bound(sampled[:, :, 0], outside)
        span = (at[:, :, 1:4] - at[:, :, 4:7]).diagonal(dim1=-2, dim2=-1).clamp_min(1e-9)   # S x P x 3
        gradient = (sampled[:, :, 1:4] - sampled[:, :, 4:7]) / span
        normal = gradient @ torch.as_tensor(self.R, dtype=torch.float32).T  # grid -> world
        normal = normal / normal.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        return dist, normal


def occupied_bounds(batch: SignedDistanceBatch, shape: int = 0) -> np.ndarray:
    """World axis-aligned bounding box (2x3) of one shape's inside region."""
    sdf = batch.volume[shape, 0].numpy()
    idx = np.argwhere(sdf < 0)
    if len(idx) == 0:
        raise ValueError("the shape is empty: nothing to grasp")
    corners = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)], dtype=float)
    lo, hi = idx.min(0).astype(float), idx.max(0) + 1.0
    pts = batch.frame.to_world(lo + corners * (hi - lo))
    return np.array([pts.min(0), pts.max(0)])


def occupied_points(batch: SignedDistanceBatch, shape: int = 0) -> np.ndarray:
    """World positions (N x 3) of one shape's inside voxel centres."""
    sdf = batch.volume[shape, 0].numpy()
    idx = np.argwhere(sdf < 0)
    if len(idx) == 0:
        raise ValueError("the shape is empty: nothing to grasp")
    return batch.frame.to_world(idx + 0.5)


def _stats_from_occupancy(occupied: np.ndarray, frame: GridFrame) -> ShapeStats:
    """Centroid of the occupied voxel centres and the largest centre-to-surface distance.

    From sums along the axes, not lists of voxels: the farthest occupied centre from the centroid
    always lies on the surface (from an inside voxel, the neighbour away from the centroid is
    occupied and farther), so the largest distance over all occupied centres is the surface's."""
    counts = [occupied.sum(axis=tuple(b for b in range(3) if b != a)) for a in range(3)]
    total = counts[0].sum()
    if total == 0:
        return ShapeStats(frame.to_world(np.full((1, 3), frame.size / 2))[0], 1e-3)
    centres = [np.arange(n) + 0.5 for n in occupied.shape]
    mean = np.array([(c * n).sum() / total for c, n in zip(centres, counts)])
    sq = [np.square(c - m) for c, m in zip(centres, mean)]
    farthest_sq = np.max(sq[0][:, None, None] + sq[1][None, :, None] + sq[2][None, None, :], where=occupied,
                         initial=0.0)
    return ShapeStats(frame.to_world(mean[None])[0], float((np.sqrt(farthest_sq) + 0.5) * frame.voxel_size))


def sdf_from_probability_grids(grids: np.ndarray, frame: GridFrame, level: float = 0.5,
                               upsample: bool = True, observed_points_W: np.ndarray | None = None
                               ) -> SignedDistanceBatch:
    """One SDF per sampled probability grid (N x n^3), on a 2x finer copy of their shared frame.

    Observed points are trusted: the fine voxels holding them are occupied in every shape."""
    grids = np.asarray(grids, dtype=np.float32)
    if grids.ndim == 3:
        grids = grids[None]
    fine = GridFrame(frame.origin_W, frame.R_WG, frame.voxel_size / 2, frame.size * 2) if upsample else frame
    seen = np.zeros((fine.size,) * 3, dtype=bool)
    if observed_points_W is not None and len(observed_points_W):
        from usn_drake.geometry.grids import occupancy_from_points

        seen, _ = occupancy_from_points(observed_points_W, fine)

    occupied = np.empty((len(grids),) + (fine.size,) * 3, dtype=bool)

    def one_shape(s: int) -> ShapeStats:
        np.greater_equal(upsample2_linear(grids[s]) if upsample else grids[s], level, out=occupied[s])
        occupied[s] |= seen
        return _stats_from_occupancy(occupied[s], fine)

    # numpy's array work releases the GIL in large pieces: threads use every core.
    with ThreadPoolExecutor(max(1, min(len(grids), len(os.sched_getaffinity(0))))) as pool:
        stats = list(pool.map(one_shape, range(len(grids))))
    volume = np.empty(occupied.shape, dtype=np.float32)
    signed_distances(occupied, fine.voxel_size, volume)   # every shape at once, on every core
    return SignedDistanceBatch(volume, fine, stats)


def sdf_from_mesh(mesh: trimesh.Trimesh, voxel_size: float = 0.0015, margin: float = 0.03) -> SignedDistanceBatch:
    """SDF of a watertight mesh on a world-aligned grid (cubic, covering the mesh plus ``margin``)."""
    if len(mesh.faces) == 0:
        raise ValueError("empty mesh")
    lo, hi = mesh.bounds
    size = int(np.ceil((np.max(hi - lo) + 2 * margin) / voxel_size))
    centre = (lo + hi) / 2
    frame = GridFrame(centre - voxel_size * size / 2, np.eye(3), voxel_size, size)
    occ = solid_voxelize(mesh, frame)
    sdf = signed_distance_from_occupancy(occ, voxel_size)
    _refine_near_surface(sdf, occ, frame, mesh)
    stats = ShapeStats(np.asarray(mesh.center_mass if mesh.is_watertight else mesh.centroid),
                       float(np.linalg.norm(mesh.vertices - (mesh.center_mass if mesh.is_watertight
                                                              else mesh.centroid), axis=1).max()))
    return SignedDistanceBatch(sdf, frame, [stats])


def _refine_near_surface(sdf: np.ndarray, occupied: np.ndarray, frame: GridFrame, mesh: trimesh.Trimesh,
                         band_voxels: float = 3.0) -> None:
    """Exact-to-sampling distances in a band around the surface, in place.

    The distance transform puts the surface only within half a voxel; near the
    surface, distances to a dense, even sample of the mesh (KD-tree) are far
    closer to the truth, and the sign comes from the exact voxelization."""
    from scipy.spatial import cKDTree

    band = np.abs(sdf) < band_voxels * frame.voxel_size
    if not band.any():
        return
    spacing = frame.voxel_size / 5
    count = int(min(max(mesh.area / spacing ** 2, 1000), 400_000))
    samples, _ = trimesh.sample.sample_surface(mesh, count, seed=0)
    idx = np.argwhere(band)
    dist, _ = cKDTree(samples).query(frame.to_world(idx + 0.5), workers=-1)
    sdf[band] = np.where(occupied[band], -dist, dist).astype(np.float32)
