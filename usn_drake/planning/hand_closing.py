"""How the three flexion motors close: one rule for the trial's hand schedule and the rollouts.

The planner's closure stops each finger where it touches the planned shape (``Grasp.joints``).
Two timings of the close, chosen by ``trial.finger_timing``:

- ``same_speed``: every motor ramps from open to ``finger_close_angle`` over the close duration;
  the finger with the least way to go touches first and pushes the free object towards the
  others before they arrive.
- ``together``: every motor reaches its own planned contact angle at the same moment
  (``ARRIVAL_FRACTION`` of the close duration), so the object is touched on all sides at once;
  the motors then go on to ``finger_close_angle``: the squeeze, whose torque the driver's
  ``grip_torque`` caps as the real hand's breakaway clutch and motor current limit do.

The schedule is part of the planned motion (``GraspMotion.hand``), so the hardware path plays
the same closing as the simulation.
"""

from __future__ import annotations

import numpy as np

from usn_drake.robots import barrett as bh

FINGER_TIMINGS = ("same_speed", "together")
ARRIVAL_FRACTION = 0.6        # of the close duration: when ``together`` brings every finger to its contact


def contact_motors(joints: np.ndarray) -> np.ndarray:
    """Flexion motor angles (3) at a grasp's planned contacts, from its 7 joints (spread, then
    proximal and distal of fingers 1-3). A proximal link that stalled leaves the motor turning the
    distal (breakaway), so the motor is the larger of the proximal angle and the one the distal
    coupling needs."""
    joints = np.asarray(joints, float)
    proximal, distal = joints[1::2][:3], joints[2::2][:3]
    coupled = (distal - bh.DISTAL_COUPLING_OFFSET) / bh.DISTAL_COUPLING_RATIO
    return np.maximum(proximal, coupled)


def closing_knots(timing: str, close_duration: float, close_angle: float,
                  contacts: np.ndarray | None = None) -> list[tuple[float, np.ndarray]]:
    """(seconds after the close starts, three motor angles) knots of the close, linear between.

    ``contacts``: the grasp's planned contact motor angles (``contact_motors``); ``together``
    needs them, ``same_speed`` ignores them."""
    if timing not in FINGER_TIMINGS:
        raise ValueError(f"finger timing must be one of {', '.join(FINGER_TIMINGS)}, got {timing!r}")
    open_, closed = np.zeros(3), np.full(3, float(close_angle))
    if timing == "same_speed":
        return [(0.0, open_), (float(close_duration), closed)]
    if contacts is None:
        raise ValueError("finger timing 'together' needs the grasp's planned contact angles")
    arrive = np.clip(np.asarray(contacts, float), 0.0, close_angle)
    return [(0.0, open_), (ARRIVAL_FRACTION * close_duration, arrive), (float(close_duration), closed)]


def motors_at(knots: list[tuple[float, np.ndarray]], t: float) -> np.ndarray:
    """The three motor angles ``t`` seconds after the close starts (held after the last knot)."""
    times = [k[0] for k in knots]
    values = np.array([k[1] for k in knots])
    return np.array([np.interp(t, times, values[:, i]) for i in range(3)])
