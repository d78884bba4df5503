"""A grasp tried in Drake before the robot tries it: the trial's test in a reduced scene.

The planner's epsilon is computed on a static object; in a trial the free object
is pushed by the first finger, squeezed, lifted and turned, and epsilon ranks
what then holds poorly (``docs/FIDELITY.md``). A rollout asks Drake instead, on
a plant with only what decides the grip:

* the BH8-282 (the model file the station loads), its base a floating body
  locked so that ``bh_palm`` sits at the grasp's palm pose: the arm holds the
  palm still while the fingers close, as in the trial;
* the shape as a free body with compliant hydroelastic convex pieces and a
  mass (the true object's model for the oracle, each sampled shape's pieces
  and an estimated mass otherwise), standing where it was seen;
* the station's table top, a locked body under the object;
* gravity as a force on the object's centre of mass, so that its direction can
  follow the hand's turn (the hand's own weight is the arm's business).

The test follows the trial's stages: the open hand comes in along the approach
over its last ``APPROACH_BACK`` at the trial's line speed (the base moved a
plant step at a time, so the open fingers push the object as the arm's would);
the station's Barrett driver closes the flexion motors as the trial's hand
schedule does (``planning.hand_closing``: same speed, or timed to touch
together, then squeezing with the driver's grip torque) and holds (``close``);
the palm rises ``LIFT_OFF_TABLE`` at the line speed with the table in place
(``lift``: a long object resting on the table pivots about it, as in the trial),
then the table drops away and the object feels what it
would in the palm through the planned lift, return and rotation (``palm_path``:
gravity and the palm's accelerations as loads on its centre of mass, each held
briefly), or, without a planned motion, its weight turning about the approach
axis to +-rotation_deg and back (the last joint's turn). The object is held
when its centre never moves farther than ``HOLD_MARGIN`` times the trial's slip
tolerance from where the closed fingers left it: the trial's own monitor, in
the palm frame, with a margin for what the reduced scene leaves out (the arm's
compliance and how it tracks the plan).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from usn_drake.grasping.hand_model import BARRETT_SDF
from usn_drake.planning.hand_closing import closing_knots, contact_motors, motors_at

APPROACH_BACK = 0.06        # m: the open fingertips stand about 4.5 cm ahead of the palm
LIFT_OFF_TABLE = 0.05       # m the palm rises with the table still in place
CHECK_STEPS = 10            # plant steps between shift checks while the palm is moved
CHECK_EVERY = 0.02          # s: command updates and shift checks
LIFT_TIME = 0.3             # s the object hangs in the closed hand before the turn
TURN_STEPS_DEG = (45.0, 90.0, 45.0, 0.0, -45.0, -90.0, -45.0, 0.0)   # fractions of 90 deg, scaled to rotation_deg
TURN_STEP_TIME = 0.15       # s the weight stays at each step of the turn
TABLE_DROP = 1.0            # m the table falls away at the lift
GRAVITY = 9.81
HOLD_MARGIN = 0.5           # held: within this fraction of the trial's slip tolerance
LOAD_STEP = 0.1             # g: a planned path's loads closer than this to the last one kept are merged
PALM_PATH_HOLD = 0.1        # s each kept load of a planned path is held
HELD_SCORE = 0.5            # a held rollout scores above this, any other at most this
DOWN = np.array([0.0, 0.0, -1.0])   # the weight's direction with the hand unturned


@dataclass(frozen=True)
class RolloutObject:
    """A shape as Drake's free body: a model file whose link ``object`` is in its own frame,
    standing at ``X_WO`` (4 x 4)."""

    sdf_path: Path
    X_WO: np.ndarray


@dataclass(frozen=True)
class RolloutResult:
    held: bool                  # never moved more than HOLD_MARGIN x the slip tolerance after the close
    failed_stage: str | None    # the stage it left the tolerance in (None when held)
    max_shift: float            # m: farthest from where the closed fingers left it
    pushed: float               # m: how far the approach and the closing fingers moved it
    sim_time: float
    wall_time: float
    slip_tolerance: float = 0.015   # m: what ``held`` allowed (HOLD_MARGIN x the trial's)
    drop_distance: float = 0.08

    @property
    def score(self) -> float:
        """How firmly the shape stayed, from its largest shift alone: above ``HELD_SCORE`` when
        held, from 1 (it never moved) down to it at the allowed slip; at most that otherwise,
        falling to 0 as the shift grows to the drop distance (a slip ranks above a drop). Graded
        rather than 1 for every hold: among held grasps, the ones that moved more fail the trial
        more often (docs/FIDELITY.md)."""
        if self.held:
            return 1.0 - (1.0 - HELD_SCORE) * float(np.clip(self.max_shift / max(self.slip_tolerance, 1e-9), 0.0, 1.0))
        return HELD_SCORE * float(np.clip(1.0 - (self.max_shift - self.slip_tolerance)
                                          / max(self.drop_distance - self.slip_tolerance, 1e-9), 0.0, 1.0))


def held_score(score: float) -> bool:
    """Whether a rollout score is a hold's."""
    return score > HELD_SCORE


