"""Closing the Barrett hand on shapes, as GraspIt's auto-grasp did, for many pairs at once.

For every (candidate, shape) pair: the hand starts 20 cm back along the
approach with its spread set and fingers open; it moves along the approach
until any part (palm or a finger link) touches; then each finger closes until
its links touch. Breakaway: when the proximal link stalls, the distal link
keeps closing to contact or to its limit. A distal contact stops the finger.

Links are swept volumes of spheres on their centre lines (radius = half the
link thickness) and the palm a grid of points on its face; motion uses sphere
tracing on signed-distance grids (steps never larger than the distance to the
surface), so nothing passes through thin parts. All geometry comes from the
hand's SDF model file via ``hand_model``; the per-pair loops are compiled
(``closure_kernels``), each pair stopping as soon as it is done.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usn_drake.grasping import closure_kernels as kernels
from usn_drake.grasping.hand_model import FINGERS, BarrettHandModel, default_hand, finger_link_poses
from usn_drake.grasping.sdf import SignedDistanceBatch
from usn_drake.robots.barrett import DISTAL_COUPLING_OFFSET, DISTAL_COUPLING_RATIO

START_BACK = 0.20           # the hand starts this far back along the approach
FINGER_ITERATIONS = 40      # sphere-tracing steps per finger and phase
CONTACT_TOL = 0.001         # a link touches when within 1 mm of the surface
LINKS = ("palm",) + tuple(f"f{f}_{part}" for f in FINGERS for part in ("proximal", "distal"))


@dataclass
class FingerGeometry:
    """One finger at a given spread, in the palm frame: where its proximal joint is,
    the plane it closes in, and its link lengths and sphere layout."""

    joint: np.ndarray          # C x 3 proximal joint position
    radial: np.ndarray         # C x 3 unit: the link direction at zero flexion
    up: np.ndarray             # C x 3 unit: the direction flexion lifts towards
    prox_len: float
    dist_len: float
    prox_s: np.ndarray         # sphere positions along the proximal link (m)
    dist_s: np.ndarray
    prox_r: float
    dist_r: float
    prox_max: float            # joint upper limits from the model file
    dist_max: float


def finger_geometry(hand: BarrettHandModel, finger: int, spread: np.ndarray, spheres: int = 5) -> FingerGeometry:
    f = f"bh_finger{finger}"
    X = finger_link_poses(hand, finger, spread, np.zeros_like(spread), np.zeros_like(spread))
    prox = X[f"{f}_proximal"]
    prox_len = float(np.linalg.norm(hand.X_P0[f"{f}_distal"][:3, 3] - hand.X_P0[f"{f}_proximal"][:3, 3]))
    dist_len = float(np.linalg.norm(hand.X_P0[f"{f}_tip"][:3, 3] - hand.X_P0[f"{f}_distal"][:3, 3]))
    boxes = {b.link: b for b in hand.boxes}
    # Flexion turns about -y of the link: it lifts +x towards +z of the link frame.
    radial, up = prox[..., :3, 0], prox[..., :3, 2]
    prox_r = float(boxes[f"{f}_proximal"].size[2] / 2)
    dist_r = float(boxes[f"{f}_distal"].size[2] / 2)
    prox_s = np.linspace(prox_r, prox_len - prox_r / 2, spheres)
    dist_s = np.linspace(dist_r, dist_len - dist_r, spheres)
    return FingerGeometry(prox[..., :3, 3], radial, up, prox_len, dist_len, prox_s, dist_s, prox_r, dist_r,
                          hand.joint_limits(f"{f}_proximal_joint")[1], hand.joint_limits(f"{f}_distal_joint")[1])


def finger_points(g: FingerGeometry, theta: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sphere centres (palm frame) of the proximal and distal links: (C, K, 3) each.

    theta: proximal flexion, phi: distal angle relative to the proximal link; shapes (C,)."""
    theta, phi = np.asarray(theta, float)[:, None], np.asarray(phi, float)[:, None]
    d1 = np.cos(theta) * g.radial + np.sin(theta) * g.up
    d2 = np.cos(theta + phi) * g.radial + np.sin(theta + phi) * g.up
    prox = g.joint[:, None, :] + g.prox_s[:, None] * d1[:, None, :]
    knuckle = g.joint + g.prox_len * d1
    dist = knuckle[:, None, :] + g.dist_s[:, None] * d2[:, None, :]
    return prox, dist


def palm_points(hand: BarrettHandModel, n: int = 5) -> np.ndarray:
    """Points on the palm's face (palm frame, z = 0)."""
    box = next(b for b in hand.boxes if b.link == "bh_base")
    hx, hy = box.size[0] / 2 * 0.9, box.size[1] / 2 * 0.9
    xs, ys = np.meshgrid(np.linspace(-hx, hx, n), np.linspace(-hy, hy, n), indexing="ij")
    return np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)


@dataclass
class ClosureResult:
    """Per (candidate, shape): the palm pose at contact, joint values and contacts."""

    X_WP: np.ndarray           # C x S x 4 x 4
    joints: np.ndarray         # C x S x 7 (spread, prox1, dist1, prox2, dist2, prox3, dist3)
    touched: np.ndarray        # C x S: the approach reached the shape
    contact_points: np.ndarray  # C x S x 7 x 3 (one per link, LINKS order; NaN where none)
    contact_normals: np.ndarray  # C x S x 7 x 3, outward from the shape
    in_contact: np.ndarray     # C x S x 7 bool


