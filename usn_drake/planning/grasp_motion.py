"""Reach, close, lift, return and rotate: the paper's grasp test as one joint trajectory.

Every arm configuration comes from pydrake's ``InverseKinematics`` on the
robot-only plant (``robot_plant``): palm position and orientation, joint
limits, and a minimum distance to the table and to the estimated object. The
straight-line parts (the approach along the palm's +z and the vertical lift)
are IK waypoints a few centimetres apart, each seeded by the previous one, so
the hand follows the line and no joint flips between them; the free reach from
the start pose to the pre-grasp is a joint-space cubic checked for collisions
along its length. Segments are timed from the joints' velocity limits and start
and end at rest.

The hand's command schedule (spread, three flexion motors) runs alongside: the
spread is set during the reach, the fingers close while the arm holds still
at the grasp (timed by ``trial.finger_timing``, ``planning.hand_closing``), and
stay commanded closed to the end.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import Solve
from pydrake.trajectories import PiecewisePolynomial

from usn_drake.planning.hand_closing import closing_knots, contact_motors, motors_at
from usn_drake.planning.robot_plant import RobotPlant
from usn_drake.robots.panda import PANDA_LIMITS
from usn_drake.scene.schema import TrialConfig

POSITION_TOLERANCE = 1e-3                 # m: IK palm position bound (the plan test allows 5 mm)
ORIENTATION_TOLERANCE = np.deg2rad(0.5)   # rad: IK palm orientation bound (the plan test allows 2 deg)
LINE_STEP = 0.04                          # m between IK waypoints on straight-line segments
REACH_CHECKS = 25                         # collision checks along the free reach
IK_SEEDS = 8                              # seeds tried for the grasp pose (the start pose first)
STAGES = ("reach", "approach", "close", "lift", "return", "rotate")


class MotionPlanningError(Exception):
    """No collision-free, in-limits motion exists for this grasp; ``reason`` says which part failed."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True)
class Stage:
    name: str
    start: float           # seconds from the plan's start
    end: float


PALM_PATH_DT = 0.05     # s between the palm states a rollout follows


@dataclass(frozen=True)
class PalmState:
    """The palm at one instant of a planned motion (world frame unless named)."""

    stage: str
    R_WP: np.ndarray        # 3 x 3 orientation
    a_W: np.ndarray         # linear acceleration of the palm origin (m/s^2)
    omega_P: np.ndarray     # angular velocity, palm frame (rad/s)
    alpha_P: np.ndarray     # angular acceleration, palm frame (rad/s^2)


@dataclass
class GraspMotion:
    """A planned trial: the arm trajectory (7 joints), the hand schedule (4 motors), stage times."""

    arm: PiecewisePolynomial
    hand: PiecewisePolynomial
    stages: list[Stage]
    q_grasp: np.ndarray
    X_WP_grasp: np.ndarray
    ik_solves: int = 0
    waypoints: dict = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return self.stages[-1].end

    def stage(self, name: str) -> Stage:
        """The stage called ``name``; a KeyError naming the stages there are when it has none (a
        motion built elsewhere, e.g. for a test or another controller, may lack one)."""
        for s in self.stages:
            if s.name == name:
                return s
        raise KeyError(f"the motion has no {name!r} stage (its stages: {', '.join(s.name for s in self.stages)})")


