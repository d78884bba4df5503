"""Grasp candidates: palm poses on an ellipsoid around the shape, facing its centre.

As in the authors' code: approach points on an ellipsoid of 1.5x the half
bounding box, the palm's +z towards the centre, and regular grids of
directions, rolls about the approach, and spreads.

The authors put the point for a grid direction d at ``centre + half * d``
(``approach_points="ellipsoid"``, the default), which tilts the approach towards
the box's long axes. On a flat or long object that removes every steep
approach: on the hammer lying on the table (18 x 33 x 3.3 cm; approach points
lifted to 3 cm above the table, as the trial does) the steepest of the 600 came
in 45 degrees from vertical and 480 within 17 degrees of horizontal. The option
``"radial"`` puts the point on the same ellipsoid along d itself, so the
approaches follow the grid's directions whatever the box's proportions. In
Drake it is no better overall (E3, ``docs/RESULTS.md``): flat objects gain, the
baseball and others lose, so the authors' points stay the default. ``"both"``
offers both grids to Algorithm 1 (the authors' first, in their order, then the
radial candidates that differ from them): about twice the candidates, and twice
the grasp evaluation. In E3 it lifted 75 of usn's 120 scenes against 72 with the
authors' points on the same code (McNemar p = 0.58: no significant gain), so it
is an option.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Candidates:
    X_WP: np.ndarray      # C x 4 x 4 palm poses on the ellipsoid (+z = approach, towards the centre)
    spread: np.ndarray    # C
    stop_travel: np.ndarray | None = None   # C: stand-off along the approach (closure.close_hand), NaN: none

    def __len__(self) -> int:
        return len(self.spread)


def palm_pose(position: np.ndarray, approach: np.ndarray, roll: float) -> np.ndarray:
    """Palm frame at ``position`` with +z along ``approach`` and x turned by ``roll`` about it."""
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    ref = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.95 else np.array([1.0, 0.0, 0.0])  # any fixed reference
    x0 = np.cross(ref, z)
    x0 /= np.linalg.norm(x0)
    y0 = np.cross(z, x0)
    x = np.cos(roll) * x0 + np.sin(roll) * y0
    X = np.eye(4)
    X[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    X[:3, 3] = position
    return X


def _up_basis(up) -> np.ndarray:
    """Columns e1, e2, up: a right-handed basis whose third axis is ``up``."""
    up = np.asarray(up, float) / np.linalg.norm(up)
    e1 = np.cross([0.0, 1.0, 0.0] if abs(up[1]) < 0.9 else [1.0, 0.0, 0.0], up)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(up, e1), up], axis=1)


def _direction(az: float, el: float, basis: np.ndarray) -> np.ndarray:
    return basis @ np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


APPROACH_POINTS = ("ellipsoid", "radial", "both")
SAME_POINT = 1e-9   # m: a radial approach point this close to the authors' is the same candidate
DEFAULT_APPROACH_POINTS = "ellipsoid"
# The paper's candidate count, the size of ``uniform_candidates``' default grid (50 directions x
# 4 rolls x 3 spreads); every default candidate count in the package is this one.
DEFAULT_CANDIDATES = 600


def candidate_budget(count: int, approach_points: str, name: str) -> tuple[int, str]:
    """About how many candidates ``count`` makes with ``approach_points`` (twice with "both"), and
    what a memory check should call that number."""
    if approach_points == "both":
        return 2 * count, f"{name} (x2 with approach points 'both')"
    return count, name


def _approach_point(centre: np.ndarray, half: np.ndarray, d: np.ndarray, approach_points: str) -> np.ndarray:
    """The ellipsoid point (semi-axes ``half``) for unit direction ``d``: along ``d`` itself
    ("radial"), or the authors' ``centre + half * d`` ("ellipsoid", not along ``d``)."""
    if approach_points == "radial":
        if np.any(half <= 0):
            raise ValueError(f"candidates need a box of positive size on every axis, got half extents {half}")
        return centre + d / np.sqrt(np.sum((d / half) ** 2))
    if approach_points == "ellipsoid":
        return centre + half * d
    raise ValueError(f"approach_points must be one of {', '.join(APPROACH_POINTS)}, got {approach_points!r}")


def _lift(p: np.ndarray, up: np.ndarray, min_height: float | None) -> np.ndarray:
    """``p`` raised along ``up`` to ``min_height`` (its height along ``up``) where it is lower.
    (Rebuilt from its part across ``up``, so for up = world z only z changes, exactly.)"""
    h = p @ up
    if min_height is not None and h < min_height:
        p = (p - h * up) + min_height * up
    return p


