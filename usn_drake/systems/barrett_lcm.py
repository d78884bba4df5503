"""The Barrett BH8-282 over LCM: the two systems that turn its own messages into the
station's ports.

The messages are ``lcmtypes.lcmt_barrett_command`` (station -> hand driver, on
``BARRETT_COMMAND``) and ``lcmtypes.lcmt_barrett_status`` (hand driver ->
station, on ``BARRETT_STATUS``), defined with every field's unit in
``usn_drake/lcmtypes/*.lcm`` and generated into Python by lcm-gen.

The station commands position mode: the four motor angles of its
``barrett.command`` input (spread, then the flexion motors of fingers 1, 2, 3),
no speed limit of its own (0: the driver's) and, on each flexion motor, the
scenario's grip torque as the torque limit, the squeeze the simulated hand
gives. The status's joints become ``barrett.state_measured`` (the eight hand
joints' positions, then their velocities: 16 values), the vector the simulated
hand reports; its motor torques are ``torque_measured``.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from usn_drake.lcmtypes import lcmt_barrett_command, lcmt_barrett_status

BARRETT_COMMAND_CHANNEL = "BARRETT_COMMAND"
BARRETT_STATUS_CHANNEL = "BARRETT_STATUS"
BARRETT_NUM_MOTORS = 4  # spread, finger1, finger2, finger3
BARRETT_MOTORS = ("spread", "finger1", "finger2", "finger3")


def grip_torque_limits(grip_torque: float) -> np.ndarray:
    """(4,) torque limits of a position command: the driver's own on the spread (0), the grip on
    each flexion motor."""
    return np.array([0.0, grip_torque, grip_torque, grip_torque])


def barrett_command_message(position: np.ndarray, utime: int, torque_limit: np.ndarray | None = None
                            ) -> lcmt_barrett_command:
    """position : (4,) motor angles (rad) -> a position-mode command; ``torque_limit`` (4,) N m,
    None: the driver's own on every motor."""
    position = np.asarray(position, dtype=float).reshape(-1)
    if position.shape != (BARRETT_NUM_MOTORS,):
        raise ValueError(f"a Barrett command has {BARRETT_NUM_MOTORS} motor angles, got {position.shape[0]}")
    torque = np.zeros(BARRETT_NUM_MOTORS) if torque_limit is None else np.asarray(torque_limit, float).reshape(-1)
    if torque.shape != (BARRETT_NUM_MOTORS,) or np.any(torque < 0) or not np.all(np.isfinite(torque)):
        raise ValueError(f"torque limits must be {BARRETT_NUM_MOTORS} finite values >= 0, got {torque.tolist()}")
    msg = lcmt_barrett_command()
    msg.utime = int(utime)
    msg.control_mode = lcmt_barrett_command.MODE_POSITION
    msg.num_motors = BARRETT_NUM_MOTORS
    msg.position = [float(x) for x in position]
    msg.velocity = [0.0] * BARRETT_NUM_MOTORS
    msg.torque = [float(x) for x in torque]
    return msg


def barrett_status_message(joint_position, joint_velocity, motor_position, motor_torque, utime: int,
                           control_mode: int = lcmt_barrett_command.MODE_POSITION) -> lcmt_barrett_status:
    """The status a hand driver publishes: the model's joints (8) and the motors (4)."""
    msg = lcmt_barrett_status()
    msg.utime = int(utime)
    msg.joint_position = [float(x) for x in joint_position]
    msg.joint_velocity = [float(x) for x in joint_velocity]
    if len(msg.joint_position) != len(msg.joint_velocity):
        raise ValueError(f"{len(msg.joint_position)} joint positions but {len(msg.joint_velocity)} velocities")
    msg.num_joints = len(msg.joint_position)
    msg.motor_position = [float(x) for x in motor_position]
    msg.motor_torque = [float(x) for x in motor_torque]
    if len(msg.motor_position) != BARRETT_NUM_MOTORS or len(msg.motor_torque) != BARRETT_NUM_MOTORS:
        raise ValueError(f"a Barrett status has {BARRETT_NUM_MOTORS} motor positions and torques")
    msg.num_motors = BARRETT_NUM_MOTORS
    msg.control_mode = int(control_mode)
    return msg


