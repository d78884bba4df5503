"""The hand-alone closure scene: the simulated BH8-282 with its palm welded at a pose, the
object beside it, the station's Barrett driver ramping the fingers closed; and the simulator
around it, with what the judge reads and applies as it runs."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from usn_drake.benchmarks.fidelity.settings import CONTACT_FORCE_MIN, HAND_PARTS, body_part
from usn_drake.grasping.hand_model import BARRETT_SDF, FINGERS


class HandScene(NamedTuple):
    diagram: object
    plant: object
    scene_graph: object
    hand: object        # the hand's model instance
    body: object        # the object's body
    floating: object    # the object's floating joint; None when it is welded


def build_hand_scene(plant_config, driver, trial, object_sdf, object_motion: str, X_WP: np.ndarray,
                     spread: float) -> HandScene:
    """The station's plant (``plant_config``) with only the hand and the object: the palm frame
    ``bh_palm`` welded at ``X_WP``, gravity off, the object (``object_sdf``, its mesh in world
    coordinates) welded or free as ``object_motion`` says, the hand's ``driver`` fed the spread and
    the flexion motors ramped to ``trial.finger_close_angle`` over ``trial.close_duration``. The
    diagram's input 0 is a spatial force on the object."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import AddMultibodyPlant
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from usn_drake.scene.barrett_motors import BarrettMotorsToDesiredState
    from usn_drake.scene.models import configure_barrett, make_parser

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(plant_config, builder)
    parser = make_parser(plant)
    (hand,) = parser.AddModels(str(BARRETT_SDF))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("bh_palm", hand), RigidTransform(X_WP))
    (obj,) = parser.AddModels(str(object_sdf))
    body = plant.GetBodyByName("object", obj)
    if object_motion == "welded":
        plant.WeldFrames(plant.world_frame(), body.body_frame(), RigidTransform())
    joints = configure_barrett(plant, hand, driver)
    motors = BarrettMotorsToDesiredState(joints)
    for j, q in zip(joints, motors.joint_targets(np.array([spread, 0.0, 0.0, 0.0]))):
        plant.GetJointByName(j, hand).set_default_angle(q)
    plant.GetJointByName("bh_finger2_spread", hand).set_default_angle(spread)
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    plant.Finalize()
    floating = None
    if object_motion != "welded":
        plant.SetDefaultFloatingBaseBodyPose(body, RigidTransform())  # the mesh is in world coordinates
        floating = next(plant.get_joint(j) for j in plant.GetJointIndices(obj)
                        if plant.get_joint(j).child_body().index() == body.index())

    motors = builder.AddSystem(BarrettMotorsToDesiredState(joints))
    a, T = trial.finger_close_angle, trial.close_duration
    ramp = PiecewisePolynomial.FirstOrderHold([0.0, T], np.array([[spread, 0, 0, 0], [spread, a, a, a]]).T)
    command = builder.AddSystem(TrajectorySource(ramp))
    builder.Connect(command.get_output_port(), motors.get_input_port())
    builder.Connect(motors.get_output_port(), plant.get_desired_state_input_port(hand))
    builder.ExportInput(plant.get_applied_spatial_force_input_port(), "object_force")
    diagram = builder.Build()
    return HandScene(diagram, plant, scene_graph, hand, body, floating)


def contact_forces(plant, scene_graph, plant_context) -> dict[str, float]:
    """Contact force (N) on each hand part from the plant's contact results."""
    results = plant.get_contact_results_output_port().Eval(plant_context)
    inspector = scene_graph.model_inspector()
    force = {p: 0.0 for p in HAND_PARTS}

    def add(body_a, body_b, f: float) -> None:
        for b in (body_a, body_b):
            part = body_part(b.name())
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


class HandSim:
    """A ``HandScene`` in its simulator, initialised with no force on the object (its floating
    joint locked when ``lock_object``)."""

    def __init__(self, scene: HandScene, lock_object: bool = False):
        from pydrake.systems.analysis import Simulator

        self.scene = scene
        self.simulator = Simulator(scene.diagram)
        self.context = self.simulator.get_mutable_context()
        self.plant_context = scene.plant.GetMyMutableContextFromRoot(self.context)
        self.com_B = np.asarray(scene.body.default_com())
        self.finger_joints = [scene.plant.GetJointByName(f"bh_finger{f}_{part}_joint", scene.hand)
                              for f in FINGERS for part in ("proximal", "distal")]
        self.push(np.zeros(3))
        if lock_object:
            scene.floating.Lock(self.plant_context)
        self.simulator.Initialize()

    def push(self, f_W: np.ndarray) -> None:
        """From now on, the force ``f_W`` (N, world frame) on the object's centre of mass."""
        from pydrake.common.value import AbstractValue
        from pydrake.multibody.math import SpatialForce
        from pydrake.multibody.plant import ExternallyAppliedSpatialForce

        f = ExternallyAppliedSpatialForce()
        f.body_index, f.p_BoBq_B = self.scene.body.index(), self.com_B
        f.F_Bq_W = SpatialForce(np.zeros(3), np.asarray(f_W, float))
        self.scene.diagram.get_input_port(0).FixValue(self.context, AbstractValue.Make([f]))

    def advance_to(self, t: float) -> None:
        self.simulator.AdvanceTo(t)

    def com_W(self) -> np.ndarray:
        """The object's centre of mass in the world."""
        return np.asarray(self.scene.plant.EvalBodyPoseInWorld(self.plant_context, self.scene.body)
                          .multiply(self.com_B))

    def object_pose(self) -> np.ndarray:
        return self.scene.plant.EvalBodyPoseInWorld(self.plant_context, self.scene.body).GetAsMatrix4()

    def object_speed(self) -> float:
        """The object's translational speed (m/s)."""
        return float(np.linalg.norm(self.scene.plant.EvalBodySpatialVelocityInWorld(
            self.plant_context, self.scene.body).translational()))

    def angles(self) -> np.ndarray:
        """The six finger joints' angles (proximal, distal of each finger)."""
        return np.array([j.get_angle(self.plant_context) for j in self.finger_joints])

    def contacts(self) -> dict[str, float]:
        """Contact force (N) on each hand part at the last step."""
        return contact_forces(self.scene.plant, self.scene.scene_graph, self.plant_context)

    def touching(self) -> dict[str, bool]:
        """Which hand parts touch the object at the last step."""
        return {p: f > CONTACT_FORCE_MIN for p, f in self.contacts().items()}

    def unlock_object(self) -> None:
        self.scene.floating.Unlock(self.plant_context)

    def snapshot(self):
        """A copy of the whole context, for ``restart``."""
        return self.context.Clone()

    def restart(self, snapshot, f_W: np.ndarray) -> None:
        """Back to the time, state and parameters of ``snapshot``, with the force ``f_W`` on the
        object, and the simulator initialised again."""
        self.context.SetTimeStateAndParametersFrom(snapshot)
        self.push(f_W)
        self.simulator.Initialize()
