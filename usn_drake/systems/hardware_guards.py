"""Guards on the hardware path: a robot that falls silent or reports nonsense stops the run,
and no command ever asks for a jump.

``StatusWatch`` looks at every status message the hardware interface receives,
each command period. A status whose timestamp (``utime``, the robot's clock)
has not moved for ``timeout`` seconds of the diagram's time (wall-clock time on
hardware: it runs in real time), or whose joints are not finite, raises
``HardwareFault`` naming the channel (``timeout``: the driver's
``status_timeout`` in the scenario). The run stops there, and with it the
command stream, so the robot's own driver holds it (Drake's Franka driver
takes a command older than 50 ms as expired).

``CommandLimiter`` sits between the arm's command input and the message sent:
each command is kept within ``velocity_limits x horizon`` of the last measured
position, joint by joint, so a command stream that runs ahead of the robot (a
robot that stopped, a status that lags, a bug upstream) asks for at most one
step at the joints' top speeds.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from usn_drake.errors import HardwareFault

STATUS_TIMEOUT = 0.25     # s without a new status: the robot has stopped answering
LIMIT_HORIZON = 0.05      # s: a command is at most this long a move at the top speeds from the measured


class StatusWatch(LeafSystem):
    """One abstract input per watched status channel (``watch`` names it and gives its message
    type and a function from the message to its joint positions); no outputs. Checks every
    ``period`` seconds."""

    def __init__(self, period: float):
        super().__init__()
        self._watched: list[tuple[str, object, float]] = []     # (channel, joints of a message, timeout)
        self._seen = self.DeclareAbstractState(AbstractValue.Make({}))   # channel -> (utime, time it came)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._check)

    def watch(self, channel: str, message_type, joints, timeout: float = STATUS_TIMEOUT) -> object:
        """Add an input for ``channel``'s messages; ``joints(msg)`` -> its joint positions;
        ``timeout``: seconds its ``utime`` may stand still."""
        port = self.DeclareAbstractInputPort(channel, AbstractValue.Make(message_type()))
        self._watched.append((channel, joints, float(timeout)))
        return port

    def _check(self, context, state):
        seen = dict(context.get_abstract_state(self._seen).get_value())
        now = context.get_time()
        for i, (channel, joints, timeout) in enumerate(self._watched):
            msg = self.get_input_port(i).Eval(context)
            utime = int(msg.utime)
            q = np.asarray(joints(msg), float)
            if not np.all(np.isfinite(q)):
                raise HardwareFault(f"{channel}: the robot reports joints that are not finite ({q.tolist()}); "
                                    "the run stopped, and with it the commands")
            last = seen.get(channel)
            if last is None or last[0] != utime:
                seen[channel] = (utime, now)
            elif now - last[1] > timeout:
                raise HardwareFault(f"{channel}: no new status for {now - last[1]:.2f} s (the robot's clock "
                                    f"stands at utime {utime}): the robot stopped answering; the run stopped, "
                                    "and with it the commands")
        state.get_mutable_abstract_state(self._seen).set_value(seen)
        return EventStatus.Succeeded()


class CommandLimiter(LeafSystem):
    """Inputs ``command`` and ``measured`` (n joint positions each); output ``limited``: the
    command, each joint kept within ``velocity_limits * horizon`` of the measured position."""

    def __init__(self, velocity_limits: np.ndarray, horizon: float = LIMIT_HORIZON):
        super().__init__()
        self._step = np.asarray(velocity_limits, float) * float(horizon)
        if self._step.ndim != 1 or not np.all(self._step > 0):
            raise ValueError(f"velocity limits must be positive, got {np.asarray(velocity_limits).tolist()}")
        n = len(self._step)
        self._command = self.DeclareVectorInputPort("command", n)
        self._measured = self.DeclareVectorInputPort("measured", n)
        self.DeclareVectorOutputPort("limited", n, self._calc)

    def _calc(self, context, output: BasicVector) -> None:
        q, command = self._measured.Eval(context), self._command.Eval(context)
        step = command - q
        # a command within reach goes out as it is, to the bit
        output.SetFromVector(np.where(np.abs(step) <= self._step, command,
                                      q + np.clip(step, -self._step, self._step)))
