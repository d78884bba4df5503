"""MotionPlannerSystem: ranked grasps in, the first executable grasp's trial motion out.

Grasps are tried best first. Each is planned on a robot-only plant built from
the scenario (``planning.robot_plant``) with the estimated shape as an
obstacle; a grasp without a collision-free, in-limits IK solution for every
waypoint is dropped with its reason and the next one is tried. With a rollout
judge (``grasping.metric: rollout``, ``planning.rollout_ranking``), an executable
grasp is also tried in Drake on the estimate's shapes; one dropped there is
passed over (``dropped_in_rollout``) until one holds or the judge's budget is
spent, and then the best-scoring one tried is executed. The result, a
``TrialPlan``, feeds the trajectory sources and the outcome monitor.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from usn_drake.planning.grasp_motion import GraspMotionPlanner, MotionPlanningError
from usn_drake.systems.background import BackgroundJob
from usn_drake.systems.records import TrialPlan

CHECK_PERIOD = 0.01
START_DELAY = 0.05     # s between the plan being made and the motion starting


class TrialMotionPlanning:
    """The motion planning as plain data and code: the robot-only plant's factory, the trial's
    settings and the rollout judge. Runs in the simulator's event or in the planning worker
    (``systems.background``)."""

    def __init__(self, make_robot, trial, max_attempts: int | None = None, seed: int = 0, judge=None):
        self._judge = judge
        self._make_robot = make_robot
        self._trial = trial
        self._max_attempts = max_attempts
        self._seed = seed

    def plan(self, selection, estimate, q_start: np.ndarray, now: float) -> TrialPlan:
        """Try the ranked grasps in order (also callable without a simulator)."""
        t = time.perf_counter()
        robot = self._make_robot(None if estimate is None else estimate.mean_mesh)
        planner = GraspMotionPlanner(robot, self._trial, np.asarray(q_start, float), seed=self._seed)
        rejected = list(selection.rejected)
        grasps = selection.grasps if self._max_attempts is None else selection.grasps[: self._max_attempts]
        solves, tried = 0, []     # tried: (grasp with its rollout scores, motion) in the order tried
        rollouts = self._judge.for_estimate(estimate) if self._judge is not None else None
        if rollouts is not None:
            from usn_drake.planning.rollout_ranking import order

            grasps = order(grasps)
        try:
            for grasp in grasps:
                if rollouts is not None and len(tried) >= self._judge.ranking.grasps:
                    break
                try:
                    motion = planner.plan(grasp.X_WP, grasp.spread, grasp.joints)
                except MotionPlanningError as exc:
                    rejected.append((grasp.rank, exc.reason))
                    solves += planner.solves
                    continue
                solves += motion.ik_solves
                if rollouts is not None:
                    from usn_drake.planning.rollout_ranking import held_on_every_shape

                    grasp = dataclasses.replace(grasp, rollout=rollouts.score(grasp, planner.palm_path(motion)))
                    tried.append((grasp, motion))
                    if not held_on_every_shape(grasp.rollout, rollouts.shapes):
                        rejected.append((grasp.rank, "dropped_in_rollout"))
                        continue
                return self._chosen(selection, now, motion, grasp, rejected, t, solves, rollouts)
            if tried:   # none held: the best-scoring one tried (ties: the ranking's order)
                best = max(range(len(tried)), key=lambda i: (tried[i][0].mean_rollout, -i))
                grasp, motion = tried[best]
                rejected = [r for r in rejected if r != (grasp.rank, "dropped_in_rollout")]
                return self._chosen(selection, now, motion, grasp, rejected, t, solves, rollouts)
        finally:
            if rollouts is not None:
                rollouts.close()
        why = "no grasp reached the mean shape" if not selection.grasps and not selection.rejected else \
            f"none of the {len(rejected)} ranked grasps is executable"
        return TrialPlan(selection.request, now + START_DELAY, None, None, None, tuple(rejected), why,
                         timings={"motion_planning": time.perf_counter() - t, "ik_solves": solves,
                                  **self._rollout_timings(rollouts)})

    @staticmethod
    def _rollout_timings(rollouts) -> dict:
        return {} if rollouts is None else {"rollouts": rollouts.seconds, "rollouts_run": rollouts.runs}

    def _chosen(self, selection, now, motion, grasp, rejected, t, solves, rollouts) -> TrialPlan:
        return TrialPlan(selection.request, now + START_DELAY, motion, grasp, grasp.rank, tuple(rejected),
                         timings={"motion_planning": time.perf_counter() - t, "ik_solves": solves,
                                  **self._rollout_timings(rollouts)})


class MotionPlannerSystem(LeafSystem):
    """Inputs ``grasps`` (``GraspSelection``), ``shape_estimate`` (for the obstacle) and
    ``panda.position_measured`` (7: where the motion starts); output ``plan`` (``TrialPlan``
    or None before there is one).

    ``make_robot`` builds the robot-only plant from an obstacle mesh (world frame);
    ``trial`` is the scenario's ``TrialConfig``."""

    def __init__(self, make_robot, trial, max_attempts: int | None = None, seed: int = 0, worker=None,
                 judge=None):
        """``judge``: a ``planning.rollout_ranking.RolloutJudge``, or None to execute the first
        executable grasp as ranked. ``worker``: a ``systems.background.PlanningWorker`` to plan in
        (hardware), or None: in the event."""
        super().__init__()
        self._service = TrialMotionPlanning(make_robot, trial, max_attempts, seed, judge)
        self._job = BackgroundJob("motion_planning", self._service, worker)
        self._grasps = self.DeclareAbstractInputPort("grasps", AbstractValue.Make(None))
        self._shapes = self.DeclareAbstractInputPort("shape_estimate", AbstractValue.Make(None))
        self._q = self.DeclareVectorInputPort("panda.position_measured", 7)
        self._plan = self.DeclareAbstractState(AbstractValue.Make(None))
        self.DeclareAbstractOutputPort("plan", lambda: AbstractValue.Make(None), self._output_plan)
        self.DeclarePeriodicUnrestrictedUpdateEvent(CHECK_PERIOD, 0.0, self._serve)

    def _serve(self, context, state):
        selection = self._grasps.Eval(context)
        current = context.get_abstract_state(self._plan).get_value()
        if selection is None or (current is not None and current.request == selection.request):
            return EventStatus.DidNothing()
        def start():
            estimate, q = self._shapes.Eval(context), self._q.Eval(context).copy()
            return "plan", (selection, estimate, q, 0.0)

        done, plan = self._job.poll(selection.request, start)
        if not done:
            return EventStatus.DidNothing()
        # The motion starts START_DELAY after the plan is taken (on hardware the diagram ran on
        # while it was made, the arm holding still).
        plan = dataclasses.replace(plan, start_time=context.get_time() + START_DELAY)
        state.get_mutable_abstract_state(self._plan).set_value(plan)
        return EventStatus.Succeeded()

    def plan(self, selection, estimate, q_start: np.ndarray, now: float) -> TrialPlan:
        """Try the ranked grasps in order (also callable without a simulator)."""
        return self._service.plan(selection, estimate, q_start, now)

    def _output_plan(self, context, output) -> None:
        output.set_value(context.get_abstract_state(self._plan).get_value())
