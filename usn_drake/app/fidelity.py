"""Drake as the judge of the planner's closure (``usn-drake bench fidelity``).

The planner closes a kinematic Barrett hand on a signed-distance grid and
scores the contacts it finds (``grasping.closure``, ``grasping.planner``).
Here the same palm poses are closed by the simulated hand Drake runs in a
trial, and the two answers are compared:

* **the Drake closure**: a plant with the BH8-282 alone (``models/barrett/bh282.sdf``),
  its palm frame ``bh_palm`` welded at the planner's contact pose ``X_WP``, the
  object a free body with the station's compliant hydroelastic convex pieces,
  gravity off, discrete SAP at the station's time step; the hand driven by the
  station's Barrett driver (plant PD actuators, ``BarrettMotorsToDesiredState``)
  with the spread set and the three flexion motors ramped to the trial's close
  angle over the trial's close duration, then held;
* **joint angles**: proximal and distal of each finger, planner vs Drake;
* **links touching**: the planner's ``in_contact`` per link vs Drake's contact
  results per hand body (hydroelastic and point pairs);
* **force closure**: planner epsilon > 0 on the true shape vs a hold test: from
  the closed state, a 1 g force on the object's centre of mass along each of
  +-x, +-y, +-z of the world in turn (the palm stays welded, the fingers keep
  their command); held when the object stays within ``HOLD_TOLERANCE`` of where
  it was held in all six.

Poses come from the planner's own 600 candidates closed on the true mesh:
those that reach it, half with force closure and half without where the
object has both, spread evenly over the candidate list.

What Drake finds that the planner does not model is named for each
disagreement (``diagnose``): the palm, a knuckle or a link sinking into the
object at the planned pose (more than 1 mm: the planner's spheres leave at most
0.5 mm, the object's distance grid adds its own error), a free finger stopping
at the motor's close angle instead of the joint limit, breakaway of the distal
link, and the free object being pushed away while the fingers close. The
planner's palm link is the palm face, the thumb housing and both knuckles.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from usn_drake.grasping.closure import LINKS, ClosureResult, close_hand
from usn_drake.grasping.hand_model import BARRETT_SDF, FINGERS, default_hand, finger_link_poses
from usn_drake.robots.barrett import DISTAL_COUPLING_OFFSET

DEFAULT_OBJECTS = ("003_cracker_box", "005_tomato_soup_can", "006_mustard_bottle", "025_mug",
                   "010_potted_meat_can")
DEFAULT_POSES = 20
HOLD_DIRECTIONS = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0),
                   "+z": (0, 0, 1), "-z": (0, 0, -1)}
GRAVITY = 9.81               # m/s^2: the hold test's load, along each direction in turn
# Loads (multiples of the object's weight) of the hold test: ``held`` is the first's (the issue's
# 1 g); larger ones ask how much each grasp holds, which force closure should predict better.
HOLD_LOADS = (1.0,)
HOLD_DURATION = 0.5          # s per direction
TORSION_RADII = (0.003, 0.006, 0.01)   # m: soft-finger patch radii the hold prediction is also tried with
HOLD_TOLERANCE = 0.01        # m: the object's centre of mass may move this far and count as held
HOLD_CHECK_EVERY = 0.05      # s: a direction stops as soon as the object has left
RELEASE_SETTLE = 0.2         # s: ``still``: the freed object settles in the grip before the hold test
# A direction also stops early once the object is at rest: after HOLD_SETTLED_AFTER, when its
# shift plus its speed times a whole HOLD_DURATION is still under half the tolerance, a constant
# load cannot take it past the tolerance in the time left (a held object only creeps, < 1 mm/s).
HOLD_SETTLED_AFTER = 0.15    # s
FIRST_TOUCH_EVERY = 0.01     # s: contact checks while closing, for the angles at first touch
PUSHED_AWAY = 0.01           # m: the object moving more than this while the fingers close is "pushed away"
CONTACT_FORCE_MIN = 1e-3     # N: a Drake contact lighter than this is no touch
SINK_REPORTED = 0.001        # m: a hand part this deep in the object at the planned pose is named
# What the planner's closure should match in Drake.
TARGET_JOINT_ERROR_DEG = 3.0
TARGET_LINK_AGREEMENT = 0.90
TARGET_CLOSURE_AGREEMENT = 0.85
# How the object may move while the fingers close (``DrakeHandJudge``); the hold test always frees it.
OBJECT_MOTIONS = ("free", "still", "welded")
JOINT_NAMES = tuple(f"f{f}_{part}" for f in FINGERS for part in ("proximal", "distal"))
HAND_PARTS = LINKS + tuple(f"f{f}_knuckle" for f in (1, 2))


def _body_part(body_name: str) -> str | None:
    """The planner's link name (or a knuckle) of a hand body; None for other bodies."""
    if body_name == "bh_base":
        return "palm"
    if body_name.startswith("bh_finger"):
        return f"f{body_name[len('bh_finger')]}_{body_name.rsplit('_', 1)[1]}"
    return None


# --------------------------------------------------------------------------- the planner's side


@dataclass
class PlannerPoses:
    """The chosen candidates closed on the true mesh by the planner."""

    index: np.ndarray          # K candidate indices (into the 600)
    X_WP: np.ndarray           # K x 4 x 4 palm poses at contact
    spread: np.ndarray         # K
    joints: np.ndarray         # K x 7 (spread, prox1, dist1, ...)
    in_contact: np.ndarray     # K x 7: which links touch (LINKS order)
    epsilon: np.ndarray        # K, on the true shape
    candidates: int = 0
    reached: int = 0
    closure_fraction: float = 0.0   # of the reached candidates
    contact_points: np.ndarray | None = None    # K x slots x 3 on the mesh (NaN where none)
    contact_normals: np.ndarray | None = None   # K x slots x 3, outward
    contact_slots: np.ndarray | None = None     # K x slots bool: in contact