class GraspRollouts:
    """One reduced plant for one shape; ``run`` tries one grasp on it from a fresh state."""

    def __init__(self, obj: RolloutObject, table_z: float, plant_config, driver, trial,
                 table_sdf: Path | None = None):
        """``plant_config``: the station's ``MultibodyPlantConfig``; ``driver``: its ``BarrettDriver``;
        ``trial``: the scenario's ``TrialConfig`` (close timing and angle, turn, slip and drop)."""
        from pydrake.math import RigidTransform
        from pydrake.multibody.plant import AddMultibodyPlant
        from pydrake.systems.framework import DiagramBuilder

        from usn_drake.scene.barrett_motors import BarrettMotorsToDesiredState
        from usn_drake.scene.models import MODELS_DIR, configure_barrett, make_parser

        self.trial = trial
        self.table_z = float(table_z)
        builder = DiagramBuilder()
        plant, self.scene_graph = AddMultibodyPlant(plant_config, builder)
        parser = make_parser(plant)
        (hand,) = parser.AddModels(str(BARRETT_SDF))
        (obj_model,) = parser.AddModels(str(obj.sdf_path))
        (table,) = parser.AddModels(str(table_sdf or Path(MODELS_DIR) / "table" / "table.sdf"))
        joints = configure_barrett(plant, hand, driver)
        plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
        plant.Finalize()
        self.plant, self.hand = plant, hand
        self.body = plant.GetBodyByName("object", obj_model)
        self.base = plant.GetBodyByName("bh_base", hand)
        self.table = plant.GetBodyByName("table_top", table)
        self.X_BP = plant.GetFrameByName("bh_palm", hand).GetFixedPoseInBodyFrame()
        self.X_WO = RigidTransform(np.asarray(obj.X_WO, float))
        self.mass = float(self.body.default_mass())
        self.com_B = np.asarray(self.body.default_com())
        self._joints = joints
        self._motors_system = BarrettMotorsToDesiredState(joints)
        motors = builder.AddSystem(BarrettMotorsToDesiredState(joints))
        builder.Connect(motors.get_output_port(), plant.get_desired_state_input_port(hand))
        builder.ExportInput(motors.get_input_port(), "hand_command")
        builder.ExportInput(plant.get_applied_spatial_force_input_port(), "object_force")
        self.diagram = builder.Build()
        self._base_joint = self._floating_joint(self.base)
        self._locked = [self._base_joint, self._floating_joint(self.table)]
        self.X_table = RigidTransform([0.0, 0.0, self.table_z])
        self.table_xy = None

    def _floating_joint(self, body):
        plant = self.plant
        return next(plant.get_joint(j) for j in plant.GetJointIndices(body.model_instance())
                    if plant.get_joint(j).child_body().index() == body.index() and plant.get_joint(j).num_positions() == 7)

    def _object_force(self, direction_W: np.ndarray):
        from pydrake.common.value import AbstractValue
        from pydrake.multibody.math import SpatialForce
        from pydrake.multibody.plant import ExternallyAppliedSpatialForce

        f = ExternallyAppliedSpatialForce()
        f.body_index, f.p_BoBq_B = self.body.index(), self.com_B
        f.F_Bq_W = SpatialForce(np.zeros(3), self.mass * GRAVITY * np.asarray(direction_W, float))
        return AbstractValue.Make([f])

    def _felt_loads(self, X_WP: np.ndarray, palm_path) -> list[tuple[str, np.ndarray, float]]:
        """(stage, load per unit weight in this scene's world, seconds) for a planned palm path.

        In the trial's palm frame the object's centre of mass, at r from the palm origin, feels
        per unit mass g_P - a_P - alpha x r - omega x (omega x r) (gravity, and the frame's
        acceleration); the palm stays at ``X_WP`` here, so that load is turned into this world by
        R_WP(grasp). Consecutive loads within ``LOAD_STEP`` of the last one kept are merged; each
        kept one is held ``PALM_PATH_HOLD``: what a load does at its peak, not for how long."""
        R_grasp = X_WP[:3, :3]
        com = np.asarray(self.X_WO.multiply(self.com_B)).ravel()
        r_P = R_grasp.T @ (com - X_WP[:3, 3])
        g_W = np.array([0.0, 0.0, -GRAVITY])
        schedule, last = [], None
        for i, s in enumerate(palm_path):
            w, al = np.asarray(s.omega_P), np.asarray(s.alpha_P)
            f_P = s.R_WP.T @ (g_W - np.asarray(s.a_W)) - np.cross(al, r_P) - np.cross(w, np.cross(w, r_P))
            load = R_grasp @ f_P / GRAVITY
            if last is not None and i < len(palm_path) - 1 and np.linalg.norm(load - last) < LOAD_STEP:
                continue
            schedule.append((s.stage, load, PALM_PATH_HOLD))
            last = load
        return schedule

    def run(self, X_WP: np.ndarray, spread: float, palm_path=None, joints: np.ndarray | None = None,
            loads: list[tuple[str, np.ndarray, float]] | None = None) -> RolloutResult:
        """``_simulate`` (below), with a simulation Drake cannot go on with (its solver meets a NaN)
        counted as a drop (``failed_stage`` "simulation_failed"): one bad rollout must not end the
        trial."""
        t0 = time.perf_counter()
        try:
            return self._simulate(X_WP, spread, palm_path, joints, loads)
        except (RuntimeError, SystemExit):   # pydrake raises a C++ failure inside a Python system as SystemExit
            tm = self.trial
            return RolloutResult(False, "simulation_failed", float(tm.drop_distance), 0.0, 0.0,
                                 time.perf_counter() - t0, HOLD_MARGIN * tm.slip_tolerance, tm.drop_distance)

    def _simulate(self, X_WP: np.ndarray, spread: float, palm_path, joints, loads) -> RolloutResult:
        """Close, lift and turn one grasp (palm pose at contact, spread) from the shape at rest.

        ``palm_path``: the planned motion's palm states after the close
        (``GraspMotionPlanner.palm_path``); the object then feels gravity and the motion as the
        palm does (``_felt_loads``). None: a lift, then the last joint's turn about the approach.
        ``joints``: the grasp's planned closed joints, for the trial's finger timing
        (``planning.hand_closing``). ``loads``: (stage, load in units of the weight in this
        scene's world, seconds) to apply after the lift instead of either."""
        t0 = time.perf_counter()
        X_WP = np.asarray(X_WP, float)
        episode = _Episode(self, X_WP, HOLD_MARGIN * self.trial.slip_tolerance)
        self._set_up(episode, spread)
        start = episode.com_W()
        self._approach(episode)
        self._close(episode, spread, joints)
        pushed = float(np.linalg.norm(episode.com_W() - start))
        episode.held_at = episode.com_in_palm()
        self._lift_off_table(episode)
        self._drop_table(episode)
        self._apply_loads(episode, self._load_schedule(X_WP, palm_path, loads))
        tm = self.trial
        return RolloutResult(episode.failed is None, episode.failed, episode.max_shift, pushed, episode.t,
                             time.perf_counter() - t0, HOLD_MARGIN * tm.slip_tolerance, tm.drop_distance)

    def _set_up(self, episode: _Episode, spread: float) -> None:
        """The open hand its approach's length back from the grasp, the shape where it was seen on
        the table under it, both locked in place, and the weight straight down."""
        from pydrake.math import RigidTransform

        plant, pc = self.plant, episode.pc
        episode.palm_at(-APPROACH_BACK * episode.approach)
        centre = self.X_WO.translation()
        plant.SetFreeBodyPose(pc, self.table, RigidTransform([centre[0], centre[1], self.table_z]))
        plant.SetFreeBodyPose(pc, self.body, self.X_WO)
        open_q = self._motors_system.joint_targets(np.array([spread, 0.0, 0.0, 0.0]))
        for name, q in zip(self._joints, open_q):
            plant.GetJointByName(name, self.hand).set_angle(pc, q)
        for joint in self._locked:
            joint.Lock(pc)
        episode.force_port.FixValue(episode.context, self._object_force(DOWN))
        episode.command_port.FixValue(episode.context, np.array([spread, 0.0, 0.0, 0.0]))
        episode.simulator.Initialize()

    def _approach(self, episode: _Episode) -> None:
        """The locked base moved one plant step at a time at the trial's line speed, so that the
        open fingers push the shape as the arm's would."""
        dt = self.plant.time_step()
        steps = max(1, int(np.ceil(APPROACH_BACK / (self.trial.line_speed * dt))))
        for k in range(1, steps + 1):
            episode.palm_at(-APPROACH_BACK * (1.0 - k / steps) * episode.approach)
            episode.advance(episode.t + dt)

    def _close(self, episode: _Episode, spread: float, joints) -> None:
        """The flexion motors closed as the trial's hand schedule closes them, then held while the
        grip settles."""
        tm = self.trial
        closing = closing_knots(tm.finger_timing, tm.close_duration, tm.finger_close_angle,
                                None if joints is None else contact_motors(joints))
        t_close = episode.t
        t_closed = t_close + tm.close_duration + tm.settle_duration
        while episode.t < t_closed - 1e-9:
            t = min(episode.t + CHECK_EVERY, t_closed)
            episode.command_port.FixValue(episode.context, np.array([spread, *motors_at(closing, t - t_close)]))
            episode.advance(t)

    def _lift_off_table(self, episode: _Episode) -> None:
        """The lift's start, with the table still there: the palm rises ``LIFT_OFF_TABLE`` at the
        line speed, so that a long object still resting on the table pivots about that contact as
        in the trial. The base is driven, not locked, here: friction carries the object up only
        if the fingers have their true velocity (a locked base moved pose by pose has none)."""
        from pydrake.multibody.math import SpatialVelocity

        dt = self.plant.time_step()
        steps = max(1, int(np.ceil(LIFT_OFF_TABLE / (self.trial.line_speed * dt))))
        self._base_joint.Unlock(episode.pc)
        rise = SpatialVelocity(np.zeros(3), np.array([0.0, 0.0, LIFT_OFF_TABLE / (steps * dt)]))
        for k in range(1, steps + 1):
            episode.palm_at(np.array([0.0, 0.0, LIFT_OFF_TABLE * (k - 1) / steps]))
            self.plant.SetFreeBodySpatialVelocity(episode.pc, self.base, rise)
            episode.advance(episode.t + dt)
            if k % CHECK_STEPS == 0 or k == steps:
                episode.check("lift")
        episode.palm_at(np.array([0.0, 0.0, LIFT_OFF_TABLE]))
        self._base_joint.Lock(episode.pc)

    def _drop_table(self, episode: _Episode) -> None:
        """The table falls away: the rest of the lift is what the object feels (``_apply_loads``)."""
        from pydrake.math import RigidTransform

        X_T = self.plant.EvalBodyPoseInWorld(episode.pc, self.table)
        self.plant.SetFreeBodyPose(episode.pc, self.table,
                                   RigidTransform(X_T.translation() - [0.0, 0.0, TABLE_DROP]))

    def _load_schedule(self, X_WP: np.ndarray, palm_path, loads) -> list[tuple[str, np.ndarray, float]]:
        """(stage, load in units of the weight, seconds) after the lift: the given ``loads``, the
        planned path's felt loads, or else a short hang and the weight turned about the approach
        as the last joint's turn would turn it."""
        if loads is not None:
            return [(stage, np.asarray(load, float), float(seconds)) for stage, load, seconds in loads]
        if palm_path is not None:
            return self._felt_loads(X_WP, palm_path)
        schedule = [("lift", DOWN, LIFT_TIME)]
        approach = X_WP[:3, 2]
        for deg in TURN_STEPS_DEG:
            # Turning the hand by +theta about the approach turns the weight by -theta in the palm's frame.
            turn = Rotation.from_rotvec(-np.radians(deg * self.trial.rotation_deg / 90.0) * approach)
            schedule.append(("rotate", turn.apply(DOWN), TURN_STEP_TIME))
        return schedule

    def _apply_loads(self, episode: _Episode, schedule: list[tuple[str, np.ndarray, float]]) -> None:
        """Each load of ``schedule`` in turn for its seconds, the shift checked as it goes; a
        shape farther than the drop distance is gone, and nothing more is tried."""
        drop = self.trial.drop_distance
        for stage, direction, duration in schedule:
            if episode.max_shift > drop:
                break
            episode.force_port.FixValue(episode.context, self._object_force(direction))
            end = episode.t + duration
            while episode.t < end - 1e-9 and episode.max_shift <= drop:
                episode.advance(min(episode.t + CHECK_EVERY, end))
                episode.check(stage)


