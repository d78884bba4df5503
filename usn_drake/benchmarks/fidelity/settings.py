"""The fidelity benchmark's fixed choices: the objects, the hold test and its tolerances, the
targets, and the names of the hand's parts; with the checks of the loads and moduli asked for."""

from __future__ import annotations

import numpy as np

from usn_drake.grasping.closure import LINKS
from usn_drake.grasping.hand_model import FINGERS

DEFAULT_OBJECTS = ("003_cracker_box", "005_tomato_soup_can", "006_mustard_bottle", "025_mug",
                   "010_potted_meat_can")
DEFAULT_POSES = 20
HOLD_DIRECTIONS = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0),
                   "+z": (0, 0, 1), "-z": (0, 0, -1)}
GRAVITY = 9.81               # m/s^2: the hold test's load, along each direction in turn
# Loads (multiples of the object's weight) of the hold test: ``held`` is the first's (1 g);
# larger ones ask how much each grasp holds, which force closure should predict better.
HOLD_LOADS = (1.0,)
HOLD_DURATION = 0.5          # s per direction
TORSION_RADII = (0.003, 0.006, 0.01)   # m: soft-finger patch radii the hold prediction is also tried with
HOLD_TOLERANCE = 0.01        # m: the object's centre of mass may move this far and count as held
HOLD_CHECK_EVERY = 0.05      # s: a direction stops as soon as the object has left
RELEASE_SETTLE = 0.2         # s: ``still``: the freed object settles in the grip before the hold test
# A direction also stops early once the object is at rest: after HOLD_SETTLED_AFTER, when its
# shift plus its speed times a whole HOLD_DURATION is still under half the tolerance, a constant
# load cannot take it past the tolerance in the time left (a held object only creeps, < 1 mm/s).
HOLD_SETTLED_AFTER = 0.15    # s
FIRST_TOUCH_EVERY = 0.01     # s: contact checks while closing, for the angles at first touch
PUSHED_AWAY = 0.01           # m: the object moving more than this while the fingers close is "pushed away"
CONTACT_FORCE_MIN = 1e-3     # N: a Drake contact lighter than this is no touch
SINK_REPORTED = 0.001        # m: a hand part this deep in the object at the planned pose is named
# What the planner's closure should match in Drake.
TARGET_JOINT_ERROR_DEG = 3.0
TARGET_LINK_AGREEMENT = 0.90
TARGET_CLOSURE_AGREEMENT = 0.85
# How the object may move while the fingers close (``DrakeHandJudge``); the hold test always frees it.
OBJECT_MOTIONS = ("free", "still", "welded")
JOINT_NAMES = tuple(f"f{f}_{part}" for f in FINGERS for part in ("proximal", "distal"))
HAND_PARTS = LINKS + tuple(f"f{f}_knuckle" for f in (1, 2))


def body_part(body_name: str) -> str | None:
    """The planner's link name (or a knuckle) of a hand body; None for other bodies."""
    if body_name == "bh_base":
        return "palm"
    if body_name.startswith("bh_finger"):
        return f"f{body_name[len('bh_finger')]}_{body_name.rsplit('_', 1)[1]}"
    return None


def check_hold_loads(loads) -> tuple[float, ...]:
    """The hold test's loads (g): finite, positive and strictly increasing, at least one."""
    loads = tuple(float(g) for g in loads)
    if not loads or not all(np.isfinite(g) and g > 0 for g in loads) or any(b <= a for a, b in zip(loads, loads[1:])):
        raise ValueError(f"hold loads must be one or more finite positive multiples of g in increasing order, got "
                         f"{', '.join(map(str, loads)) or 'none'}")
    if len({f"{g:g}" for g in loads}) < len(loads):    # the JSON's keys would collide
        raise ValueError(f"hold loads {', '.join(map(str, loads))} are too close to tell apart in the results")
    return loads


def check_object_modulus(modulus: float) -> None:
    """The range scenarios accept for ``object.hydroelastic_modulus``."""
    from usn_drake.data.object_model import OBJECT_MODULUS_RANGE

    lo, hi = OBJECT_MODULUS_RANGE
    if not np.isfinite(modulus) or not lo <= modulus <= hi:
        raise ValueError(f"object modulus must be between {lo:g} and {hi:g} Pa, not {modulus!r}")