def choose_poses(closure: ClosureResult, epsilon: np.ndarray, count: int) -> np.ndarray:
    """``count`` reached candidates, half with epsilon > 0 and half without where both kinds
    exist (the rest from the other kind), each half spread evenly over the candidate list."""
    reached = np.flatnonzero(closure.touched[:, 0])
    good, bad = reached[epsilon[reached] > 0], reached[epsilon[reached] <= 0]
    n_good = min(len(good), max(count // 2, count - len(bad)))
    n_bad = min(len(bad), count - n_good)

    def spaced(items: np.ndarray, n: int) -> np.ndarray:
        if n <= 0:
            return np.zeros(0, int)
        return items[np.unique(np.linspace(0, len(items) - 1, n).round().astype(int))]

    return np.sort(np.concatenate([spaced(good, n_good), spaced(bad, n_bad)]))


def planner_poses(mesh: trimesh.Trimesh, count: int, mu: float = 1.0) -> tuple[PlannerPoses, object]:
    """The planner's 600 candidates around ``mesh`` closed on its signed distances; ``count`` of
    those that reach it (see ``choose_poses``). Returns the poses and the signed-distance grid."""
    from usn_drake.grasping.mesh_contacts import contacts_on_mesh
    from usn_drake.grasping.planner import default_candidates, score_closures
    from usn_drake.grasping.sdf import sdf_from_mesh

    sdf = sdf_from_mesh(mesh)
    cands = default_candidates(np.asarray(mesh.bounds))
    closure = contacts_on_mesh(close_hand(cands.X_WP, cands.spread, sdf), mesh)
    eps = score_closures(closure, sdf, mu, volume=False).epsilon[:, 0]
    pick = choose_poses(closure, eps, count)
    reached = closure.touched[:, 0]
    return PlannerPoses(pick, closure.X_WP[pick, 0], cands.spread[pick], closure.joints[pick, 0],
                        closure.link_touching[pick, 0], eps[pick], len(cands), int(reached.sum()),
                        float((eps[reached] > 0).mean()) if reached.any() else 0.0,
                        closure.contact_points[pick, 0], closure.contact_normals[pick, 0],
                        closure.in_contact[pick, 0]), sdf


# --------------------------------------------------------------------------- geometry: what sinks


def _box_surface_points(size: np.ndarray, spacing: float = 0.002) -> np.ndarray:
    """Points on the six faces of a box of full extents ``size`` centred at the origin."""
    half = np.asarray(size, float) / 2
    out = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        nu, nv = (max(2, int(np.ceil(2 * half[a] / spacing)) + 1) for a in (u, v))
        gu, gv = np.meshgrid(np.linspace(-half[u], half[u], nu), np.linspace(-half[v], half[v], nv), indexing="ij")
        for sign in (-1, 1):
            p = np.zeros((gu.size, 3))
            p[:, u], p[:, v], p[:, axis] = gu.ravel(), gv.ravel(), sign * half[axis]
            out.append(p)
    return np.concatenate(out)


def hand_part_points(joints: np.ndarray, spacing: float = 0.002) -> dict[str, np.ndarray]:
    """Surface points (palm frame) of every collision box of the hand model at ``joints`` (7)."""
    hand = default_hand()
    spread = float(joints[0])
    X_PL = {"bh_base": hand.X_P0["bh_base"]}
    for i, f in enumerate(FINGERS):
        X_PL.update(finger_link_poses(hand, f, spread, joints[1 + 2 * i], joints[2 + 2 * i]))
    out: dict[str, list] = {}
    for box in hand.boxes:
        if box.link not in X_PL:
            continue
        X = X_PL[box.link] @ box.X_LB
        p = _box_surface_points(box.size, spacing) @ X[:3, :3].T + X[:3, 3]
        out.setdefault(_body_part(box.link), []).append(p)
    return {k: np.concatenate(v) for k, v in out.items()}


def penetration(sdf, X_WP: np.ndarray, joints: np.ndarray) -> dict[str, float]:
    """How deep (m, >= 0) each hand part's collision box lies inside the shape of ``sdf`` with the
    palm at ``X_WP`` and the hand at ``joints``: 0 where it is outside."""
    parts = hand_part_points(joints)
    names = list(parts)
    counts = [len(parts[n]) for n in names]
    p_P = np.concatenate([parts[n] for n in names])
    p_W = p_P @ X_WP[:3, :3].T + X_WP[:3, 3]
    dist, _ = sdf.query(p_W[None].astype(np.float32))
    dist = dist.numpy()[0]
    out, start = {}, 0
    for n, k in zip(names, counts):
        out[n] = float(max(0.0, -dist[start:start + k].min()))
        start += k
    return out


# --------------------------------------------------------------------------- the Drake side


@dataclass
class DrakeClosure:
    joints: np.ndarray                 # 6: prox1, dist1, prox2, dist2, prox3, dist3 (rad)
    touching: dict[str, bool]          # HAND_PARTS -> touching after closing
    force: dict[str, float]            # HAND_PARTS -> contact force (N)
    initial_touching: list[str]        # parts in contact after the first step (the open hand at X_WP)
    pushed: float                      # m: the object's centre of mass moved while closing
    X_WO: np.ndarray                   # 4 x 4: the object's pose after closing (it started at identity)
    held: bool | None                  # None when the hold test did not run
    hold_shift: dict[str, float] = field(default_factory=dict)   # direction -> largest shift (m)
    failed_direction: str | None = None
    first_touch: np.ndarray | None = None   # 6: each finger's angles when one of its links first touched (NaN: never)
    released_shift: float = 0.0        # m: ``still`` only: how far the freed object settled before the hold test
    touching_settled: dict[str, bool] | None = None   # ``still`` only: HAND_PARTS touching once it settled
    # load (g) -> held in all six directions; a larger load is tried only once the smaller one held
    held_by_load: dict[float, bool] = field(default_factory=dict)
    sim_time: float = 0.0
    wall_time: float = 0.0

    @property
    def max_load_held(self) -> float:
        """The largest load (g) held in all six directions (0 when the first one was not)."""
        return max((g for g, ok in self.held_by_load.items() if ok), default=0.0)


def _hold_settings():
    """The station's plant config, Barrett driver and trial timing, from the default scenario."""
    from usn_drake.station.scenario import BarrettDriver, load_scenario

    scenario = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "default.yaml")
    driver = next(d for d in scenario.model_drivers.values() if isinstance(d, BarrettDriver))
    return scenario.plant_config, driver, scenario.trial


class DrakeHandJudge:
    """Closes the simulated BH8-282 on one object at given palm poses."""

    def __init__(self, name: str, mesh: trimesh.Trimesh, hold: bool = True, object_motion: str = "free",
                 object_modulus: float | None = None, hold_loads: tuple[float, ...] = HOLD_LOADS):
        """``object_motion`` (``OBJECT_MOTIONS``): ``free``, the fingers may push the object while
        they close; ``still``, its floating joint is locked while they close and unlocked for the
        hold test (the planner's static-object assumption, so the closure's geometry is judged
        apart from the object's motion); ``welded``, welded where it is, no hold test.
        ``object_modulus``: the object's hydroelastic modulus (Pa; default: the station's).
        ``hold_loads``: the hold test's loads in g, increasing; each from the closed state."""
        from usn_drake.data.object_model import OBJECT_HYDROELASTIC_MODULUS, ObjectModelOptions, build_object_model
        from usn_drake.data.ycb_masses import published_mass

        if object_motion not in OBJECT_MOTIONS:
            raise ValueError(f"object_motion must be one of {', '.join(OBJECT_MOTIONS)}, not {object_motion!r}")
        self.name, self.mesh, self.object_motion = name, mesh, object_motion
        self.hold_loads = check_hold_loads(hold_loads)
        self.hold = hold and object_motion != "welded"
        self.object_modulus = float(OBJECT_HYDROELASTIC_MODULUS if object_modulus is None else object_modulus)
        check_object_modulus(self.object_modulus)
        self.model = build_object_model(name, mesh, ObjectModelOptions(mass=published_mass(name),
                                                                     hydroelastic_modulus=self.object_modulus))
        self.plant_config, self.driver, self.trial = _hold_settings()

    def _build(self, X_WP: np.ndarray, spread: float):
        from pydrake.math import RigidTransform
        from pydrake.multibody.plant import AddMultibodyPlant
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.primitives import TrajectorySource
        from pydrake.trajectories import PiecewisePolynomial

        from usn_drake.station.builder import configure_barrett, make_parser
        from usn_drake.systems.drivers import BarrettMotorsToDesiredState

        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlant(self.plant_config, builder)
        parser = make_parser(plant)
        (hand,) = parser.AddModels(str(BARRETT_SDF))
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("bh_palm", hand), RigidTransform(X_WP))
        (obj,) = parser.AddModels(str(self.model.sdf_path))
        body = plant.GetBodyByName("object", obj)
        if self.object_motion == "welded":
            plant.WeldFrames(plant.world_frame(), body.body_frame(), RigidTransform())
        joints = configure_barrett(plant, hand, self.driver)
        motors = BarrettMotorsToDesiredState(joints)
        for j, q in zip(joints, motors.joint_targets(np.array([spread, 0.0, 0.0, 0.0]))):
            plant.GetJointByName(j, hand).set_default_angle(q)
        plant.GetJointByName("bh_finger2_spread", hand).set_default_angle(spread)
        plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
        plant.Finalize()
        floating = None
        if self.object_motion != "welded":
            plant.SetDefaultFloatingBaseBodyPose(body, RigidTransform())  # the mesh is in world coordinates
            floating = next(plant.get_joint(j) for j in plant.GetJointIndices(obj)
                            if plant.get_joint(j).child_body().index() == body.index())

        motors = builder.AddSystem(BarrettMotorsToDesiredState(joints))
        a, T = self.trial.finger_close_angle, self.trial.close_duration
        ramp = PiecewisePolynomial.FirstOrderHold([0.0, T], np.array([[spread, 0, 0, 0], [spread, a, a, a]]).T)
        command = builder.AddSystem(TrajectorySource(ramp))
        builder.Connect(command.get_output_port(), motors.get_input_port())
        builder.Connect(motors.get_output_port(), plant.get_desired_state_input_port(hand))
        builder.ExportInput(plant.get_applied_spatial_force_input_port(), "object_force")
        diagram = builder.Build()
        return diagram, plant, scene_graph, hand, body, floating

    def _contacts(self, plant, scene_graph, plant_context) -> dict[str, float]:
        """Contact force (N) on each hand part from the plant's contact results."""
        results = plant.get_contact_results_output_port().Eval(plant_context)
        inspector = scene_graph.model_inspector()
        force = {p: 0.0 for p in HAND_PARTS}

        def add(body_a, body_b, f: float) -> None:
            for b in (body_a, body_b):
                part = _body_part(b.name())
                if part is not None and part in force:
                    force[part] += f

        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            s = info.contact_surface()
            bodies = [plant.GetBodyFromFrameId(inspector.GetFrameId(g)) for g in (s.id_M(), s.id_N())]
            add(*bodies, float(np.linalg.norm(info.F_Ac_W().translational())))
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            add(plant.get_body(info.bodyA_index()), plant.get_body(info.bodyB_index()),
                float(np.linalg.norm(info.contact_force())))
        return force

    def close(self, X_WP: np.ndarray, spread: float) -> DrakeClosure:
        from pydrake.common.value import AbstractValue
        from pydrake.multibody.math import SpatialForce
        from pydrake.multibody.plant import ExternallyAppliedSpatialForce
        from pydrake.systems.analysis import Simulator

        t0 = time.perf_counter()
        diagram, plant, scene_graph, hand, body, floating = self._build(np.asarray(X_WP, float), float(spread))
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        plant_context = plant.GetMyMutableContextFromRoot(context)
        force_port = diagram.get_input_port(0)
        com_B = np.asarray(body.default_com())

        def object_force(f_W) -> AbstractValue:
            f = ExternallyAppliedSpatialForce()
            f.body_index, f.p_BoBq_B = body.index(), com_B
            f.F_Bq_W = SpatialForce(np.zeros(3), np.asarray(f_W, float))
            return AbstractValue.Make([f])

        force_port.FixValue(context, object_force(np.zeros(3)))
        if self.object_motion == "still":
            floating.Lock(plant_context)
        simulator.Initialize()

        def com_W() -> np.ndarray:
            return np.asarray(plant.EvalBodyPoseInWorld(plant_context, body).multiply(com_B))

        start = com_W()
        # A discrete plant's contact results come from its steps: the first one shows what the
        # open hand at X_WP already touches (or lies inside).
        simulator.AdvanceTo(plant.time_step())
        initial = [p for p, f in self._contacts(plant, scene_graph, plant_context).items() if f > CONTACT_FORCE_MIN]
        finger_joints = [plant.GetJointByName(f"bh_finger{f}_{part}_joint", hand)
                         for f in FINGERS for part in ("proximal", "distal")]

        def angles() -> np.ndarray:
            return np.array([j.get_angle(plant_context) for j in finger_joints])

        # Close in short steps, noting each finger's angles when one of its links first touches.
        first_touch = np.full(6, np.nan)
        t_closed = self.trial.close_duration + self.trial.settle_duration
        t = 0.0
        while t < t_closed - 1e-9:
            t = min(t + FIRST_TOUCH_EVERY, t_closed)
            simulator.AdvanceTo(t)
            touching = self._contacts(plant, scene_graph, plant_context)
            q = angles()
            for i, f in enumerate(FINGERS):
                if np.isnan(first_touch[2 * i]) and max(touching[f"f{f}_proximal"],
                                                        touching[f"f{f}_distal"]) > CONTACT_FORCE_MIN:
                    first_touch[2 * i:2 * i + 2] = q[2 * i:2 * i + 2]
        force = self._contacts(plant, scene_graph, plant_context)
        out = DrakeClosure(angles(), {p: f > CONTACT_FORCE_MIN for p, f in force.items()}, force, initial,
                           float(np.linalg.norm(com_W() - start)),
                           plant.EvalBodyPoseInWorld(plant_context, body).GetAsMatrix4(), None,
                           first_touch=first_touch)
        if self.object_motion == "still" and self.hold:
            # Freed, the object settles in the grip (the locked joint took whatever the squeezed
            # compliant contact pushed); the hold test starts from there.
            floating.Unlock(plant_context)
            t_closed += RELEASE_SETTLE
            simulator.AdvanceTo(t_closed)
            out.released_shift = float(np.linalg.norm(com_W() - start))
            out.touching_settled = {p: f > CONTACT_FORCE_MIN
                                    for p, f in self._contacts(plant, scene_graph, plant_context).items()}
        held_at = com_W()
        sim_time = t_closed
        if self.hold and any(out.touching.values()):
            closed = context.Clone()
            for g in self.hold_loads:
                held, failed, shifts, t_used = self._hold(simulator, context, closed, force_port, object_force, com_W,
                                                          plant, plant_context, body, t_closed, held_at, g)
                sim_time += t_used
                out.held_by_load[g] = held
                if g == self.hold_loads[0]:
                    out.held, out.failed_direction, out.hold_shift = held, failed, shifts
                if not held:
                    break
        elif self.hold:
            out.held = False
            out.failed_direction = "no contact"
        out.sim_time, out.wall_time = sim_time, time.perf_counter() - t0
        return out

    @staticmethod
    def _hold(simulator, context, closed, force_port, object_force, com_W, plant, plant_context, body,
              t_closed: float, held_at: np.ndarray, load_g: float):
        """One hold test from the closed state: ``load_g`` times the object's weight along each
        direction in turn. Returns (held, the direction that failed, shift per direction, sim time)."""
        load = body.default_mass() * GRAVITY * load_g
        shifts, used = {}, 0.0
        for name, d in HOLD_DIRECTIONS.items():
            context.SetTimeStateAndParametersFrom(closed)
            force_port.FixValue(context, object_force(load * np.asarray(d, float)))
            simulator.Initialize()
            shift, t = 0.0, t_closed
            while t < t_closed + HOLD_DURATION - 1e-9:
                t = min(t + HOLD_CHECK_EVERY, t_closed + HOLD_DURATION)
                simulator.AdvanceTo(t)
                shift = max(shift, float(np.linalg.norm(com_W() - held_at)))
                if shift > HOLD_TOLERANCE:
                    break
                speed = float(np.linalg.norm(plant.EvalBodySpatialVelocityInWorld(plant_context, body)
                                             .translational()))
                if t - t_closed >= HOLD_SETTLED_AFTER and shift + speed * HOLD_DURATION < HOLD_TOLERANCE / 2:
                    break  # at rest under a constant load: it stays (see HOLD_SETTLED_AFTER)
            used += t - t_closed
            shifts[name] = shift
            if shift > HOLD_TOLERANCE:
                return False, name, shifts, used
        return True, None, shifts, used