def hand_positions(spread: float, flexion: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """The hand's 8 plant positions (f1 spread, f1 prox, f1 dist, f2 spread, f2 prox, f2 dist,
    f3 prox, f3 dist) for a spread and three proximal angles, distal links at zero."""
    f1, f2, f3 = flexion
    return np.array([spread, f1, 0.0, spread, f2, 0.0, f3, 0.0])


class GraspMotionPlanner:
    """IK and timing on one robot plant; one instance plans any number of grasps."""

    def __init__(self, robot: RobotPlant, config: TrialConfig, q_start: np.ndarray, seed: int = 0):
        self.robot = robot
        self.config = config
        self.q_start = np.asarray(q_start, float)
        self.context = robot.new_context()
        self.touch_context = robot.new_context(hand_may_touch_object=True)
        self.vmax = np.array([lim.velocity for lim in PANDA_LIMITS])
        self.lower = np.array([lim.lower for lim in PANDA_LIMITS])
        self.upper = np.array([lim.upper for lim in PANDA_LIMITS])
        self.solves = 0
        plant = robot.plant
        # Where each model's joint angles sit in the plant's position vector (fixed for the plant).
        self._arm_idx, self._hand_idx = ([plant.get_joint(j).position_start() for j in plant.GetJointIndices(m)
                                          if plant.get_joint(j).num_positions() == 1] for m in (robot.arm, robot.hand))
        rng = np.random.default_rng(seed)
        self.extra_seeds = rng.uniform(self.lower, self.upper, size=(IK_SEEDS - 1, 7))

    # -- IK -----------------------------------------------------------------------------------------
    def solve_ik_global(self, X_WP: np.ndarray, hand_q: np.ndarray, touching: bool, q7_margin: float = 0.0
                        ) -> np.ndarray | None:
        """IK from several seeds (the start pose, then seeded random ones): SNOPT is local and the
        start pose is often in the wrong basin for side grasps. Each seed is first solved without
        the collision constraint (fast), then polished with it."""
        for seed in [self.q_start] + list(self.extra_seeds):
            q = self.solve_ik(X_WP, seed, hand_q, touching, q7_margin, collisions=False)
            if q is None:
                continue
            q = self.solve_ik(X_WP, q, hand_q, touching, q7_margin)
            if q is not None:
                return q
        return None

    def solve_ik(self, X_WP: np.ndarray, q_seed: np.ndarray, hand_q: np.ndarray, touching: bool,
                 q7_margin: float = 0.0, collisions: bool = True) -> np.ndarray | None:
        """Arm joints putting the palm at ``X_WP`` (4x4), or None. ``touching`` lets the hand
        touch the estimated object; ``q7_margin`` keeps the last joint that far inside its limits."""
        robot, plant = self.robot, self.robot.plant
        context = self.touch_context if touching else self.context
        plant_context = plant.GetMyMutableContextFromRoot(context)
        ik = InverseKinematics(plant, plant_context, with_joint_limits=True)
        X = RigidTransform(np.asarray(X_WP, float))
        p = X.translation()
        ik.AddPositionConstraint(robot.palm_frame, np.zeros(3), plant.world_frame(),
                                 p - POSITION_TOLERANCE, p + POSITION_TOLERANCE)
        ik.AddOrientationConstraint(plant.world_frame(), X.rotation(), robot.palm_frame, RotationMatrix(),
                                    ORIENTATION_TOLERANCE)
        q = ik.q()
        arm_idx, hand_idx = self._arm_idx, self._hand_idx
        prog = ik.get_mutable_prog()
        prog.AddBoundingBoxConstraint(hand_q, hand_q, q[hand_idx])
        if q7_margin > 0:
            prog.AddBoundingBoxConstraint(self.lower[6] + q7_margin, self.upper[6] - q7_margin, q[arm_idx[6]])
        if collisions:
            ik.AddMinimumDistanceLowerBoundConstraint(self.config.min_clearance, 0.05)
        prog.AddQuadraticErrorCost(np.eye(7) * 0.1, q_seed, q[arm_idx])
        guess = np.zeros(plant.num_positions())
        guess[arm_idx] = q_seed
        guess[hand_idx] = hand_q
        prog.SetInitialGuess(q, guess)
        self.solves += 1
        result = Solve(prog)
        if not result.is_success():
            return None
        return result.GetSolution(q)[arm_idx]

    def _line(self, X_from: np.ndarray, X_to: np.ndarray, q_from: np.ndarray, hand_q: np.ndarray,
              touching: bool, q7_margin: float, what: str) -> list[np.ndarray]:
        """IK waypoints along the straight segment from X_from (solved as q_from) to X_to."""
        length = float(np.linalg.norm(X_to[:3, 3] - X_from[:3, 3]))
        steps = max(1, int(np.ceil(length / LINE_STEP)))
        out, q = [], q_from
        for k in range(1, steps + 1):
            X = X_from.copy()
            X[:3, 3] = X_from[:3, 3] + (X_to[:3, 3] - X_from[:3, 3]) * k / steps
            q = self.solve_ik(X, q, hand_q, touching, q7_margin)
            if q is None:
                raise MotionPlanningError(f"{what}_ik_failed", f"waypoint {k} of {steps}")
            out.append(q)
        return out

    # -- timing -----------------------------------------------------------------------------------
    def _duration(self, qa: np.ndarray, qb: np.ndarray) -> float:
        # A rest-to-rest cubic peaks at 1.5x its mean speed.
        speed = self.config.max_joint_speed_fraction * self.vmax
        return max(self.config.min_motion_duration, float(np.max(1.5 * np.abs(qb - qa) / speed)))

    def _step_duration(self, qa: np.ndarray, qb: np.ndarray) -> float:
        """Time between waypoints of a straight line: joint speeds within the same fraction."""
        speed = self.config.max_joint_speed_fraction * self.vmax
        return max(LINE_STEP / self.config.line_speed, float(np.max(np.abs(qb - qa) / speed)))

    def _check_reach(self, qa: np.ndarray, qb: np.ndarray, hand_q: np.ndarray) -> None:
        for s in np.linspace(0.0, 1.0, REACH_CHECKS):
            q = qa + s * (qb - qa)
            if self.robot.min_distance(self.context, q, hand_q) < 0.0:
                raise MotionPlanningError("reach_in_collision", f"at {s:.0%} of the reach")

    # -- the whole trial --------------------------------------------------------------------------
    def palm_path(self, motion: GraspMotion, after: str = "close", dt: float = PALM_PATH_DT) -> list[PalmState]:
        """The palm's motion along ``motion`` from the end of stage ``after`` to the end, every
        ``dt``: orientation, linear acceleration, angular velocity and acceleration, by forward
        kinematics of the arm trajectory and finite differences. What the held object feels of
        gravity and of the motion through the lift, the return and the turn
        (``grasp_rollout.GraspRollouts.run``)."""
        plant = self.robot.plant
        context = plant.CreateDefaultContext()
        start = motion.stage(after).end
        times = np.arange(start - dt, motion.duration + 1.5 * dt, dt)   # one sample either side
        R, p = [], []
        for t in times:
            plant.SetPositions(context, self.robot.arm,
                               np.asarray(motion.arm.value(float(np.clip(t, 0.0, motion.duration)))).ravel())
            X = self.robot.palm_frame.CalcPoseInWorld(context)
            R.append(X.rotation().matrix())
            p.append(X.translation())
        R, p = np.array(R), np.array(p)
        # Angular velocity in the palm frame between samples: log(R_k^T R_k+1) / dt.
        from scipy.spatial.transform import Rotation

        omega = Rotation.from_matrix(np.einsum("kji,kjl->kil", R[:-1], R[1:])).as_rotvec() / dt
        path = []
        for k in range(1, len(times) - 1):
            stage = next((st.name for st in motion.stages if st.start <= times[k] <= st.end), motion.stages[-1].name)
            a_W = (p[k + 1] - 2 * p[k] + p[k - 1]) / dt ** 2
            w = 0.5 * (omega[k - 1] + omega[k])
            alpha = (omega[k] - omega[k - 1]) / dt
            path.append(PalmState(stage, R[k], a_W, w, alpha))
        return path

    def plan(self, X_WP: np.ndarray, spread: float, joints: np.ndarray | None = None) -> GraspMotion:
        """Plan the trial for one grasp (palm pose at contact, spread) or raise MotionPlanningError.

        ``joints``: the grasp's planned closed joints (``Grasp.joints``), which the
        ``together`` finger timing needs (``planning.hand_closing``)."""
        c = self.config
        X_WP = np.asarray(X_WP, float)
        rot = np.deg2rad(c.rotation_deg)
        open_hand = hand_positions(spread)
        X_pre = X_WP.copy()
        X_pre[:3, 3] -= c.pregrasp_distance * X_WP[:3, 2]
        X_lift = X_WP.copy()
        X_lift[2, 3] += c.lift_height
        self.solves = 0
        # The grasp first: it is the most constrained (contact pose, room for the last joint to turn).
        q_grasp = self.solve_ik_global(X_WP, open_hand, touching=True, q7_margin=rot)
        if q_grasp is None:
            raise MotionPlanningError("grasp_ik_failed", "no collision-free arm configuration at the grasp pose")
        q_pre = self.solve_ik(X_pre, q_grasp, open_hand, touching=False, q7_margin=rot)
        if q_pre is None:
            raise MotionPlanningError("pregrasp_ik_failed", "no collision-free arm configuration at the pre-grasp")
        # The way in, solved from the pre-grasp towards the grasp; the last waypoint is the grasp itself.
        approach = self._line(X_pre, X_WP, q_pre, open_hand, True, rot, "approach")
        q_grasp = approach[-1]
        self._check_reach(self.q_start, q_pre, open_hand)
        lift = self._line(X_WP, X_lift, q_grasp, open_hand, True, rot, "lift")
        if abs(q_grasp[6] + rot) > self.upper[6] or abs(q_grasp[6] - rot) < self.lower[6]:
            raise MotionPlanningError("rotation_out_of_limits", f"q7 = {q_grasp[6]:.2f} rad")

        times, knots, rest, stages = [0.0], [self.q_start], [True], []
        t = 0.0

        def move(name: str, waypoints: list[np.ndarray], flowing: bool) -> None:
            """Append a stage; ``flowing`` waypoints (a straight line) pass without stopping."""
            nonlocal t
            start = t
            for k, q in enumerate(waypoints):
                t += self._duration(knots[-1], q) if not flowing else self._step_duration(knots[-1], q)
                times.append(t)
                knots.append(q)
                rest.append(not flowing or k == len(waypoints) - 1)
            t += c.settle_duration
            times.append(t)
            knots.append(knots[-1])
            rest.append(True)
            stages.append(Stage(name, start, t))

        move("reach", [q_pre], flowing=False)
        move("approach", approach, flowing=True)
        start = t
        t += c.close_duration + c.settle_duration
        times.append(t)
        knots.append(q_grasp)
        rest.append(True)
        stages.append(Stage("close", start, t))
        move("lift", lift, flowing=True)
        move("return", lift[-2::-1] + [q_grasp], flowing=True)
        q_plus, q_minus = q_grasp.copy(), q_grasp.copy()
        q_plus[6] += rot
        q_minus[6] -= rot
        move("rotate", [q_plus, q_minus], flowing=False)
        arm = _smooth_through(np.array(times), np.array(knots), np.array(rest))

        close = stages[2]
        closing = closing_knots(c.finger_timing, c.close_duration, c.finger_close_angle,
                                None if joints is None else contact_motors(joints))
        spread_ramp_end = min(stages[0].end, 1.0)
        hand_times = sorted(set([0.0, spread_ramp_end, close.start, t] + [close.start + k[0] for k in closing]))
        hand_knots = []
        for ht in hand_times:
            motors = motors_at(closing, ht - close.start) if ht >= close.start else np.zeros(3)
            sp = spread * min(1.0, ht / spread_ramp_end)
            hand_knots.append([sp, *motors])
        hand = PiecewisePolynomial.FirstOrderHold(hand_times, np.array(hand_knots).T)
        return GraspMotion(arm, hand, stages, q_grasp, X_WP, self.solves,
                           {"pregrasp": q_pre, "grasp": q_grasp, "lift": lift[-1]})


def _smooth_through(times: np.ndarray, knots: np.ndarray, rest: np.ndarray) -> PiecewisePolynomial:
    """Piecewise cubic (Hermite) through the knots: at rest where ``rest`` is set, elsewhere at the
    central-difference velocity, so straight-line waypoints are passed without stopping."""
    velocities = np.zeros_like(knots)
    for k in np.flatnonzero(~rest):
        velocities[k] = (knots[k + 1] - knots[k - 1]) / (times[k + 1] - times[k - 1])
    return PiecewisePolynomial.CubicHermite(times, knots.T, velocities.T)
