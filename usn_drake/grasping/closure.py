"""Closing the Barrett hand on shapes, as GraspIt's auto-grasp did, vectorised.

For every (candidate, shape) pair: the hand starts 20 cm back along the
approach with its spread set and fingers open; it moves along the approach
until any part (palm or a finger link) touches; then each finger closes until
its links touch. Breakaway: when the proximal link stalls, the distal link
keeps closing to contact or to its limit. A distal contact stops the finger.

Links are swept volumes of spheres on their centre lines (radius = half the
link thickness) and the palm a grid of points on its face; motion uses sphere
tracing on signed-distance grids (steps never larger than the distance to the
surface), so nothing passes through thin parts. All geometry comes from the
hand's SDF model file via ``hand_model``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from usn_drake.grasping.hand_model import FINGERS, BarrettHandModel, default_hand, finger_link_poses
from usn_drake.grasping.sdf import SignedDistanceBatch
from usn_drake.robots.barrett import DISTAL_COUPLING_OFFSET, DISTAL_COUPLING_RATIO

START_BACK = 0.20           # the hand starts this far back along the approach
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


def finger_points(g: FingerGeometry, theta: torch.Tensor, phi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Sphere centres (palm frame) of the proximal and distal links: (..., K, 3) each.

    theta: proximal flexion, phi: distal angle relative to the proximal link; shapes (C, ...)."""
    J = torch.as_tensor(g.joint, dtype=torch.float32)
    u = torch.as_tensor(g.radial, dtype=torch.float32)
    z = torch.as_tensor(g.up, dtype=torch.float32)
    extra = theta.dim() - 1
    J, u, z = (t.view(t.shape[0], *([1] * extra), 3) for t in (J, u, z))
    d1 = torch.cos(theta)[..., None] * u + torch.sin(theta)[..., None] * z
    d2 = torch.cos(theta + phi)[..., None] * u + torch.sin(theta + phi)[..., None] * z
    s1 = torch.as_tensor(g.prox_s, dtype=torch.float32)
    s2 = torch.as_tensor(g.dist_s, dtype=torch.float32)
    prox = J[..., None, :] + s1[:, None] * d1[..., None, :]
    knuckle = J + g.prox_len * d1
    dist = knuckle[..., None, :] + s2[:, None] * d2[..., None, :]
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