# --------------------------------------------------------------------------- comparison


@dataclass
class PoseComparison:
    object: str
    candidate: int
    spread: float
    planner_joints: np.ndarray          # 6 (rad)
    drake_joints: np.ndarray            # 6 (rad)
    planner_touching: dict[str, bool]   # LINKS
    drake: DrakeClosure
    planner_epsilon: float
    sink_planned: dict[str, float]      # depth (m) of each part at the planner's closed pose
    sink_open: dict[str, float]         # ... with the hand open at the planned palm pose
    diagnosis: list[str] = field(default_factory=list)
    # Torsion radius (m) -> can the planner's contacts, as soft fingers, resist the hold test's loads?
    planner_holds_with_torsion: dict[float, bool] = field(default_factory=dict)
    # Torsion radius (m) -> is the grasp force closure (epsilon > 0) with soft-finger contacts?
    planner_closes_with_torsion: dict[float, bool] = field(default_factory=dict)

    @property
    def joint_error_deg(self) -> np.ndarray:
        return np.rad2deg(np.abs(self.planner_joints - self.drake_joints))

    @property
    def first_touch_error_deg(self) -> np.ndarray:
        """|planner - Drake at the finger's first touch| (6, NaN where Drake's finger never touched)."""
        return np.rad2deg(np.abs(self.planner_joints - self.drake.first_touch))

    @property
    def links_agree(self) -> np.ndarray:
        """Per planner link: do both touch? The planner's palm link is everything rigid with the
        palm while the fingers close (palm face, thumb housing, knuckles), so Drake's palm counts
        as touching when any of those bodies does."""
        return self._agree(self.drake.touching)

    @property
    def links_agree_settled(self) -> np.ndarray:
        """The same once a ``still`` object was freed and settled in the grip (the fingers' squeeze
        can pull it onto the palm, which a locked object never touches unless pressed)."""
        return self._agree(self.drake.touching_settled or self.drake.touching)

    def _agree(self, touching: dict[str, bool]) -> np.ndarray:
        drake = dict(touching)
        drake["palm"] = drake["palm"] or drake["f1_knuckle"] or drake["f2_knuckle"]
        return np.array([self.planner_touching[l] == drake[l] for l in LINKS])

    @property
    def planner_closure(self) -> bool:
        return self.planner_epsilon > 0

    @property
    def closure_agrees(self) -> bool:
        return self.planner_closure == bool(self.drake.held)

    @property
    def badness(self) -> float:
        """For ordering disagreements: a closure verdict counts most, then links, then degrees."""
        return 100.0 * (not self.closure_agrees) + 20.0 * (~self.links_agree).sum() + self.joint_error_deg.sum()


