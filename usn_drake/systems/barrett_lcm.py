"""The Barrett BH8-282 over LCM: its command and status messages, and the two systems
that turn them into the station's ports.

Drake has no Barrett message type. Drake's Allegro-hand pair fits a hand with
any number of joints and carries doubles only (so values travel exactly), so
the Barrett reuses it, with this layout:

``BARRETT_COMMAND``: ``drake.lcmt_allegro_command``, station -> hand driver::

    utime           int64     the station's time when sent, microseconds
    num_joints      4
    joint_position  double[4] motor angles, rad: [spread, finger1, finger2, finger3]
                              (exactly the station's ``barrett.command`` input)
    num_torques     0         (no torque control)
    joint_torque    double[0]

``BARRETT_STATUS``: ``drake.lcmt_allegro_status``, hand driver -> station::

    utime                     int64     the hand driver's clock, microseconds
    num_joints                8         the hand model's joints, in plant order:
                                        bh_finger1_spread, bh_finger1_proximal_joint,
                                        bh_finger1_distal_joint, bh_finger2_spread,
                                        bh_finger2_proximal_joint, bh_finger2_distal_joint,
                                        bh_finger3_proximal_joint, bh_finger3_distal_joint
    joint_position_measured   double[8] rad
    joint_velocity_estimated  double[8] rad/s
    joint_position_commanded  double[8] rad, the joint targets of the last command
                                        (informative; not read by the station)
    joint_torque_commanded    double[8] N m (informative; not read by the station)

The one spread motor drives both spread joints, so the driver reports its
angle twice. The status becomes the station's ``barrett.state_measured``
(positions then velocities, 16 values), the same vector the simulated hand
reports. Messages are serialised in Python (``LcmSubscriberSystem.Make`` and
``LcmPublisherSystem.Make`` with the default serializer).
"""

from __future__ import annotations

import numpy as np
from drake import lcmt_allegro_command, lcmt_allegro_status
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

BARRETT_COMMAND_CHANNEL = "BARRETT_COMMAND"
BARRETT_STATUS_CHANNEL = "BARRETT_STATUS"
BARRETT_NUM_MOTORS = 4  # spread, finger1, finger2, finger3


def barrett_command_message(command: np.ndarray, utime: int) -> lcmt_allegro_command:
    """command : (4,) float, motor angles (rad) -> the BARRETT_COMMAND message."""
    command = np.asarray(command, dtype=float).reshape(-1)
    if command.shape != (BARRETT_NUM_MOTORS,):
        raise ValueError(f"a Barrett command has {BARRETT_NUM_MOTORS} motor angles, got {command.shape[0]}")
    msg = lcmt_allegro_command()
    msg.utime = int(utime)
    msg.num_joints = BARRETT_NUM_MOTORS
    msg.joint_position = [float(x) for x in command]
    msg.num_torques = 0
    msg.joint_torque = []
    return msg


def barrett_state_from_status(msg: lcmt_allegro_status, num_joints: int, channel: str = BARRETT_STATUS_CHANNEL
                              ) -> np.ndarray:
    """A BARRETT_STATUS message -> (2 * num_joints,) float: joint positions then velocities.

    Raises RuntimeError when no status has arrived yet (the default message has
    no joints) or when the message's joint count is not the hand model's: a
    hand state is never made up.
    """
    if msg.num_joints == 0:
        raise RuntimeError(f"no lcmt_allegro_status received on {channel} yet; the hand's state is unknown "
                           "(initialize the Simulator: it waits for the first status)")
    if msg.num_joints != num_joints or len(msg.joint_position_measured) != num_joints \
            or len(msg.joint_velocity_estimated) != num_joints:
        raise RuntimeError(f"{channel}: the status reports {msg.num_joints} joints, the hand model has "
                           f"{num_joints}")
    return np.concatenate([np.asarray(msg.joint_position_measured, dtype=float),
                           np.asarray(msg.joint_velocity_estimated, dtype=float)])


class BarrettCommandSender(LeafSystem):
    """``command`` (4: spread and three flexion motor angles, rad) -> ``lcmt_allegro_command``.

    Like Drake's PandaCommandSender it only makes the message; an
    LcmPublisherSystem sends it.
    """

    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("command", BARRETT_NUM_MOTORS)
        self.DeclareAbstractOutputPort("lcmt_allegro_command", lambda: AbstractValue.Make(lcmt_allegro_command()),
                                       self._calc)

    def _calc(self, context, output) -> None:
        utime = int(round(context.get_time() * 1e6))
        output.set_value(barrett_command_message(self.get_input_port(0).Eval(context), utime))


class BarrettStatusReceiver(LeafSystem):
    """``lcmt_allegro_status`` -> ``state_measured`` (2 n: the n hand joints' positions, then velocities).

    ``joint_names`` lists the hand model's joints in plant order (the order the
    status must use); n is its length.
    """

    def __init__(self, joint_names: list[str], channel: str = BARRETT_STATUS_CHANNEL):
        super().__init__()
        self.joint_names = list(joint_names)
        self._channel = channel
        self.DeclareAbstractInputPort("lcmt_allegro_status", AbstractValue.Make(lcmt_allegro_status()))
        self.DeclareVectorOutputPort("state_measured", 2 * len(self.joint_names), self._calc)

    def _calc(self, context, output: BasicVector) -> None:
        msg = self.get_input_port(0).Eval(context)
        output.SetFromVector(barrett_state_from_status(msg, len(self.joint_names), self._channel))
