"""The Barrett's four motors driving the hand's joints in Drake.

The station's simulated hand driver and the rollouts' reduced scene both close the
fingers through this one mapping, so a rollout's grip is the trial's grip.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from usn_drake.robots import barrett as bh


class BarrettMotorsToDesiredState(LeafSystem):
    """Barrett command (spread, three flexion motor angles) -> plant desired state.

    Each flexion motor drives its proximal joint to the motor angle and its
    distal joint to the coupled angle of that motor angle. A proximal link that
    stalls on contact leaves its distal target moving with the motor: breakaway.
    ``actuated_joints`` lists the hand's actuated joint names in the plant's
    actuator order, which is the order of the desired-state port.
    """

    def __init__(self, actuated_joints: list[str]):
        super().__init__()
        self._joints = list(actuated_joints)
        self.DeclareVectorInputPort("command", 4)
        self.DeclareVectorOutputPort("desired_state", 2 * len(self._joints), self._calc)

    def joint_targets(self, command: np.ndarray) -> np.ndarray:
        spread, motors = float(command[0]), np.asarray(command[1:4], dtype=float)
        q = np.zeros(len(self._joints))
        for i, name in enumerate(self._joints):
            if name.endswith("_spread"):
                q[i] = spread
            else:
                finger = int(name[len("bh_finger")])
                motor = motors[finger - 1]
                q[i] = bh.coupled_distal(motor) if name.endswith("_distal_joint") else motor
        return q

    def _calc(self, context, output: BasicVector) -> None:
        q = self.joint_targets(self.get_input_port(0).Eval(context))
        output.SetFromVector(np.concatenate([q, np.zeros_like(q)]))
