"""Franka Emika Panda: published kinematic, limit and inertial parameters.

The numbers are Franka's published modified (Craig) Denavit–Hartenberg table,
the joint limits of the Panda datasheet and the identified inertial parameters
of Gaz et al. (RA-L 2019). They are the single source for ``models/panda`` (see
``usn_drake.robots.model_writer``) and for the plain-numpy forward kinematics
used to check what Drake parses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DHJoint:
    """One row of the modified DH table: frame i from frame i-1 is
    RotX(alpha) · TransX(a) · TransZ(d) · RotZ(theta)."""

    a: float
    d: float
    alpha: float


@dataclass(frozen=True)
class JointLimits:
    lower: float
    upper: float
    velocity: float
    effort: float


@dataclass(frozen=True)
class LinkInertia:
    """Mass (kg), centre of mass and inertia about it, in the link frame."""

    mass: float
    com: tuple[float, float, float]
    # (ixx, ixy, ixz, iyy, iyz, izz)
    inertia: tuple[float, float, float, float, float, float]


PANDA_DH: tuple[DHJoint, ...] = (
    DHJoint(0.0, 0.333, 0.0),
    DHJoint(0.0, 0.0, -np.pi / 2),
    DHJoint(0.0, 0.316, np.pi / 2),
    DHJoint(0.0825, 0.0, np.pi / 2),
    DHJoint(-0.0825, 0.384, -np.pi / 2),
    DHJoint(0.0, 0.0, np.pi / 2),
    DHJoint(0.088, 0.0, np.pi / 2),
)
# The flange frame: 0.107 m along joint 7's axis, no rotation.
PANDA_FLANGE = DHJoint(0.0, 0.107, 0.0)

PANDA_LIMITS: tuple[JointLimits, ...] = (
    JointLimits(-2.8973, 2.8973, 2.1750, 87.0),
    JointLimits(-1.7628, 1.7628, 2.1750, 87.0),
    JointLimits(-2.8973, 2.8973, 2.1750, 87.0),
    JointLimits(-3.0718, -0.0698, 2.1750, 87.0),
    JointLimits(-2.8973, 2.8973, 2.6100, 12.0),
    JointLimits(-0.0175, 3.7525, 2.6100, 12.0),
    JointLimits(-2.8973, 2.8973, 2.6100, 12.0),
)

# Gaz et al. 2019, as published with franka_description (link1..link7).
PANDA_INERTIA: tuple[LinkInertia, ...] = (
    LinkInertia(4.970684, (3.875e-3, 2.081e-3, -4.762e-2),
                (7.0337e-1, -1.39e-4, 6.772e-3, 7.0661e-1, 1.9169e-2, 9.117e-3)),
    LinkInertia(0.646926, (-3.141e-3, -2.872e-2, 3.495e-3),
                (7.962e-3, -3.925e-3, 1.0254e-2, 2.811e-2, 7.04e-4, 2.5995e-2)),
    LinkInertia(3.228604, (2.7518e-2, 3.9252e-2, -6.6502e-2),
                (3.7242e-2, -4.761e-3, -1.1396e-2, 3.6155e-2, -1.2805e-2, 1.083e-2)),
    LinkInertia(3.587895, (-5.317e-2, 1.04419e-1, 2.7454e-2),
                (2.5853e-2, 7.796e-3, -1.332e-3, 1.9552e-2, 8.641e-3, 2.8323e-2)),
    LinkInertia(1.225946, (-1.1953e-2, 4.1065e-2, -3.8437e-2),
                (3.5549e-2, -2.117e-3, -4.037e-3, 2.9474e-2, 2.29e-4, 8.627e-3)),
    LinkInertia(1.666555, (6.0149e-2, -1.4117e-2, -1.0517e-2),
                (1.964e-3, 1.09e-4, -1.158e-3, 4.354e-3, 3.41e-4, 5.433e-3)),
    LinkInertia(0.735522, (1.0517e-2, -4.252e-3, 6.1597e-2),
                (1.2516e-2, -4.28e-4, -1.196e-3, 1.0027e-2, -7.41e-4, 4.815e-3)),
)
# The base is welded to the table; its inertia only matters for display.
PANDA_BASE_INERTIA = LinkInertia(0.629769, (-4.1018e-2, -1.4e-4, 4.9974e-2),
                                 (3.15e-3, 8.2904e-7, 1.5e-4, 3.88e-3, 8.2299e-6, 4.285e-3))

# The usual "ready" pose: elbow up, flange pointing down.
PANDA_HOME = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])


def dh_transform(joint: DHJoint, theta: float) -> np.ndarray:
    """4x4 pose of frame i in frame i-1 under the modified DH convention."""
    ca, sa = np.cos(joint.alpha), np.sin(joint.alpha)
    ct, st = np.cos(theta), np.sin(theta)
    return np.array([
        [ct, -st, 0.0, joint.a],
        [st * ca, ct * ca, -sa, -joint.d * sa],
        [st * sa, ct * sa, ca, joint.d * ca],
        [0.0, 0.0, 0.0, 1.0],
    ])


def panda_forward_kinematics(q: np.ndarray) -> list[np.ndarray]:
    """Poses of link1..link7 and the flange in the base frame (8 matrices)."""
    q = np.asarray(q, dtype=float)
    if q.shape != (7,):
        raise ValueError(f"Panda configuration must have 7 values, got shape {q.shape}")
    poses = []
    X = np.eye(4)
    for joint, theta in zip(PANDA_DH, q):
        X = X @ dh_transform(joint, theta)
        poses.append(X)
    poses.append(X @ dh_transform(PANDA_FLANGE, 0.0))
    return poses
