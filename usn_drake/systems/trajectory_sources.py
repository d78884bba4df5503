"""Trajectory sources: the trial plan in, the drivers' commands out.

Before a plan exists (and when planning failed) each source holds its initial
command; once the plan's start time comes, it plays the plan's arm trajectory
or hand schedule, and holds the last value after the end. Swapping the
simulated station for the hardware interface changes nothing here.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem


class _PlanPlayer(LeafSystem):
    def __init__(self, size: int, initial: np.ndarray, port_name: str):
        super().__init__()
        self._initial = np.asarray(initial, float)
        if self._initial.shape != (size,):
            raise ValueError(f"initial command must have {size} values, got {self._initial.shape}")
        self._plan = self.DeclareAbstractInputPort("plan", AbstractValue.Make(None))
        self.DeclareVectorOutputPort(port_name, size, self._calc)

    def _trajectory(self, motion):
        raise NotImplementedError

    def _calc(self, context, output) -> None:
        plan = self._plan.Eval(context)
        if plan is None or plan.motion is None or context.get_time() < plan.start_time:
            output.SetFromVector(self._initial)
            return
        trajectory = self._trajectory(plan.motion)
        t = min(context.get_time() - plan.start_time, trajectory.end_time())
        output.SetFromVector(trajectory.value(t).ravel())


class ArmTrajectorySource(_PlanPlayer):
    """Input ``plan`` (``TrialPlan``); output ``panda.position`` (7)."""

    def __init__(self, initial_position: np.ndarray):
        super().__init__(7, initial_position, "panda.position")

    def _trajectory(self, motion):
        return motion.arm


class HandScheduleSource(_PlanPlayer):
    """Input ``plan`` (``TrialPlan``); output ``barrett.command`` (4: spread, three flexion motors)."""

    def __init__(self, initial_command: np.ndarray):
        super().__init__(4, initial_command, "barrett.command")

    def _trajectory(self, motion):
        return motion.hand