def uniform_candidates(bounds: np.ndarray, n_azimuth: int = 10, elevations_deg=(0.0, 20.0, 40.0, 60.0, 80.0),
                       rolls: int = 4, spreads=(0.0, np.pi / 3, np.pi / 2), scale: float = 1.5,
                       min_height: float | None = None, up=(0.0, 0.0, 1.0),
                       approach_points: str = DEFAULT_APPROACH_POINTS) -> Candidates:
    """Regular grid of candidates: directions x rolls x spreads (600 by default; with
    ``approach_points="both"``, the authors' grid followed by the radial one, less the radial
    directions whose approach point is the authors' own, e.g. along the box's axes).

    ``bounds`` (2x3) is the shape's bounding box in the cloud's frame and ``up``
    that frame's up (world z; -y for a camera frame). Elevations are above the
    plane normal to ``up`` (azimuths about it), so with ``up`` along an axis no
    candidate comes from below the object's centre (or from under the table).
    Approach points lower than ``min_height`` along ``up`` are lifted to it
    (keeps the palm above the table). For up = world z and ``approach_points``
    "ellipsoid" (the default) the grid is the one of the authors' code, in the
    same order; "radial" keeps its directions and order and moves each approach
    point along its direction (module docstring).
    """
    lo, hi = np.asarray(bounds, float)
    centre, half = (lo + hi) / 2, (hi - lo) / 2 * scale
    basis = _up_basis(up)
    if approach_points == "both":
        grid = dict(n_azimuth=n_azimuth, elevations_deg=elevations_deg, rolls=rolls, spreads=spreads, scale=scale,
                    min_height=min_height, up=up)
        return merged(uniform_candidates(bounds, approach_points="ellipsoid", **grid),
                      uniform_candidates(bounds, approach_points="radial", **grid))
    points = [_lift(_approach_point(centre, half, _direction(az, el, basis), approach_points), basis[:, 2], min_height)
              for el in np.deg2rad(np.asarray(elevations_deg, float))
              for az in np.linspace(0, 2 * np.pi, n_azimuth, endpoint=False)]
    poses, spread = [], []
    for p in points:
        for roll in np.linspace(0, np.pi, rolls, endpoint=False):
            X = palm_pose(p, centre - p, roll)
            for s in spreads:
                poses.append(X)
                spread.append(s)
    return Candidates(np.stack(poses), np.asarray(spread, float))


TOP_DOWN_OFFSETS = (-1.0 / 3.0, 0.0, 1.0 / 3.0)   # fractions of the footprint's half extents


def top_down_candidates(bounds: np.ndarray, up=(0.0, 0.0, 1.0), offsets=TOP_DOWN_OFFSETS, rolls: int = 8,
                        spreads=(0.0, np.pi / 3, np.pi / 2), scale: float = 1.5) -> Candidates:
    """Palms facing straight down over the shape's footprint: a grid of ``offsets`` across it (both
    horizontal axes, fractions of its half extents) x ``rolls`` about the approach x ``spreads``
    (216 by default), each starting ``scale`` times the half height above the centre. The pinch
    family of a low or flat object: the ellipsoid's grid leans its steepest approach 45 degrees
    off vertical on the hammer lying flat, and a palm coming down over its middle has the open
    fingertips (4.5 cm below the palm) land on the table, which the stand-off then avoids."""
    lo, hi = np.asarray(bounds, float)
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    basis = _up_basis(up)
    extent = np.abs(basis.T @ half)          # half extents along e1, e2, up (an axis-aligned box)
    poses, spread = [], []
    for a in offsets:
        for b in offsets:
            p = centre + a * extent[0] * basis[:, 0] + b * extent[1] * basis[:, 1] + scale * extent[2] * basis[:, 2]
            for roll in np.linspace(0, np.pi, rolls, endpoint=False):
                X = palm_pose(p, -basis[:, 2], roll)
                for sp in spreads:
                    poses.append(X)
                    spread.append(sp)
    return Candidates(np.stack(poses), np.asarray(spread, float))


PINCH_STATIONS = (0.15, 0.3, 0.5, 0.7, 0.85)   # fractions of the footprint's length along an axis
PINCH_ROLLS = (-np.pi / 6, 0.0, np.pi / 6)       # about the approach, from closing across the long axis
PINCH_SPREADS = (0.0, np.pi / 6)                  # fingers 1 and 2 together against the thumb, or splayed
PINCH_SLAB = 0.01                                 # m: half width of the slice a station centres on