class _Episode:
    """One rollout in progress on a ``GraspRollouts`` plant: its simulator, the palm's pose, and
    how far the shape has moved in the palm since the fingers closed (``held_at``)."""

    def __init__(self, rollouts: GraspRollouts, X_WP: np.ndarray, tolerance: float):
        from pydrake.systems.analysis import Simulator

        self.rollouts, self.X_WP, self.tolerance = rollouts, X_WP, tolerance
        self.approach = X_WP[:3, 2]
        self.simulator = Simulator(rollouts.diagram)
        self.context = self.simulator.get_mutable_context()
        self.pc = rollouts.plant.GetMyMutableContextFromRoot(self.context)
        self.command_port, self.force_port = rollouts.diagram.get_input_port(0), rollouts.diagram.get_input_port(1)
        self.t = 0.0
        self.held_at: np.ndarray | None = None
        self.max_shift, self.failed = 0.0, None

    def palm_at(self, offset_W: np.ndarray) -> None:
        """The hand's base placed so that its palm is at the grasp's pose moved by ``offset_W``."""
        from pydrake.math import RigidTransform

        r = self.rollouts
        X = self.X_WP.copy()
        X[:3, 3] += offset_W
        r.plant.SetFreeBodyPose(self.pc, r.base, RigidTransform(X) @ r.X_BP.inverse())

    def advance(self, t: float) -> None:
        self.t = t
        self.simulator.AdvanceTo(t)

    def com_W(self) -> np.ndarray:
        r = self.rollouts
        return np.asarray(r.plant.EvalBodyPoseInWorld(self.pc, r.body).multiply(r.com_B))

    def com_in_palm(self) -> np.ndarray:
        r = self.rollouts
        X_WPalm = r.plant.EvalBodyPoseInWorld(self.pc, r.base) @ r.X_BP
        return np.asarray(X_WPalm.inverse().multiply(self.com_W()))

    def check(self, stage: str) -> None:
        """The largest shift so far (infinite once the physics is no longer finite), and the stage
        it first went past the tolerance in."""
        shift = float(np.linalg.norm(self.com_in_palm() - self.held_at))
        self.max_shift = max(self.max_shift, shift if np.isfinite(shift) else np.inf)
        if self.failed is None and self.max_shift > self.tolerance:
            self.failed = stage