def _grid_args(sdf: SignedDistanceBatch) -> tuple:
    """The shapes' volume (S x 4 x n^3, shared memory, no copy) and its frame, as the kernels take them."""
    f = sdf.frame
    return sdf.volume.numpy(), np.asarray(f.origin_W, float), np.asarray(f.R_WG, float), float(f.voxel_size)


def close_hand(X_WP_aim: np.ndarray, spread: np.ndarray, sdf: SignedDistanceBatch,
               shape_ids: np.ndarray | None = None, hand: BarrettHandModel | None = None,
               max_travel: float = 0.6, iterations: int = 64) -> ClosureResult:
    """Close the hand for C candidates on S shapes.

    ``X_WP_aim`` (C x 4 x 4): palm poses on the approach line (+z = approach);
    the hand starts ``START_BACK`` behind them. ``shape_ids`` picks which shapes
    of ``sdf`` to use (default: all)."""
    hand = hand or default_hand()
    if shape_ids is not None:
        sdf = sdf.select(shape_ids)
    C, S = len(X_WP_aim), len(sdf)
    X0 = np.array(X_WP_aim, dtype=float)
    a = X0[:, :3, 2]
    X0[:, :3, 3] -= START_BACK * a
    spread = np.asarray(spread, dtype=float)
    geoms = {f: finger_geometry(hand, f, spread) for f in FINGERS}

    # The approach moves the palm face and every sphere of the open hand.
    palm = palm_points(hand)
    pts, radii = [np.broadcast_to(palm, (C,) + palm.shape)], [np.zeros(len(palm))]
    for f in FINGERS:
        p1, p2 = finger_points(geoms[f], np.zeros(C), np.full(C, DISTAL_COUPLING_OFFSET))
        pts += [p1, p2]
        radii += [np.full(p1.shape[-2], geoms[f].prox_r), np.full(p2.shape[-2], geoms[f].dist_r)]
    travel, touched = approach_travel(np.concatenate(pts, axis=1), np.concatenate(radii), X0, sdf, max_travel,
                                      iterations)
    X = np.repeat(X0[:, None], S, axis=1)
    X[:, :, :3, 3] += travel[..., None] * a[:, None, :]

    volume, origin, R, h = _grid_args(sdf)
    g = _finger_arrays(geoms)
    fingers = (g["joint"], g["radial"], g["up"], g["prox_len"], g["prox_s"], g["dist_s"], g["prox_r"], g["dist_r"])
    # Flex the fingers: coupled until a link touches, then breakaway (per finger, every reached pair).
    theta, phi = kernels.close_fingers(X, touched, *fingers, g["prox_max"], g["dist_max"],
                                       float(DISTAL_COUPLING_RATIO), float(DISTAL_COUPLING_OFFSET), volume, origin,
                                       R, h, h / 2, CONTACT_TOL, FINGER_ITERATIONS)
    joints = np.zeros((C, S, 7))
    joints[..., 0] = spread[:, None]
    joints[..., 1::2], joints[..., 2::2] = theta, phi
    # Each link's closest sphere: surface point, outward normal, touching or not.
    points, normals, in_contact = kernels.link_contacts(X, touched, theta, phi, palm, *fingers, volume, origin, R,
                                                        h, CONTACT_TOL)
    return ClosureResult(X, joints, touched, points, normals, in_contact)


def approach_travel(points: np.ndarray, radius: np.ndarray, X_start: np.ndarray, sdf: SignedDistanceBatch,
                    max_travel: float = 0.6, iterations: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """How far rigid sphere sets can move along their pose's +z before touching each shape.

    points: C x M x 3 sphere centres in the frame of ``X_start`` (C x 4 x 4), radii M.
    Sphere tracing: each step is the smallest distance to the surface (less half a
    voxel), so no step can pass through it. Returns (travel, touched), C x S."""
    volume, origin, R, h = _grid_args(sdf)
    args = (np.ascontiguousarray(points, dtype=float), np.asarray(radius, float),
            np.ascontiguousarray(X_start, dtype=float))
    t_free = np.zeros(len(args[0]))
    if len(sdf) > 1:
        # First on the union of the shapes (its distance is the smallest of theirs, so
        # nothing touches any shape before it touches the union), then on each shape from there.
        union = volume[:, :1].min(axis=0, keepdims=True)
        t_free = kernels.approach(*args, t_free, union, origin, R, h, h / 2, CONTACT_TOL, max_travel,
                                  iterations)[0][:, 0]
    return kernels.approach(*args, t_free, volume, origin, R, h, h / 2, CONTACT_TOL, max_travel, iterations)


def _finger_arrays(geoms: dict[int, FingerGeometry]) -> dict:
    g = [geoms[f] for f in FINGERS]
    stacked = {name: np.stack([getattr(x, name) for x in g]).astype(float)
               for name in ("joint", "radial", "up", "prox_s", "dist_s")}
    scalars = {name: np.array([getattr(x, name) for x in g], dtype=float)
               for name in ("prox_len", "prox_r", "dist_r", "prox_max", "dist_max")}
    return stacked | scalars
