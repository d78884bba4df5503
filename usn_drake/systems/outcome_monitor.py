"""OutcomeMonitor: did the object stay in the hand through the whole test?

It watches the object's centre in the palm frame. When the fingers have
closed (the end of the ``close`` stage) that position becomes the reference;
afterwards, moving more than ``slip_tolerance`` from it is a slip and more than
``drop_distance`` means the object has left the hand, in whichever stage it
happens. An object that never rose with the hand was never grasped. It reads
ground-truth body poses, so it is a simulation-only system: on hardware a
person (or another sensor) judges the outcome.

Reasons: ``plan_failed``, ``never_grasped``, ``slipped`` (held, but moved more
than the tolerance), ``dropped_during_lift``, ``dropped_during_return``,
``dropped_during_rotation``; ``incomplete`` when asked before the end. The trial itself reports
``simulation_failed`` when the physics goes non-finite (not this monitor).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from usn_drake.planning.grasp_motion import STAGES

MONITOR_PERIOD = 0.02          # s between samples
NEVER_GRASPED_RISE = 0.5       # the object rose less than this fraction of the lift: never grasped
DROP_REASON = {"lift": "dropped_during_lift", "return": "dropped_during_return", "rotate": "dropped_during_rotation"}

# Discrete state layout.
_REF_SET, _REF = 0, slice(1, 4)
_Z_REF, _SLIP_STAGE, _DROP_STAGE, _MAX_SHIFT, _MAX_RISE, _MOVED_BEFORE = 4, 5, 6, 7, 8, 9
_START_SET, _START = 10, slice(11, 14)
_LAST_STAGE, _FINISHED = 14, 15
_SIZE = 16


@dataclass(frozen=True)
class TrialOutcome:
    status: str                    # "running", "success" or "failure"
    reason: str | None             # one of the module's reasons, None on success
    stage: str | None              # the stage the failure happened in
    max_shift_in_hand: float       # m, after the grasp closed
    object_rise: float             # m, highest lift of the object above its grasped height
    moved_before_grasp: float      # m, how far the reach and close pushed the object
    last_stage: str | None

    def as_dict(self) -> dict:
        return asdict(self)


class OutcomeMonitor(LeafSystem):
    """Inputs ``body_poses`` (the plant's, simulation only) and ``plan`` (``TrialPlan``);
    outputs ``outcome`` (``TrialOutcome``) and ``object_in_palm`` (4: the object's centre in the
    palm frame, and its distance from the grasped reference; zeros before the grasp)."""

    def __init__(self, object_body_index: int, palm_body_index: int, X_BP: RigidTransform, p_OC: np.ndarray,
                 trial):
        super().__init__()
        self._object = int(object_body_index)
        self._palm = int(palm_body_index)
        self._X_BP = X_BP
        self._p_OC = np.asarray(p_OC, float)
        self._trial = trial
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._plan = self.DeclareAbstractInputPort("plan", AbstractValue.Make(None))
        init = np.zeros(_SIZE)
        init[[_SLIP_STAGE, _DROP_STAGE, _LAST_STAGE]] = -1
        self._state = self.DeclareDiscreteState(init)
        self.DeclarePeriodicDiscreteUpdateEvent(MONITOR_PERIOD, 0.0, self._update)
        self.DeclareAbstractOutputPort("outcome", lambda: AbstractValue.Make(None), self._output_outcome)
        self.DeclareVectorOutputPort("object_in_palm", 4, self._output_in_palm)

    def _centres(self, context) -> tuple[np.ndarray, np.ndarray]:
        """The object's centre in the world and in the palm frame."""
        poses = self._poses.Eval(context)
        p_WC = poses[self._object].multiply(self._p_OC)
        X_WP = poses[self._palm].multiply(self._X_BP)
        return p_WC, X_WP.inverse().multiply(p_WC)

    def _update(self, context, discrete_state) -> None:
        plan = self._plan.Eval(context)
        s = context.get_discrete_state(self._state).get_value().copy()
        if plan is None or plan.motion is None or s[_FINISHED]:
            return
        t = context.get_time() - plan.start_time
        if t < 0:
            return
        motion = plan.motion
        p_WC, p_PC = self._centres(context)
        if not s[_START_SET]:
            s[_START_SET], s[_START] = 1, p_WC
        stage = next((i for i, st in enumerate(motion.stages) if t < st.end), len(motion.stages) - 1)
        s[_LAST_STAGE] = max(s[_LAST_STAGE], stage)
        close_end = motion.stage("close").end
        if t < close_end:
            s[_MOVED_BEFORE] = max(s[_MOVED_BEFORE], np.linalg.norm(p_WC - s[_START]))
        else:
            if not s[_REF_SET]:
                s[_REF_SET], s[_REF], s[_Z_REF] = 1, p_PC, p_WC[2]
            shift = float(np.linalg.norm(p_PC - s[_REF]))
            s[_MAX_SHIFT] = max(s[_MAX_SHIFT], shift)
            s[_MAX_RISE] = max(s[_MAX_RISE], p_WC[2] - s[_Z_REF])
            if shift > self._trial.slip_tolerance and s[_SLIP_STAGE] < 0:
                s[_SLIP_STAGE] = stage
            if shift > self._trial.drop_distance and s[_DROP_STAGE] < 0:
                s[_DROP_STAGE] = stage
        if t >= motion.duration:
            s[_FINISHED] = 1
        discrete_state.get_mutable_vector(self._state).SetFromVector(s)

    def outcome(self, context) -> TrialOutcome | None:
        plan = self._plan.Eval(context)
        if plan is None:
            return None
        s = context.get_discrete_state(self._state).get_value()
        if plan.motion is None:
            return TrialOutcome("failure", "plan_failed", "planning", 0.0, 0.0, 0.0, None)
        names = [st.name for st in plan.motion.stages]
        name = lambda i: names[int(i)] if i >= 0 else None  # noqa: E731
        common = dict(max_shift_in_hand=float(s[_MAX_SHIFT]), object_rise=float(s[_MAX_RISE]),
                      moved_before_grasp=float(s[_MOVED_BEFORE]), last_stage=name(s[_LAST_STAGE]))
        lift_needed = NEVER_GRASPED_RISE * self._trial.lift_height
        if s[_DROP_STAGE] >= 0:
            stage = name(s[_DROP_STAGE])
            if s[_MAX_RISE] < lift_needed:
                return TrialOutcome("failure", "never_grasped", stage, **common)
            return TrialOutcome("failure", DROP_REASON.get(stage, f"dropped_during_{stage}"), stage, **common)
        if not s[_FINISHED]:
            return TrialOutcome("running", None, None, **common)
        if s[_MAX_RISE] < lift_needed:
            return TrialOutcome("failure", "never_grasped", "lift", **common)
        if s[_SLIP_STAGE] >= 0:
            return TrialOutcome("failure", "slipped", name(s[_SLIP_STAGE]), **common)
        return TrialOutcome("success", None, None, **common)

    def _output_outcome(self, context, output) -> None:
        output.set_value(self.outcome(context))

    def _output_in_palm(self, context, output) -> None:
        s = context.get_discrete_state(self._state).get_value()
        if not s[_REF_SET]:
            output.SetFromVector(np.zeros(4))
            return
        _, p_PC = self._centres(context)
        output.SetFromVector(np.concatenate([p_PC, [np.linalg.norm(p_PC - s[_REF])]]))


assert set(DROP_REASON) <= set(STAGES)