def diagnose(c: PoseComparison) -> list[str]:
    """Short reasons, ``"kind: detail"``, for where the planner and Drake part ways on one pose."""
    out = []
    sunk = {p: d for p, d in c.sink_open.items() if d > SINK_REPORTED}
    if "palm" in sunk:
        out.append(f"palm sinks: the planner's palm is {1000 * sunk['palm']:.1f} mm inside the object at X_WP")
    knuckles = [p for p in ("f1_knuckle", "f2_knuckle") if p in sunk]
    if knuckles:
        out.append(f"knuckle sinks: {'/'.join(knuckles)} {1000 * max(sunk[k] for k in knuckles):.1f} mm inside "
                   "the object at X_WP")
    sunk_links = [p for p, d in c.sink_planned.items() if d > SINK_REPORTED and p in LINKS and p != "palm"]
    if sunk_links:
        out.append("link sinks: the planner closes " + ", ".join(f"{p} {1000 * c.sink_planned[p]:.1f} mm"
                                                               for p in sunk_links) + " into the object")
    if c.drake.pushed > PUSHED_AWAY:
        out.append(f"object pushed away: Drake's free object moved {100 * c.drake.pushed:.1f} cm while closing")
    err, first = c.joint_error_deg, c.first_touch_error_deg
    for i, f in enumerate(FINGERS):
        prox, dist = err[2 * i], err[2 * i + 1]
        link_p, link_d = f"f{f}_proximal", f"f{f}_distal"
        planner_free = not (c.planner_touching[link_p] or c.planner_touching[link_d])
        drake_free = not (c.drake.touching[link_p] or c.drake.touching[link_d])
        if planner_free and drake_free:
            if max(prox, dist) > TARGET_JOINT_ERROR_DEG:
                out.append(f"free finger: f{f} touches nothing; the planner closes it to the joint limit, "
                           f"Drake's motor to {np.rad2deg(c.drake_joints[2 * i]):.0f} deg")
        elif prox > TARGET_JOINT_ERROR_DEG:
            at_touch = first[2 * i]
            out.append(f"finger stops elsewhere: f{f} proximal {prox:.0f} deg off"
                       + (f" ({at_touch:.0f} deg off when Drake's finger first touched: squeezed on after)"
                          if np.isfinite(at_touch) and at_touch < prox - TARGET_JOINT_ERROR_DEG else ""))
        elif dist > TARGET_JOINT_ERROR_DEG:
            out.append(f"distal breakaway differs: f{f} distal {dist:.0f} deg off")
    for l, agree in zip(LINKS, c.links_agree):
        if not agree:
            out.append(f"planner contact Drake lacks: {l}" if c.planner_touching[l] else
                       f"Drake contact the planner misses: {l} ({c.drake.force[l]:.1f} N)")
    if not c.closure_agrees:
        out.append(f"closure: planner force closure (eps {c.planner_epsilon:.3f}), Drake drops it "
                   f"({c.drake.failed_direction})" if c.planner_closure else
                   "closure: planner no force closure, Drake holds in all six directions")
    return out


