"""Trajectory sources: the trial plan in, the drivers' commands out.

Before a plan exists (and when planning failed) each source holds a command;
once the plan's start time comes, it plays the plan's arm trajectory or hand
schedule, and holds the last value after the end. Swapping the simulated
station for the hardware interface changes nothing here.

The arm holds where it was measured when the diagram started (latched at
initialisation): on a real Panda that stands anywhere, commanding the
scenario's ``initial_position`` instead would be a step. ``PlanPlayer`` is the
rule both sources follow; subclass it for another controller
(``build_trial(arm_source=...)``).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem


class PlanPlayer(LeafSystem):
    """Input ``plan`` (``TrialPlan``); output ``port_name`` (``size`` values): the command to hold
    until the plan's ``start_time`` (and for ever when there is no plan or planning failed), then
    ``trajectory(plan.motion)`` at ``now - start_time``, then its last value.

    The command held is ``initial`` or, with ``initial=None``, the input ``measured_port`` as it
    was when the simulator initialised (the discrete state ``held``, latched by an initialization
    event: ``Simulator.Initialize`` must run before the output is evaluated; until then ``held``
    is NaN and the output refuses, rather than command the arm to all zeros)."""

    def __init__(self, size: int, port_name: str, initial: np.ndarray | None = None,
                 measured_port: str | None = None):
        super().__init__()
        self._size = size
        self._plan = self.DeclareAbstractInputPort("plan", AbstractValue.Make(None))
        if initial is None:
            if measured_port is None:
                raise ValueError("a PlanPlayer holds either an initial command or a measured_port's first value")
            self._measured = self.DeclareVectorInputPort(measured_port, size)
            self._held = self.DeclareDiscreteState(np.full(size, np.nan))
            self.DeclareInitializationDiscreteUpdateEvent(self._latch)
        else:
            initial = np.asarray(initial, float)
            if initial.shape != (size,):
                raise ValueError(f"initial command must have {size} values, got {initial.shape}")
            self._measured, self._held = None, None
            self._initial = initial
        self.DeclareVectorOutputPort(port_name, size, self._calc)

    def trajectory(self, motion):
        """The plan's trajectory this source plays (a Drake trajectory of ``size`` values)."""
        raise NotImplementedError

    def held_command(self, context) -> np.ndarray:
        """What the source commands while there is no motion to play."""
        if self._held is None:
            return self._initial
        held = context.get_discrete_state(self._held).get_value()
        if np.isnan(held).any():
            raise RuntimeError(f"{self.get_name()}: no measured position latched yet; run Simulator.Initialize() "
                               "(its initialization event latches the input) before evaluating the command")
        return held

    def _latch(self, context, discrete_state) -> None:
        discrete_state.set_value(self._held, self._measured.Eval(context))

    def _calc(self, context, output) -> None:
        plan = self._plan.Eval(context)
        if plan is None or plan.motion is None or context.get_time() < plan.start_time:
            output.SetFromVector(self.held_command(context))
            return
        trajectory = self.trajectory(plan.motion)
        t = min(context.get_time() - plan.start_time, trajectory.end_time())
        output.SetFromVector(trajectory.value(t).ravel())


class ArmTrajectorySource(PlanPlayer):
    """Input ``plan`` (``TrialPlan``) and, unless an ``initial_position`` is given,
    ``<model>.position_measured`` (7: held from the start until the motion); output
    ``<model>.position`` (7), as the station names the arm's ports."""

    def __init__(self, initial_position: np.ndarray | None = None, model_name: str = "panda"):
        super().__init__(7, f"{model_name}.position", initial_position, f"{model_name}.position_measured")

    def trajectory(self, motion):
        return motion.arm


class HandScheduleSource(PlanPlayer):
    """Input ``plan`` (``TrialPlan``); output ``<model>.command`` (4: spread, three flexion motors).

    Until the motion it commands ``initial_command`` from the first step (the trial's: the
    scenario's ``initial_spread``, fingers open), not the hand's measured state: a real hand is
    driven there at once, so start it open."""

    def __init__(self, initial_command: np.ndarray, model_name: str = "barrett"):
        super().__init__(4, f"{model_name}.command", initial_command)

    def trajectory(self, motion):
        return motion.hand
