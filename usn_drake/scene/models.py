"""A scenario's models in a Drake plant: the shipped model files, the directives, the table, the hand.

The station, the hardware twin's plant, the motion planner's robot plant and the
rollouts' reduced scene all load their models here, so each sees the same robot.
"""

from __future__ import annotations

from pathlib import Path

from pydrake.multibody.parsing import ModelDirectives, Parser, ProcessModelDirectives
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointActuatorIndex, PdControllerGains

from usn_drake.errors import ScenarioError
from usn_drake.scene.schema import BarrettDriver, Scenario

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"


def _actuator_indices(plant: MultibodyPlant, instance) -> list[JointActuatorIndex]:
    """The instance's actuators in index order (GetJointActuatorIndices is empty before Finalize)."""
    return [JointActuatorIndex(i) for i in range(plant.num_actuators())
            if plant.get_joint_actuator(JointActuatorIndex(i)).model_instance() == instance]


def actuated_joint_names(plant: MultibodyPlant, instance) -> list[str]:
    """The instance's actuated joints, in actuator order (also before Finalize)."""
    return [plant.get_joint_actuator(i).joint().name() for i in _actuator_indices(plant, instance)]


def set_pd_gains(plant: MultibodyPlant, instance, kp, kd) -> None:
    """The PD gains of the instance's actuators, in actuator order (before Finalize)."""
    for i, index in enumerate(_actuator_indices(plant, instance)):
        plant.get_mutable_joint_actuator(index).set_controller_gains(PdControllerGains(p=kp[i], d=kd[i]))


def _barrett_gains(driver: BarrettDriver, joints: list[str]) -> tuple[list[float], list[float]]:
    kp = [driver.kp_spread if j.endswith("_spread") else driver.kp_finger for j in joints]
    kd = [driver.kd_spread if j.endswith("_spread") else driver.kd_finger for j in joints]
    return kp, kd


def configure_barrett(plant: MultibodyPlant, instance, driver: BarrettDriver) -> list[str]:
    """The hand's PD gains and its grip (before Finalize): each proximal actuator's effort limit
    is ``driver.grip_torque`` and each distal one's half of it, so a stopped finger squeezes with
    that torque however far its motor target runs on. Returns the actuated joints' names."""
    joints = actuated_joint_names(plant, instance)
    set_pd_gains(plant, instance, *_barrett_gains(driver, joints))
    for name, index in zip(joints, _actuator_indices(plant, instance)):
        if name.endswith("_proximal_joint") or name.endswith("_distal_joint"):
            limit = driver.grip_torque * (0.5 if name.endswith("_distal_joint") else 1.0)
            plant.get_mutable_joint_actuator(index).set_effort_limit(limit)
    return joints


def make_parser(plant: MultibodyPlant) -> Parser:
    """A parser that resolves ``package://usn_drake/...`` to the shipped ``models/``."""
    parser = Parser(plant)
    parser.package_map().Add("usn_drake", str(MODELS_DIR))
    return parser


def add_directive_models(plant: MultibodyPlant, scenario: Scenario) -> Parser:
    """The scenario's directives' models (robot, hand, table) into ``plant``: the one place a
    scenario's directives become models (the station, the hardware twin's plant and the motion
    planner's robot plant all come here). Returns the parser, for more models."""
    parser = make_parser(plant)
    try:
        ProcessModelDirectives(ModelDirectives(directives=scenario.directives), parser)
    except Exception as exc:
        raise ScenarioError(f"directives: {exc}") from None
    return parser


def table_top_z(plant: MultibodyPlant, scenario: Scenario) -> float:
    """World height of the table top: the z = 0 plane of ``scenario.table_frame`` (welded by the directives)."""
    model, _, frame = scenario.table_frame.partition("::")
    if not plant.HasModelInstanceNamed(model) or not plant.HasFrameNamed(frame, plant.GetModelInstanceByName(model)):
        raise ScenarioError(f"table_frame: no frame {scenario.table_frame!r} in the directives' models")
    X_WT = plant.GetFrameByName(frame, plant.GetModelInstanceByName(model)).CalcPoseInWorld(plant.CreateDefaultContext())
    if abs(X_WT.rotation().matrix()[2, 2] - 1.0) > 1e-6:
        raise ScenarioError(f"table_frame: {scenario.table_frame!r} must have its z axis up")
    return float(X_WT.translation()[2])