def pinch_candidates(points_W: np.ndarray, up=(0.0, 0.0, 1.0), stations=PINCH_STATIONS, rolls=PINCH_ROLLS,
                     spreads=PINCH_SPREADS) -> Candidates:
    """Palms facing straight down along each axis of the footprint, closing across it: the pinch of
    a handle, a bar or one leg of an L. The footprint is the shape's occupied points seen from
    above, its axes those of the smallest rectangle around it (along a hammer's handle even where
    its head would tilt a principal axis), the long one first. The stations are fractions of the
    footprint's length along an axis; the palm is centred over the slice of the shape there (the handle, not the bounding box's
    middle) and aimed at the slice's top. The fingers then close across the slice from wherever the
    stand-off leaves the palm (``robust.standoff_travel``): from high enough up, the flexing
    fingertips reach their deepest (60 degrees) beside the object and pinch it low, over the table,
    rising as they close. ``2 x len(stations) x len(rolls) x len(spreads)`` (60) candidates."""
    import trimesh

    pts = np.asarray(points_W, float).reshape(-1, 3)
    if len(pts) < 3:
        raise ValueError("a pinch needs the shape's occupied points: fewer than 3 given")
    basis = _up_basis(up)
    flat = pts @ basis[:, :2]                       # footprint coordinates (e1, e2)
    height = pts @ basis[:, 2]
    to_box, sides = trimesh.bounds.oriented_bounds_2D(flat)
    axes = to_box[:2, :2].T                         # columns: the rectangle's axes in (e1, e2)
    if sides[1] > sides[0]:
        axes = axes[:, ::-1]
    centre = flat.mean(axis=0)
    down = -basis[:, 2]
    poses, spread = [], []
    for along_axis, across_axis in ((axes[:, 0], axes[:, 1]), (axes[:, 1], axes[:, 0])):
        along, across = (flat - centre) @ along_axis, (flat - centre) @ across_axis
        slab = max(PINCH_SLAB, 0.02 * float(np.ptp(along)))
        x_along = basis[:, :2] @ along_axis
        for q in stations:
            t = along.min() + q * float(np.ptp(along))
            near = np.abs(along - t) <= slab
            mid = (across[near].min() + across[near].max()) / 2
            p = basis[:, :2] @ (centre + t * along_axis + mid * across_axis) + height[near].max() * basis[:, 2]
            for roll in rolls:
                x = np.cos(roll) * x_along + np.sin(roll) * np.cross(down, x_along)
                X = np.eye(4)
                X[:3, :3] = np.stack([x, np.cross(down, x), down], axis=1)
                X[:3, 3] = p
                for sp in spreads:
                    poses.append(X)
                    spread.append(sp)
    return Candidates(np.stack(poses), np.asarray(spread, float))


def merged(first: Candidates, second: Candidates) -> Candidates:
    """``first``, then the candidates of ``second`` that are not in it (the same spread and a palm
    pose within ``SAME_POINT``): the two placements' grids share the directions along the box's axes."""
    if first.stop_travel is not None or second.stop_travel is not None:
        raise ValueError("merge candidates before their stand-offs are set")
    from scipy.spatial import cKDTree

    # Only candidates at the same approach point can be the same (a tree, not all pairs: memory
    # stays linear in the candidates); those then compare whole poses and spreads.
    near = cKDTree(first.X_WP[:, :3, 3]).query_ball_point(second.X_WP[:, :3, 3], r=SAME_POINT, p=np.inf)
    repeated = np.array([any(np.abs(second.X_WP[i] - first.X_WP[j]).max() <= SAME_POINT
                             and second.spread[i] == first.spread[j] for j in js) for i, js in enumerate(near)],
                        bool).reshape(len(second))
    return Candidates(np.concatenate([first.X_WP, second.X_WP[~repeated]]),
                      np.concatenate([first.spread, second.spread[~repeated]]))


def candidates_from_params(centre: np.ndarray, half: np.ndarray, params: np.ndarray,
                           min_height: float | None = None, up=(0.0, 0.0, 1.0),
                           approach_points: str = DEFAULT_APPROACH_POINTS) -> Candidates:
    """Candidates from (azimuth, elevation, roll, spread) rows: the annealing planner's state
    (one placement: a row is one candidate, so not ``"both"``)."""
    if approach_points == "both":
        raise ValueError("approach_points 'both' is for the uniform grid; the annealing planner needs one "
                         "placement (ellipsoid or radial)")
    basis = _up_basis(up)
    poses = []
    for az, el, roll, _ in params:
        p = _lift(_approach_point(centre, half, _direction(az, el, basis), approach_points), basis[:, 2], min_height)
        poses.append(palm_pose(p, centre - p, roll))
    return Candidates(np.stack(poses), np.asarray(params[:, 3], float))