def _reason_counts(rows: list[PoseComparison]) -> dict[str, int]:
    """On how many poses each kind of reason appears."""
    counts: dict[str, int] = {}
    for r in rows:
        for kind in {d.split(":", 1)[0] if not d.startswith("closure") else d.split("(")[0].strip()
                     for d in r.diagnosis}:
            counts[kind] = counts.get(kind, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: -kv[1]))


def check_hold_loads(loads) -> tuple[float, ...]:
    """The hold test's loads (g): finite, positive and strictly increasing, at least one."""
    loads = tuple(float(g) for g in loads)
    if not loads or not all(np.isfinite(g) and g > 0 for g in loads) or any(b <= a for a, b in zip(loads, loads[1:])):
        raise ValueError(f"hold loads must be one or more finite positive multiples of g in increasing order, got "
                         f"{', '.join(map(str, loads)) or 'none'}")
    if len({f"{g:g}" for g in loads}) < len(loads):    # the JSON's keys would collide
        raise ValueError(f"hold loads {', '.join(map(str, loads))} are too close to tell apart in the results")
    return loads


def check_object_modulus(modulus: float) -> None:
    """The range scenarios accept for ``object.hydroelastic_modulus``."""
    from usn_drake.data.object_model import OBJECT_MODULUS_RANGE

    lo, hi = OBJECT_MODULUS_RANGE
    if not np.isfinite(modulus) or not lo <= modulus <= hi:
        raise ValueError(f"object modulus must be between {lo:g} and {hi:g} Pa, not {modulus!r}")


