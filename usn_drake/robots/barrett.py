"""Barrett BH8-282 hand: published dimensions and closed-form fingertip kinematics.

Palm frame P: origin at the centre of the palm surface, +z the approach
direction (out of the palm), +y towards the fixed thumb (finger 3). Fingers 1
and 2 sit on the spread axes at x = -25 mm and x = +25 mm and point along -y at
zero spread; spread turns them apart (finger 1 towards -x, finger 2 towards
+x), so that at spread = pi/3 the three fingers are 120 degrees apart.

Each finger: the proximal joint lies ``KNUCKLE_TO_PROXIMAL`` out from its spread
axis (or from the palm centre, for the thumb); at zero flexion the proximal link
lies flat and points radially out; flexion lifts it towards +z and then over
the palm. The distal joint is driven by the same motor at about a third of the
proximal rate plus a fixed offset (``coupled_distal``); when the proximal link
stalls on contact the motor keeps turning the distal link (breakaway).

Dimensions: Barrett Technology BH8-series manual (Aw = 25 mm, A1 = 50 mm,
A2 = 70 mm, palm height Dw = 84 mm) and DESIGN.md (distal about 58 mm to the
tip, proximal range 0-140 degrees, distal coupling 1/3 plus 42 degrees).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SPREAD_AXIS_OFFSET = 0.025      # |x| of the spread axes of fingers 1 and 2 (Aw)
KNUCKLE_TO_PROXIMAL = 0.050     # spread axis to proximal joint (A1)
PROXIMAL_LENGTH = 0.070         # proximal joint to distal joint (A2)
DISTAL_LENGTH = 0.058           # distal joint to fingertip
PALM_HEIGHT = 0.084             # mount face to palm surface (Dw)
ADAPTER_THICKNESS = 0.015       # Panda flange to Barrett mount (adapter plate)
ADAPTER_YAW = -np.pi / 4        # same clocking as Franka's own hand on the flange

# Knuckles of fingers 1 and 2 (along the finger x across x height) and the thumb's fixed housing
# (palm x, palm y, height): centred on the palm face, so they stand half their height proud of it.
KNUCKLE_SIZE = (KNUCKLE_TO_PROXIMAL, 0.030, 0.020)
THUMB_HOUSING = (0.030, KNUCKLE_TO_PROXIMAL, 0.020)

SPREAD_RANGE = (0.0, np.pi)
PROXIMAL_RANGE = (0.0, np.deg2rad(140.0))
DISTAL_RANGE = (0.0, np.deg2rad(100.0))
DISTAL_COUPLING_RATIO = 1.0 / 3.0
DISTAL_COUPLING_OFFSET = np.deg2rad(42.0)

# Masses (kg): the real hand weighs about 1.2 kg.
PALM_MASS = 0.65
KNUCKLE_MASS = 0.05
PROXIMAL_MASS = 0.10
DISTAL_MASS = 0.05

FINGERS = (1, 2, 3)


@dataclass(frozen=True)
class FingerBase:
    """Where a finger's spread axis is on the palm and which way spread turns it."""

    x: float
    y: float
    # Direction of the finger at zero spread, as an angle about palm +z.
    heading: float
    # +1 / -1: sense in which spread turns the finger; 0 for the fixed thumb.
    spread_sign: float


FINGER_BASES: dict[int, FingerBase] = {
    1: FingerBase(-SPREAD_AXIS_OFFSET, 0.0, -np.pi / 2, -1.0),
    2: FingerBase(+SPREAD_AXIS_OFFSET, 0.0, -np.pi / 2, +1.0),
    3: FingerBase(0.0, 0.0, +np.pi / 2, 0.0),
}


def coupled_distal(proximal: np.ndarray | float) -> np.ndarray | float:
    """Distal joint angle the coupling mechanism gives for a free (unstalled) finger."""
    return DISTAL_COUPLING_RATIO * np.asarray(proximal) + DISTAL_COUPLING_OFFSET


def finger_heading(finger: int, spread: float) -> float:
    base = FINGER_BASES[finger]
    return base.heading + base.spread_sign * spread


def fingertip_positions(spread: float, proximal: np.ndarray, distal: np.ndarray) -> np.ndarray:
    """Fingertip positions (3x3, one row per finger) in the palm frame.

    ``proximal`` and ``distal`` are the three fingers' joint angles; ``distal``
    is relative to the proximal link.
    """
    out = np.zeros((3, 3))
    for i, finger in enumerate(FINGERS):
        base = FINGER_BASES[finger]
        phi = finger_heading(finger, spread)
        radial = np.array([np.cos(phi), np.sin(phi), 0.0])
        up = np.array([0.0, 0.0, 1.0])
        knuckle = np.array([base.x, base.y, 0.0]) + KNUCKLE_TO_PROXIMAL * radial
        a, b = proximal[i], proximal[i] + distal[i]
        joint3 = knuckle + PROXIMAL_LENGTH * (np.cos(a) * radial + np.sin(a) * up)
        out[i] = joint3 + DISTAL_LENGTH * (np.cos(b) * radial + np.sin(b) * up)
    return out