def _to_world(X: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """X: (C, S, 4, 4) palm poses; p: (C, S, ..., 3) palm-frame points -> world."""
    R, t = X[:, :, :3, :3], X[:, :, :3, 3]
    shape = p.shape
    flat = p.reshape(shape[0], shape[1], -1, 3)
    return (flat @ R.transpose(-1, -2) + t[:, :, None, :]).reshape(shape)


def _query_active(batch: SignedDistanceBatch, pts_W: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
    """Distances for points (C, S, K, 3) of the active (candidate, shape) pairs; +inf elsewhere."""
    C, S, K = pts_W.shape[:3]
    out = torch.full((C, S, K), float("inf"))
    idx = active.nonzero()
    if len(idx) == 0:
        return out
    pts = pts_W[idx[:, 0], idx[:, 1]].reshape(-1, 3)
    shape_ids = idx[:, 1].repeat_interleave(K)
    out[idx[:, 0], idx[:, 1]] = batch.distance(pts, shape_ids).view(-1, K)
    return out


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
    X0 = torch.as_tensor(np.asarray(X_WP_aim, dtype=np.float32))
    a = X0[:, :3, 2]
    X0 = X0.clone()
    X0[:, :3, 3] -= START_BACK * a
    X = X0[:, None].repeat(1, S, 1, 1)  # C x S x 4 x 4
    spread = np.asarray(spread, dtype=float)
    geoms = {f: finger_geometry(hand, f, spread) for f in FINGERS}
    open_theta = torch.zeros(C, S)
    open_phi = torch.full((C, S), float(DISTAL_COUPLING_OFFSET))

    # The approach: every sphere of the open hand plus the palm face.
    palm = torch.as_tensor(palm_points(hand), dtype=torch.float32)
    pts, radii = [palm.expand(C, S, -1, -1)], [torch.zeros(len(palm))]
    for f in FINGERS:
        p1, p2 = finger_points(geoms[f], open_theta, open_phi)
        pts += [p1, p2]
        radii += [torch.full((p1.shape[-2],), geoms[f].prox_r), torch.full((p2.shape[-2],), geoms[f].dist_r)]
    hand_P = torch.cat(pts, dim=-2)          # C x S x M x 3
    radius = torch.cat(radii)
    travel, touched = approach_travel(_to_world(X, hand_P), radius, a, sdf, max_travel, iterations)
    X[:, :, :3, 3] += travel[..., None] * a[:, None, :]

    joints = np.zeros((C, S, 7))
    joints[..., 0] = spread[:, None]
    points = torch.full((C, S, 7, 3), float("nan"))
    normals = torch.full((C, S, 7, 3), float("nan"))
    in_contact = torch.zeros(C, S, 7, dtype=torch.bool)
    for f in FINGERS:
        g = geoms[f]
        theta, phi = _close_finger(g, X, sdf, touched)
        joints[..., 2 * f - 1] = theta.numpy()
        joints[..., 2 * f] = phi.numpy()
        p1, p2 = finger_points(g, theta, phi)
        for k, (pp, r) in enumerate(((p1, g.prox_r), (p2, g.dist_r))):
            world = _to_world(X, pp)
            c, n, hit = _link_contact(sdf, world, r)
            slot = 1 + 2 * (f - 1) + k
            points[:, :, slot], normals[:, :, slot], in_contact[:, :, slot] = c, n, hit & touched
    palm_W = _to_world(X, palm.expand(C, S, -1, -1))
    c, n, hit = _link_contact(sdf, palm_W, 0.0)
    points[:, :, 0], normals[:, :, 0], in_contact[:, :, 0] = c, n, hit & touched
    return ClosureResult(X.numpy().astype(float), joints, touched.numpy(), points.numpy().astype(float),
                         normals.numpy().astype(float), in_contact.numpy())


def approach_travel(points_W: torch.Tensor, radius: torch.Tensor, approach: torch.Tensor,
                    sdf: SignedDistanceBatch, max_travel: float = 0.6, iterations: int = 64
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """How far rigid point sets (C x S x M x 3, with sphere radii M) can move along the
    approach (C x 3) before touching: sphere tracing, each step the smallest distance
    to the surface, so no step can pass through it. Returns (travel, touched), C x S."""
    C, S = points_W.shape[:2]
    margin = sdf.frame.voxel_size / 2
    travel = torch.zeros(C, S)
    active = torch.ones(C, S, dtype=torch.bool)
    touched = torch.zeros(C, S, dtype=torch.bool)
    for _ in range(iterations):
        moved = points_W + travel[..., None, None] * approach[:, None, None, :]
        d = (_query_active(sdf, moved, active) - radius).amin(-1)
        hit = active & (d <= CONTACT_TOL)
        touched |= hit
        active &= ~hit
        # Step a little less than the distance: far from the surface the grid's
        # distances are only good to about a voxel.
        travel = torch.where(active, travel + (d - margin).clamp_min(CONTACT_TOL / 2), travel)
        active &= travel < max_travel
        if not active.any():
            break
    return travel, touched


def _link_contact(sdf: SignedDistanceBatch, spheres_W: torch.Tensor, radius: float):
    """The closest sphere of a link: contact point on the surface, outward normal, and whether it touches."""
    C, S, K = spheres_W.shape[:3]
    flat = spheres_W.transpose(0, 1).reshape(S, -1, 3)
    d, n = sdf.query(flat)
    d = d.reshape(S, C, K).transpose(0, 1) - radius
    n = n.reshape(S, C, K, 3).transpose(0, 1)
    best = d.argmin(-1)
    take = lambda t: torch.gather(t, 2, best[..., None, None].expand(-1, -1, 1, t.shape[-1]))[:, :, 0]  # noqa
    centre, normal = take(spheres_W), take(n)
    dmin = d.gather(2, best[..., None])[..., 0]
    # The surface point under the sphere: step from the centre against the normal.
    point = centre - (dmin + radius)[..., None] * normal
    return point, normal, dmin <= 2 * CONTACT_TOL


def _close_finger(g: FingerGeometry, X: torch.Tensor, sdf: SignedDistanceBatch, touched: torch.Tensor,
                  iterations: int = 40):
    """Flex one finger on every (candidate, shape): coupled until a link touches, then breakaway."""
    C, S = X.shape[:2]
    hi = g.prox_max
    theta = torch.zeros(C, S)
    phi = torch.full((C, S), float(DISTAL_COUPLING_OFFSET))
    reach_prox = float(g.prox_s[-1])
    margin = sdf.frame.voxel_size / 2
    reach_all = g.prox_len + float(g.dist_s[-1])
    # Phase 1: proximal and distal move together (distal at the coupling ratio).
    moving = touched.clone()
    prox_stalled = torch.zeros(C, S, dtype=torch.bool)
    for _ in range(iterations):
        p1, p2 = finger_points(g, theta, phi)
        d1 = (_query_active(sdf, _to_world(X, p1), moving) - g.prox_r).amin(-1)
        d2 = (_query_active(sdf, _to_world(X, p2), moving) - g.dist_r).amin(-1)
        hit1, hit2 = moving & (d1 <= CONTACT_TOL), moving & (d2 <= CONTACT_TOL)
        prox_stalled |= hit1 & ~hit2
        moving &= ~(hit1 | hit2)
        step = torch.minimum((d1 - margin) / reach_prox,
                             (d2 - margin) / (reach_all * (1 + DISTAL_COUPLING_RATIO))).clamp_min(2e-3)
        new_theta = (theta + step).clamp(max=hi)
        theta = torch.where(moving, new_theta, theta)
        phi = torch.where(moving, DISTAL_COUPLING_RATIO * theta + DISTAL_COUPLING_OFFSET, phi)
        moving &= theta < hi
        if not moving.any():
            break
    # Phase 2 (breakaway): a stalled proximal link lets the distal link keep closing.
    phi_hi = g.dist_max
    moving = prox_stalled.clone()
    for _ in range(iterations):
        _, p2 = finger_points(g, theta, phi)
        d2 = (_query_active(sdf, _to_world(X, p2), moving) - g.dist_r).amin(-1)
        moving &= d2 > CONTACT_TOL
        phi = torch.where(moving, (phi + ((d2 - margin) / float(g.dist_s[-1])).clamp_min(2e-3)).clamp(max=phi_hi),
                          phi)
        moving &= phi < phi_hi
        if not moving.any():
            break
    return theta, phi