def planner_holds_with_torsion(planned: PlannerPoses, k: int, mesh: trimesh.Trimesh, mu: float) -> dict[float, bool]:
    """Whether pose ``k``'s planner contacts resist the hold test's six loads (the object's weight
    along +-x, +-y, +-z at its centre of mass) as point contacts (0) and as soft fingers of each
    ``TORSION_RADII``: Drake's contact patches resist twists that epsilon's point contacts do not."""
    from usn_drake.grasping.quality import resists_loads

    m = planned.contact_slots[k]
    loads = np.hstack([np.asarray(list(HOLD_DIRECTIONS.values()), float), np.zeros((len(HOLD_DIRECTIONS), 3))])
    return {r: resists_loads(planned.contact_points[k][m], planned.contact_normals[k][m], mesh.center_mass,
                             loads, mu, r) for r in (0.0,) + TORSION_RADII}


def planner_closes_with_torsion(planned: PlannerPoses, k: int, sdf, mu: float) -> dict[float, bool]:
    """Whether pose ``k``'s planner contacts are force closure (epsilon > 0, qhull, on the planner's
    torque scale) as soft fingers of each ``TORSION_RADII``; 0 is the planner's own verdict."""
    from usn_drake.grasping.quality import contact_wrenches, grasp_quality
    from usn_drake.grasping.wrench_space import ZERO

    m = planned.contact_slots[k]
    points, normals = planned.contact_points[k][m], planned.contact_normals[k][m]
    stats = sdf.stats[0]
    out = {0.0: bool(planned.epsilon[k] > 0)}
    for r in TORSION_RADII:
        if len(points) < 2:
            out[r] = False
            continue
        scale = np.abs(contact_wrenches(points, normals, stats.centroid, stats.max_radius, mu, torsion_radius=r)).max()
        eps = grasp_quality(points, normals, stats.centroid, stats.max_radius, mu, torsion_radius=r).epsilon
        out[r] = bool(eps > ZERO * scale)   # the kernel's threshold: qhull's joggle leaves ~1e-10 on the boundary
    return out


def compare_object(name: str, mesh: trimesh.Trimesh, poses: int, mu: float = 1.0, progress=None,
                   object_motion: str = "free", object_modulus: float | None = None,
                   hold_loads: tuple[float, ...] = HOLD_LOADS) -> dict:
    """Planner vs Drake on ``poses`` palm poses of one object: per-pose comparisons and timings."""
    t = time.perf_counter()
    planned, sdf = planner_poses(mesh, poses, mu)
    t_planner = time.perf_counter() - t
    judge = DrakeHandJudge(name, mesh, object_motion=object_motion, object_modulus=object_modulus,
                           hold_loads=hold_loads)
    rows = []
    for k in range(len(planned.index)):
        drake = judge.close(planned.X_WP[k], planned.spread[k])
        j = planned.joints[k]
        open_joints = np.concatenate([[j[0]], np.tile([0.0, DISTAL_COUPLING_OFFSET], 3)])
        c = PoseComparison(name, int(planned.index[k]), float(planned.spread[k]), j[1:].copy(), drake.joints,
                           dict(zip(LINKS, map(bool, planned.in_contact[k]))), drake, float(planned.epsilon[k]),
                           penetration(sdf, planned.X_WP[k], j), penetration(sdf, planned.X_WP[k], open_joints),
                           planner_holds_with_torsion=planner_holds_with_torsion(planned, k, mesh, mu),
                           planner_closes_with_torsion=planner_closes_with_torsion(planned, k, sdf, mu))
        c.diagnosis = diagnose(c)
        rows.append(c)
        if progress:
            progress(f"{name} pose {k + 1}/{len(planned.index)}: joint error {np.median(c.joint_error_deg):.1f} deg,"
                     f" links {c.links_agree.mean():.2f}, planner closure {c.planner_closure} / Drake held "
                     f"{drake.held} ({drake.wall_time:.1f} s)")
    return {"name": name, "planned": planned, "rows": rows, "planner_s": t_planner,
            "drake_s": sum(r.drake.wall_time for r in rows), "sim_s": sum(r.drake.sim_time for r in rows)}


