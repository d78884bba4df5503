"""The closing rule the trial's hand schedule and the rollouts share (no Drake)."""

import numpy as np
import pytest

from usn_drake.planning.hand_closing import ARRIVAL_FRACTION, closing_knots, contact_motors, motors_at
from usn_drake.robots import barrett as bh


def test_contact_motor_is_the_proximal_angle_or_what_the_distal_needs():
    free = 0.9                                   # an unstalled finger: distal on its coupling
    stalled_at, motor = 0.5, 1.4                 # stalled proximal, the motor turned the distal on
    joints = np.array([0.3, free, bh.coupled_distal(free), stalled_at, bh.coupled_distal(motor), 0.0,
                       bh.DISTAL_COUPLING_OFFSET])
    assert contact_motors(joints) == pytest.approx([free, motor, 0.0])


def test_same_speed_ramps_every_motor_alike():
    knots = closing_knots("same_speed", 1.0, 2.2)
    assert motors_at(knots, 0.5) == pytest.approx([1.1, 1.1, 1.1])
    assert motors_at(knots, 5.0) == pytest.approx([2.2, 2.2, 2.2])


def test_together_brings_each_finger_to_its_contact_at_one_moment_then_squeezes():
    contacts = np.array([0.3, 1.2, 0.8])
    knots = closing_knots("together", 2.0, 2.2, contacts)
    arrive = ARRIVAL_FRACTION * 2.0
    assert motors_at(knots, arrive) == pytest.approx(contacts)
    assert motors_at(knots, arrive / 2) == pytest.approx(contacts / 2)    # each at its own speed
    assert motors_at(knots, 2.0) == pytest.approx([2.2, 2.2, 2.2])        # the squeeze: on past contact
    assert np.all(np.diff([motors_at(knots, t) for t in np.linspace(0, 2, 21)], axis=0) >= 0)
    # A contact beyond the close angle is clipped to it.
    assert motors_at(closing_knots("together", 1.0, 1.0, np.array([1.5, 0.2, 0.2])), 1.0)[0] == 1.0


def test_together_needs_contacts_and_timings_are_named():
    with pytest.raises(ValueError, match="contact angles"):
        closing_knots("together", 1.0, 2.2)
    with pytest.raises(ValueError, match="same_speed, together"):
        closing_knots("fast", 1.0, 2.2)
