"""Does the hand stay clear of the table? The lowest point of the Barrett hand, exactly.

A grasp planned on the shape alone may put the palm or a closing finger
through the table the object stands on. Each collision geometry of the hand
model (``models/barrett/bh282.sdf`` via ``hand_model``: the palm box, the base
cylinder, the knuckles and every finger link) is convex, so its lowest point
along a direction ``u`` is found in closed form, with no sampling:

- a box with centre c, axes R_i and half extents h_i: ``c.u - sum_i h_i |R_i.u|``
  (the lowest of its 8 corners);
- a cylinder with centre c, axis a, radius r and length l:
  ``c.u - l/2 |a.u| - r |a x u|`` (the lowest point of its rim).

The hand's lowest point is the smallest of these. A grasp is executed as: the
open hand (spread set, flexions 0) at the pre-grasp pose, a straight
translation along the approach to the contact pose, then the fingers close.
Height is linear along a translation, so the way in is lowest at one of its
two ends; checking the open hand at both ends and the closed hand at contact
covers the whole motion.

With ``fingertips_on_table`` (for every grasp, or grasp by grasp: the selector allows it for
stand-off grasps only) the closed hand's distal links may go below the table top by up to
``FINGERTIP_DEPTH``: a flat object is only reached by
fingertips that land on the table and slide along it while they close (the
kinematic closure passes through the table; in Drake, or on the robot, the
torque-limited finger stalls on the table and its distal link curls in). The
palm, the base, the knuckles and the proximal links, and the whole open hand
on the way in, keep the clearance as before.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usn_drake.grasping.hand_model import FINGERS, BarrettHandModel, default_hand, finger_link_poses

N_JOINTS = 7   # spread, then proximal and distal of fingers 1, 2, 3 (grasp.JOINT_NAMES)
REASONS = ("pregrasp_below_table", "approach_below_table", "closed_hand_below_table")
FINGERTIP_LINKS = tuple(f"bh_finger{f}_distal" for f in FINGERS)
FINGERTIP_DEPTH = 0.02   # m: how far below the table top a closing fingertip may pass (it stalls there)


def _link_poses(hand: BarrettHandModel, joints: np.ndarray) -> dict[str, np.ndarray]:
    """Every link's pose in the palm frame, (C, 4, 4), for joints (C, 7)."""
    C = len(joints)
    poses = {}
    for f in FINGERS:
        poses.update(finger_link_poses(hand, f, joints[:, 0], joints[:, 2 * f - 1], joints[:, 2 * f]))
    for name, X in hand.X_P0.items():
        if name not in poses:
            if name in hand.parent_joint:
                raise ValueError(f"hand link {name!r} moves with a joint that is not in the 7 hand joints")
            poses[name] = np.broadcast_to(X, (C, 4, 4))
    return poses


def hand_lowest_height(X_WP, joints, up=(0.0, 0.0, 1.0), hand: BarrettHandModel | None = None,
                       links=None) -> np.ndarray:
    """Height along ``up`` of the hand's lowest point, for C hand configurations.

    X_WP : (C, 4, 4) or (4, 4) float, palm poses in the world
    joints : (C, 7) or (7,) float, [spread, f1_proximal, f1_distal, f2_proximal, f2_distal,
        f3_proximal, f3_distal] (a single pose or a single joint vector is used for every C)
    up : (3,) float, the direction heights are measured along (normalised here)
    links : only these links' geometry (link names; None: the whole hand)
    Returns (C,) float, or a 0-d array when both inputs are single.
    """
    hand = hand or default_hand()
    X_WP, joints = np.asarray(X_WP, float), np.asarray(joints, float)
    single = X_WP.ndim == 2 and joints.ndim == 1
    if X_WP.shape[-2:] != (4, 4) or X_WP.ndim not in (2, 3):
        raise ValueError(f"X_WP must be (C, 4, 4) or (4, 4), got {X_WP.shape}")
    if joints.shape[-1] != N_JOINTS or joints.ndim not in (1, 2):
        raise ValueError(f"joints must be (C, {N_JOINTS}) or ({N_JOINTS},), got {joints.shape}")
    X_WP, joints = X_WP.reshape(-1, 4, 4), joints.reshape(-1, N_JOINTS)
    C = max(len(X_WP), len(joints))
    if len(X_WP) not in (1, C) or len(joints) not in (1, C):
        raise ValueError(f"{len(X_WP)} palm poses but {len(joints)} joint vectors")
    X_WP, joints = np.broadcast_to(X_WP, (C, 4, 4)), np.broadcast_to(joints, (C, N_JOINTS))
    u = np.asarray(up, float)
    u = u / np.linalg.norm(u)

    poses = _link_poses(hand, joints)
    lowest = np.full(C, np.inf)
    for box in hand.boxes:
        if links is not None and box.link not in links:
            continue
        X = X_WP @ poses[box.link] @ box.X_LB
        reach = np.abs(np.einsum("cij,i->cj", X[:, :3, :3], u)) @ (box.size / 2)   # sum_i h_i |R_i . u|
        lowest = np.minimum(lowest, X[:, :3, 3] @ u - reach)
    for cyl in hand.cylinders:
        if links is not None and cyl.link not in links:
            continue
        X = X_WP @ poses[cyl.link] @ cyl.X_LC
        a = X[:, :3, 2]
        reach = cyl.length / 2 * np.abs(a @ u) + cyl.radius * np.linalg.norm(np.cross(a, u), axis=1)
        lowest = np.minimum(lowest, X[:, :3, 3] @ u - reach)
    return lowest.reshape(()) if single else lowest