def barrett_state_from_status(msg: lcmt_barrett_status, num_joints: int, channel: str = BARRETT_STATUS_CHANNEL
                              ) -> np.ndarray:
    """A BARRETT_STATUS message -> (2 * num_joints,) float: joint positions then velocities.

    Raises RuntimeError when no status has arrived yet (the default message has
    no joints), when the message's joint count is not the hand model's, or when
    a joint is not finite: a hand state is never made up.
    """
    if msg.num_joints == 0:
        raise RuntimeError(f"no lcmt_barrett_status received on {channel} yet; the hand's state is unknown "
                           "(initialize the Simulator: it waits for the first status)")
    if msg.num_joints != num_joints or len(msg.joint_position) != num_joints \
            or len(msg.joint_velocity) != num_joints:
        raise RuntimeError(f"{channel}: the status reports {msg.num_joints} joints, the hand model has "
                           f"{num_joints}")
    state = np.concatenate([np.asarray(msg.joint_position, dtype=float), np.asarray(msg.joint_velocity, dtype=float)])
    if not np.all(np.isfinite(state)):
        raise RuntimeError(f"{channel}: the status reports joints that are not finite: {state.tolist()}")
    return state


class BarrettCommandSender(LeafSystem):
    """``command`` (4: spread and three flexion motor angles, rad) -> ``lcmt_barrett_command``.

    Like Drake's PandaCommandSender it only makes the message; an
    LcmPublisherSystem sends it. ``grip_torque`` (N m): each flexion motor's
    torque limit (the scenario's ``BarrettDriver.grip_torque``).
    """

    def __init__(self, grip_torque: float):
        super().__init__()
        self._torque_limit = grip_torque_limits(grip_torque)
        barrett_command_message(np.zeros(BARRETT_NUM_MOTORS), 0, self._torque_limit)   # checks the limits now
        self.DeclareVectorInputPort("command", BARRETT_NUM_MOTORS)
        self.DeclareAbstractOutputPort("lcmt_barrett_command", lambda: AbstractValue.Make(lcmt_barrett_command()),
                                       self._calc)

    def _calc(self, context, output) -> None:
        utime = int(round(context.get_time() * 1e6))
        output.set_value(barrett_command_message(self.get_input_port(0).Eval(context), utime, self._torque_limit))


class BarrettStatusReceiver(LeafSystem):
    """``lcmt_barrett_status`` -> ``state_measured`` (2 n: the n hand joints' positions, then
    velocities) and ``torque_measured`` (4: the motors' torques, N m).

    ``joint_names`` lists the hand model's joints in plant order (the order the
    status must use); n is its length.
    """

    def __init__(self, joint_names: list[str], channel: str = BARRETT_STATUS_CHANNEL):
        super().__init__()
        self.joint_names = list(joint_names)
        self._channel = channel
        self.DeclareAbstractInputPort("lcmt_barrett_status", AbstractValue.Make(lcmt_barrett_status()))
        self.DeclareVectorOutputPort("state_measured", 2 * len(self.joint_names), self._calc_state)
        self.DeclareVectorOutputPort("torque_measured", BARRETT_NUM_MOTORS, self._calc_torque)

    def _calc_state(self, context, output: BasicVector) -> None:
        msg = self.get_input_port(0).Eval(context)
        output.SetFromVector(barrett_state_from_status(msg, len(self.joint_names), self._channel))

    def _calc_torque(self, context, output: BasicVector) -> None:
        msg = self.get_input_port(0).Eval(context)
        barrett_state_from_status(msg, len(self.joint_names), self._channel)
        if msg.num_motors != BARRETT_NUM_MOTORS or len(msg.motor_torque) != BARRETT_NUM_MOTORS:
            raise RuntimeError(f"{self._channel}: the status reports {msg.num_motors} motors, the hand has "
                               f"{BARRETT_NUM_MOTORS}")
        output.SetFromVector(np.asarray(msg.motor_torque, dtype=float))
