"""What sinks: how deep each part of the planner's hand lies inside the object at a pose."""

from __future__ import annotations

import numpy as np

from usn_drake.benchmarks.fidelity.settings import body_part
from usn_drake.grasping.hand_model import FINGERS, default_hand, finger_link_poses


def _box_surface_points(size: np.ndarray, spacing: float = 0.002) -> np.ndarray:
    """Points on the six faces of a box of full extents ``size`` centred at the origin."""
    half = np.asarray(size, float) / 2
    out = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        nu, nv = (max(2, int(np.ceil(2 * half[a] / spacing)) + 1) for a in (u, v))
        gu, gv = np.meshgrid(np.linspace(-half[u], half[u], nu), np.linspace(-half[v], half[v], nv), indexing="ij")
        for sign in (-1, 1):
            p = np.zeros((gu.size, 3))
            p[:, u], p[:, v], p[:, axis] = gu.ravel(), gv.ravel(), sign * half[axis]
            out.append(p)
    return np.concatenate(out)


def hand_part_points(joints: np.ndarray, spacing: float = 0.002) -> dict[str, np.ndarray]:
    """Surface points (palm frame) of every collision box of the hand model at ``joints`` (7)."""
    hand = default_hand()
    spread = float(joints[0])
    X_PL = {"bh_base": hand.X_P0["bh_base"]}
    for i, f in enumerate(FINGERS):
        X_PL.update(finger_link_poses(hand, f, spread, joints[1 + 2 * i], joints[2 + 2 * i]))
    out: dict[str, list] = {}
    for box in hand.boxes:
        if box.link not in X_PL:
            continue
        X = X_PL[box.link] @ box.X_LB
        p = _box_surface_points(box.size, spacing) @ X[:3, :3].T + X[:3, 3]
        out.setdefault(body_part(box.link), []).append(p)
    return {k: np.concatenate(v) for k, v in out.items()}


def penetration(sdf, X_WP: np.ndarray, joints: np.ndarray) -> dict[str, float]:
    """How deep (m, >= 0) each hand part's collision box lies inside the shape of ``sdf`` with the
    palm at ``X_WP`` and the hand at ``joints``: 0 where it is outside."""
    parts = hand_part_points(joints)
    names = list(parts)
    counts = [len(parts[n]) for n in names]
    p_P = np.concatenate([parts[n] for n in names])
    p_W = p_P @ X_WP[:3, :3].T + X_WP[:3, 3]
    dist, _ = sdf.query(p_W[None].astype(np.float32))
    dist = dist.numpy()[0]
    out, start = {}, 0
    for n, k in zip(names, counts):
        out[n] = float(max(0.0, -dist[start:start + k].min()))
        start += k
    return out