@dataclass
class ClearanceResult:
    ok: np.ndarray             # (C,) bool: the whole motion stays ``clearance`` above the table
    reason: list[str | None]   # (C,) the first check that failed (REASONS), None where ok
    lowest: np.ndarray         # (C,) float: the lowest height the hand reaches (world z), over the whole motion


def open_hand_joints(spread: np.ndarray) -> np.ndarray:
    """(C, 7) joints of the open hand as the driver holds it: flexion motors at 0, so each
    proximal link at 0 and each distal link at the coupling's fixed offset (42 deg)."""
    from usn_drake.robots.barrett import coupled_distal

    spread = np.asarray(spread, float).reshape(-1)
    q = np.zeros((len(spread), N_JOINTS))
    q[:, 0] = spread
    q[:, [2, 4, 6]] = coupled_distal(0.0)
    return q


def check_table_clearance(X_WP, joints, spread, table_z: float, clearance: float, pregrasp_distance: float,
                          hand: BarrettHandModel | None = None, fingertips_on_table: bool | np.ndarray = False
                          ) -> ClearanceResult:
    """Whether C grasps keep the hand ``clearance`` above a table at height ``table_z`` (world z up).

    X_WP : (C, 4, 4) or (4, 4), palm poses at contact (+z = approach)
    joints : (C, 7) or (7,), the closed hand at contact (grasp.JOINT_NAMES order)
    spread : (C,) or float, the spread of the open hand on the way in
    pregrasp_distance : how far back along the approach the pre-grasp pose is (m)

    Checked in the order of execution: the open hand (``open_hand_joints``) at the
    pre-grasp pose, then at the contact pose (the straight way in is lowest at
    one of those ends), then the closed hand at the contact pose (with
    ``fingertips_on_table``, for every grasp or (C,) grasp by grasp: its distal links only down to
    ``FINGERTIP_DEPTH`` below the table top, the rest of it clear).
    """
    X = np.asarray(X_WP, float).reshape(-1, 4, 4)
    q = np.asarray(joints, float).reshape(-1, N_JOINTS)
    C = max(len(X), len(q))
    X, q = np.broadcast_to(X, (C, 4, 4)), np.broadcast_to(q, (C, N_JOINTS))
    open_q = open_hand_joints(np.broadcast_to(np.asarray(spread, float).reshape(-1), (C,)))
    X_pre = X.copy()
    X_pre[:, :3, 3] -= pregrasp_distance * X[:, :3, 2]
    up = np.array([0.0, 0.0, 1.0])
    closed = whole_closed = hand_lowest_height(X, q, up, hand)
    tips_allowed = np.broadcast_to(np.asarray(fingertips_on_table, bool), (C,))
    if tips_allowed.any():
        hand = hand or default_hand()
        rigid = {b.link for b in hand.boxes} | {c.link for c in hand.cylinders}
        tips_lowest = hand_lowest_height(X, q, up, hand, links=FINGERTIP_LINKS)
        rest_lowest = hand_lowest_height(X, q, up, hand, links=rigid - set(FINGERTIP_LINKS))
        # The tips may sink FINGERTIP_DEPTH below the top; shift their height so one threshold serves.
        closed = np.where(tips_allowed, np.minimum(rest_lowest, tips_lowest + FINGERTIP_DEPTH + clearance), closed)
    heights = np.stack([hand_lowest_height(X_pre, open_q, up, hand), hand_lowest_height(X, open_q, up, hand),
                        closed])           # 3 x C, in REASONS order
    failed = heights < table_z + clearance
    first = np.argmax(failed, axis=0)
    ok = ~failed.any(axis=0)
    reason = [None if ok[c] else REASONS[first[c]] for c in range(C)]
    return ClearanceResult(ok, reason, np.minimum(heights[:2].min(axis=0), whole_closed))