def _summary(rows: list[PoseComparison], hold_loads: tuple[float, ...] = HOLD_LOADS) -> dict:
    if not rows:
        return {"poses": 0}
    err = np.concatenate([r.joint_error_deg for r in rows])
    both = [r.joint_error_deg[2 * i:2 * i + 2] for r in rows for i, f in enumerate(FINGERS)
            if (r.planner_touching[f"f{f}_proximal"] or r.planner_touching[f"f{f}_distal"])
            and (r.drake.touching[f"f{f}_proximal"] or r.drake.touching[f"f{f}_distal"])]
    first = np.concatenate([r.first_touch_error_deg for r in rows])
    first = first[np.isfinite(first)]
    links = np.stack([r.links_agree for r in rows])
    settled = np.stack([r.links_agree_settled for r in rows])
    planner_c = np.array([r.planner_closure for r in rows])
    held = np.array([bool(r.drake.held) for r in rows])
    return {
        "poses": len(rows),
        "median_joint_error_deg": round(float(np.median(err)), 2),
        "mean_joint_error_deg": round(float(err.mean()), 2),
        "median_joint_error_deg_fingers_touching_in_both": round(float(np.median(np.concatenate(both))), 2)
        if both else None,
        # Drake's fingers squeeze on after they touch: the angles when each finger first touched
        # separate where the planner puts the contact from how far the driver then pushes.
        "median_joint_error_deg_at_drake_first_touch": round(float(np.median(first)), 2) if len(first) else None,
        "link_agreement": round(float(links.mean()), 3),
        "link_agreement_per_link": {l: round(float(links[:, i].mean()), 3) for i, l in enumerate(LINKS)},
        "link_agreement_settled": round(float(settled.mean()), 3),
        "link_agreement_settled_per_link": {l: round(float(settled[:, i].mean()), 3) for i, l in enumerate(LINKS)},
        # Of the poses the planner calls force closure, the share Drake holds (what ranking relies on).
        "drake_holds_when_planner_closes": round(float(held[planner_c].mean()), 3) if planner_c.any() else None,
        "closure_agreement": round(float((planner_c == held).mean()), 3),
        # The same verdict from the hold test's own six loads, the planner's contacts as point
        # contacts (0 mm: no twist resisted) and as soft fingers of each radius.
        "hold_agreement_by_torsion_radius_mm": {
            f"{1000 * radius:g}": round(float(np.mean([r.planner_holds_with_torsion[radius] == bool(r.drake.held)
                                                       for r in rows])), 3)
            for radius in (0.0,) + TORSION_RADII if all(radius in r.planner_holds_with_torsion for r in rows)},
        # Force closure itself with soft-finger contacts (epsilon > 0 of the soft wrench space).
        "closure_agreement_by_torsion_radius_mm": {
            f"{1000 * radius:g}": round(float(np.mean([r.planner_closes_with_torsion[radius] == bool(r.drake.held)
                                                       for r in rows])), 3)
            for radius in (0.0,) + TORSION_RADII if all(radius in r.planner_closes_with_torsion for r in rows)},
        "closure_confusion": {"planner_yes_drake_held": int((planner_c & held).sum()),
                              "planner_yes_drake_dropped": int((planner_c & ~held).sum()),
                              "planner_no_drake_held": int((~planner_c & held).sum()),
                              "planner_no_drake_dropped": int((~planner_c & ~held).sum())},
        **({"hold_ladder": hold_ladder(rows, hold_loads)} if len(hold_loads) > 1 else {}),
        "pushed_away_fraction": round(float(np.mean([r.drake.pushed > PUSHED_AWAY for r in rows])), 3),
        "median_released_shift_mm": round(1000 * float(np.median([r.drake.released_shift for r in rows])), 2),
        "palm_sinks_fraction": round(float(np.mean([r.sink_open.get("palm", 0) > SINK_REPORTED for r in rows])), 3),
        "knuckle_touch_fraction": round(float(np.mean([r.drake.touching["f1_knuckle"] or r.drake.touching["f2_knuckle"]
                                                       for r in rows])), 3),
    }


def hold_ladder(rows: list[PoseComparison], loads: tuple[float, ...]) -> dict:
    """How the planner's epsilon predicts the load each grasp holds in Drake: per load, the share
    held, the agreement of force closure (epsilon > 0) with "held", and the AUROC of epsilon
    itself for it (0.5: no better than chance; undefined when every grasp or none holds); and the
    Spearman correlation of epsilon with the largest load held."""
    from scipy.stats import mannwhitneyu, spearmanr

    eps = np.array([r.planner_epsilon for r in rows])
    best = np.array([r.drake.max_load_held for r in rows])
    per_load = {}
    for g in loads:
        held = best >= g   # a pose stopped below g did not hold g
        auroc = None
        if 0 < held.sum() < len(held):
            u = mannwhitneyu(eps[held], eps[~held], alternative="two-sided").statistic
            auroc = round(float(u / (held.sum() * (~held).sum())), 3)
        per_load[f"{g:g}"] = {"held_fraction": round(float(held.mean()), 3),
                              "closure_agreement": round(float(((eps > 0) == held).mean()), 3),
                              "epsilon_auroc": auroc}
    rho = spearmanr(eps, best).statistic if np.ptp(best) > 0 and np.ptp(eps) > 0 else float("nan")
    return {"per_load_g": per_load,
            "epsilon_vs_max_load_spearman": None if not np.isfinite(rho) else round(float(rho), 3),
            "median_max_load_g": {"planner_closes": float(np.median(best[eps > 0])) if (eps > 0).any() else None,
                                  "planner_open": float(np.median(best[eps <= 0])) if (eps <= 0).any() else None}}


def _row_json(r: PoseComparison) -> dict:
    return {"object": r.object, "candidate": r.candidate, "spread": round(r.spread, 4),
            "joint_error_deg": dict(zip(JOINT_NAMES, np.round(r.joint_error_deg, 1).tolist())),
            "planner_joints_deg": np.round(np.rad2deg(r.planner_joints), 1).tolist(),
            "drake_joints_deg": np.round(np.rad2deg(r.drake_joints), 1).tolist(),
            "drake_first_touch_deg": [None if not np.isfinite(v) else round(float(v), 1)
                                      for v in np.rad2deg(r.drake.first_touch)],
            "planner_links": [l for l in LINKS if r.planner_touching[l]],
            "drake_links": [p for p in HAND_PARTS if r.drake.touching[p]],
            "drake_links_settled": None if r.drake.touching_settled is None else
            [p for p in HAND_PARTS if r.drake.touching_settled[p]],
            "drake_initial_contacts": r.drake.initial_touching,
            "planner_epsilon": round(r.planner_epsilon, 5), "drake_held": r.drake.held,
            "drake_held_by_load_g": {f"{g:g}": v for g, v in r.drake.held_by_load.items()},
            "planner_holds_by_torsion_radius_mm": {f"{1000 * k:g}": v for k, v in r.planner_holds_with_torsion.items()},
            "planner_closes_by_torsion_radius_mm": {f"{1000 * k:g}": v for k, v in r.planner_closes_with_torsion.items()},
            "drake_failed_direction": r.drake.failed_direction,
            "drake_pushed_cm": round(100 * r.drake.pushed, 2),
            "drake_released_shift_mm": round(1000 * r.drake.released_shift, 2),
            "sink_open_mm": {p: round(1000 * d, 1) for p, d in r.sink_open.items() if d > 0},
            "sink_planned_mm": {p: round(1000 * d, 1) for p, d in r.sink_planned.items() if d > 0},
            "diagnosis": r.diagnosis}


