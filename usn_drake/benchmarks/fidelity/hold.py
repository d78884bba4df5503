"""The hold test: from the closed grasp, a load on the object's centre of mass along each world
axis in turn; held when the object stays within ``HOLD_TOLERANCE`` of where it was held."""

from __future__ import annotations

import numpy as np

from usn_drake.benchmarks.fidelity.hand_scene import HandSim
from usn_drake.benchmarks.fidelity.settings import (
    GRAVITY,
    HOLD_CHECK_EVERY,
    HOLD_DIRECTIONS,
    HOLD_DURATION,
    HOLD_SETTLED_AFTER,
    HOLD_TOLERANCE,
)


def hold_test(sim: HandSim, closed, t_closed: float, held_at: np.ndarray,
              load_g: float) -> tuple[bool, str | None, dict[str, float], float]:
    """One hold test from the closed state ``closed`` (a ``HandSim.snapshot`` at ``t_closed``, the
    object's centre of mass at ``held_at``): ``load_g`` times the object's weight along each
    direction in turn. Returns (held, the direction that failed, shift per direction, sim time)."""
    load = sim.scene.body.default_mass() * GRAVITY * load_g
    shifts, used = {}, 0.0
    for name, d in HOLD_DIRECTIONS.items():
        sim.restart(closed, load * np.asarray(d, float))
        shift, t = 0.0, t_closed
        while t < t_closed + HOLD_DURATION - 1e-9:
            t = min(t + HOLD_CHECK_EVERY, t_closed + HOLD_DURATION)
            sim.advance_to(t)
            shift = max(shift, float(np.linalg.norm(sim.com_W() - held_at)))
            if shift > HOLD_TOLERANCE:
                break
            speed = sim.object_speed()
            if t - t_closed >= HOLD_SETTLED_AFTER and shift + speed * HOLD_DURATION < HOLD_TOLERANCE / 2:
                break  # at rest under a constant load: it stays (see HOLD_SETTLED_AFTER)
        used += t - t_closed
        shifts[name] = shift
        if shift > HOLD_TOLERANCE:
            return False, name, shifts, used
    return True, None, shifts, used