def _compare_named(name: str, poses: int, mu: float, object_motion: str, object_modulus: float | None,
                   hold_loads: tuple[float, ...]) -> dict:
    from usn_drake.data import catalog

    return compare_object(name, catalog.load_object(name), poses, mu, object_motion=object_motion,
                          object_modulus=object_modulus, hold_loads=hold_loads)


def bench_fidelity(objects: tuple[str, ...] = DEFAULT_OBJECTS, poses: int = DEFAULT_POSES, mu: float = 1.0,
                   worst: int = 15, workers: int = 1, progress=None, object_motion: str = "free",
                   object_modulus: float | None = None, hold_loads: tuple[float, ...] = HOLD_LOADS) -> dict:
    """Planner vs Drake closure on ``objects`` x ``poses``: the JSON of ``usn-drake bench fidelity``.

    ``workers`` > 1 closes the objects in that many processes (one object each at a time);
    ``object_motion`` is the judge's (``DrakeHandJudge``): ``free`` or ``still`` while closing;
    ``object_modulus`` the objects' hydroelastic modulus in Pa (default: the station's);
    ``hold_loads`` the hold test's loads in g (``hold_ladder`` in the summary when more than one)."""
    if object_motion not in OBJECT_MOTIONS[:2]:
        raise ValueError(f"object_motion must be free or still, not {object_motion!r}")
    from usn_drake.app.machine import machine_info
    from usn_drake.data import catalog
    from usn_drake.data.object_model import OBJECT_HYDROELASTIC_MODULUS, ObjectModelOptions
    from usn_drake.data.ycb_masses import published_mass

    object_modulus = float(OBJECT_HYDROELASTIC_MODULUS if object_modulus is None else object_modulus)
    check_object_modulus(object_modulus)
    hold_loads = check_hold_loads(hold_loads)

    t0 = time.perf_counter()
    per_object, rows, timings = {}, [], {}
    if workers > 1 and len(objects) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # Build each object model once up front (CoACD), so workers never race to write the cache.
        for name in objects:
            from usn_drake.data.object_model import build_object_model

            build_object_model(name, catalog.load_object(name), ObjectModelOptions(
                mass=published_mass(name), hydroelastic_modulus=object_modulus))
        with ProcessPoolExecutor(min(workers, len(objects)), mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_compare_named, name, poses, mu, object_motion, object_modulus, hold_loads) for name in objects]
            results = []
            for name, future in zip(objects, futures):
                results.append(future.result())
                if progress:
                    progress(f"{name}: {len(results[-1]['rows'])} poses closed in Drake "
                             f"({results[-1]['drake_s']:.0f} s), {time.perf_counter() - t0:.0f} s so far")
    else:
        results = (compare_object(name, catalog.load_object(name), poses, mu, progress, object_motion, object_modulus,
                                  hold_loads) for name in objects)
    for name, result in zip(objects, results):
        p = result["planned"]
        per_object[name] = {**_summary(result["rows"], hold_loads), "candidates": p.candidates, "reached": p.reached,
                            "reached_with_closure_fraction": round(p.closure_fraction, 3)}
        timings[name] = {"planner_s": round(result["planner_s"], 2), "drake_s": round(result["drake_s"], 2),
                         "simulated_s": round(result["sim_s"], 2)}
        rows += result["rows"]
    overall = _summary(rows, hold_loads)
    met = {"joint_error": overall.get("median_joint_error_deg", np.inf) <= TARGET_JOINT_ERROR_DEG,
           "link_agreement": overall.get("link_agreement", 0) >= TARGET_LINK_AGREEMENT,
           "closure_agreement": overall.get("closure_agreement", 0) >= TARGET_CLOSURE_AGREEMENT}
    worst_rows = sorted(rows, key=lambda r: -r.badness)[:worst]
    total = time.perf_counter() - t0
    return {"benchmark": "fidelity", "objects": list(objects), "poses_per_object": poses, "mu": mu,
            "workers": workers, "object_motion": object_motion, "object_hydroelastic_modulus_pa": object_modulus,
            "setup": {"hold_directions": list(HOLD_DIRECTIONS), "hold_duration_s": HOLD_DURATION,
                      "hold_loads_g": list(hold_loads),
                      "hold_tolerance_m": HOLD_TOLERANCE, "contact_force_min_N": CONTACT_FORCE_MIN,
                      "close": "flexion motors ramped to the trial's finger_close_angle over close_duration, "
                               "then settle_duration; gravity off; palm welded at the planner's X_WP; "
                               + ("the object free" if object_motion == "free" else
                                  "the object's floating joint locked while closing, unlocked for the hold test")},
            "overall": overall,
            "targets": {"median_joint_error_deg": TARGET_JOINT_ERROR_DEG, "link_agreement": TARGET_LINK_AGREEMENT,
                        "closure_agreement": TARGET_CLOSURE_AGREEMENT},
            "targets_met": met, "per_object": per_object, "reasons": _reason_counts(rows),
            "biggest_disagreements": [_row_json(r) for r in worst_rows],
            "poses": [_row_json(r) for r in rows],
            "timings": {**timings, "total_s": round(total, 1),
                        "drake_s_per_pose": round(sum(r.drake.wall_time for r in rows) / max(len(rows), 1), 2)},
            "machine": machine_info()}
