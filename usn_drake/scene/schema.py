"""The scenario's typed sections: the schema a scenario file is loaded into.

Drake's hardware_sim sections (plant, simulator, directives, cameras, drivers,
visualisation) plus this project's own (``object``, ``perception``,
``completion``, ``grasping``, ``trial``). The station loads and checks files
against it (``station.scenario``); the motion planner and the rollouts read the
same sections, so the schema sits below planning, systems and the station, and
imports none of them.
"""

# No "from __future__ import annotations": pydrake.yaml reads field types at run time.

import dataclasses as dc
import typing

from pydrake.lcm import DrakeLcmParams
from pydrake.multibody.parsing import ModelDirective
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.sensors import CameraConfig
from pydrake.visualization import VisualizationConfig

from usn_drake.data.object_model import OBJECT_HYDROELASTIC_MODULUS
from usn_drake.grasping.robust import RobustGraspSettings


@dc.dataclass
class PandaDriver:
    """Joint-position control of the Panda.

    In simulation the plant's own implicit PD controllers track the command
    (stable at any gain with SAP). ``lcm_bus`` names the bus in ``lcm_buses``
    that the hardware interface's messages travel on (unused in simulation).
    ``status_timeout``: on hardware, seconds without a new status (its ``utime``
    standing still) after which the robot counts as stopped and the run stops.
    """

    hand_model_name: str = "barrett"
    lcm_bus: str = "default"
    status_timeout: float = 0.25
    kp: typing.List[float] = dc.field(default_factory=lambda: [2000.0, 2000.0, 2000.0, 2000.0, 500.0, 500.0, 500.0])
    kd: typing.List[float] = dc.field(default_factory=lambda: [120.0, 120.0, 120.0, 120.0, 30.0, 30.0, 30.0])
    initial_position: typing.List[float] = dc.field(
        default_factory=lambda: [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398])


@dc.dataclass
class BarrettDriver:
    """The BH8-282's four motors (spread, three flexion motors).

    The driver maps each flexion motor angle to its finger's proximal joint and,
    through the distal coupling, to its distal joint; because the distal target
    follows the motor and not the (possibly stalled) proximal link, breakaway
    happens by itself.
    """

    lcm_bus: str = "default"
    status_timeout: float = 0.25      # s without a new status on hardware: the hand has stopped (as the Panda's)
    kp_spread: float = 20.0
    kd_spread: float = 1.0
    kp_finger: float = 10.0
    kd_finger: float = 0.3
    initial_spread: float = 0.0
    # Nm: the most each proximal joint pushes with once its finger is stopped (the squeeze); the
    # distal joints get half, as the model's own effort limits (5 and 2.5 Nm).
    grip_torque: float = 5.0


DriverConfig = typing.Union[PandaDriver, BarrettDriver]


@dc.dataclass
class ObjectConfig:
    """The object on the table: a YCB object by name, or any watertight mesh file."""

    source: str = "ycb"            # "ycb" | "mesh"
    name: str = "006_mustard_bottle"
    mesh_file: str = ""            # for source "mesh": .obj/.stl/.ply, metres
    # Footprint centre on the table top (world x, y) and heading about z.
    x: float = 0.55
    y: float = 0.0
    yaw_deg: float = 0.0
    mass: float = 0.0              # kg; 0: a YCB object's published mass, else density x volume
    density: float = 500.0         # kg/m^3: objects without a mass (meshes, unlisted YCB objects)
    friction: float = 1.0
    # Pa: the object's compliance in Drake's hydroelastic contact (the hand is rigid).
    hydroelastic_modulus: float = OBJECT_HYDROELASTIC_MODULUS


@dc.dataclass
class PerceptionConfig:
    """Which camera sees the object and how its cloud is cut out of the scene."""

    camera: str = "camera_left"
    # World-frame box the object must lie in; everything else is dropped.
    workspace_min: typing.List[float] = dc.field(default_factory=lambda: [0.25, -0.35, -0.02])
    workspace_max: typing.List[float] = dc.field(default_factory=lambda: [0.85, 0.35, 0.45])
    # Points closer than this above the table top are the table, not the object.
    table_margin: float = 0.004
    settle_time: float = 0.05      # seconds simulated before the image is taken
    min_points: int = 50
    # Publish every camera's images over LCM at its fps, as a real camera driver does.
    # Off by default in simulation: each publish renders (about 40 % of the sim's wall time).
    publish_camera_images: bool = False


@dc.dataclass
class CompletionConfig:
    """How the object's shape is estimated from the cloud.

    Args:
        method: "usn" (MC-dropout samples), "sn" (dropout off, one shape), "va"
            (Varley et al.), or "oracle" (the true mesh: the planner's ceiling).
        samples: MC-dropout samples for "usn" (the paper: 20).
        checkpoint: network file; empty = the shipped one for the method.
    """

    method: str = "usn"
    samples: int = 20
    checkpoint: str = ""


# The grasping core's settings: those the scenario shares with it take their defaults from there.
_GRASP_DEFAULTS = RobustGraspSettings()


@dc.dataclass
class GraspingConfig:
    """Algorithm 1's settings and the executability checks of the chosen grasp.

    Args:
        candidates: uniform candidates around the mean shape (the paper: 600).
        metric: "epsilon" or "volume": what the mean over samples ranks by; or
            "rollout": Algorithm 1 by epsilon, then the motion planner tries each
            executable grasp in Drake (the hand closing, the table dropping away,
            the weight turning as in the trial) on rollout_samples sampled shapes
            and executes the first held on all of them
            (``planning.rollout_ranking``).
        fingertips_on_table: in a stand-off grasp (the fingers closed from short of a
            low shape), the closed hand's fingertips (distal links) may land on
            the table and slide along it, down to 2 cm below its top in the
            kinematic closure (a flat object is out of reach otherwise); the palm,
            knuckles, proximal links and the open hand keep table_clearance.
        top_down: the top-down family (216 palms facing straight down over
            the footprint's bounding box) joins the candidate grid.
        pinch: the pinch family (60 palms facing straight down along the
            footprint's two axes, centred over its slices, closing across them: a
            handle, a bar) joins it too.
        rollout_grasps, rollout_samples: with "rollout", how many executable
            grasps are tried before the best-scoring one tried is taken, and on how
            many sampled shapes each.
        rollout_processes: with "rollout" and more than one sampled shape, that
            many processes try a grasp on the shapes at once (1: in turn, in the
            planning process; the scores are the same).
        mu: Coulomb friction of the grasp wrench space (GraspIt's rubber: 1.0).
        top: ranked grasps handed to the motion planner, tried best first.
        table_clearance: metres every hand part keeps above the table top, at the
            pre-grasp, on the way in and closed.
        approach_points: where each candidate direction's approach starts on the
            ellipsoid around the shape: "ellipsoid" (the authors' code, the default)
            or "radial" (along the direction, so flat and long objects get steep
            approaches too; no better in Drake overall, see docs/RESULTS.md), or
            "both" (both grids offered to Algorithm 1: about 1,200 candidates,
            twice the grasp evaluation).
    """

    candidates: int = _GRASP_DEFAULTS.candidates
    metric: str = _GRASP_DEFAULTS.metric
    mu: float = _GRASP_DEFAULTS.mu
    top: int = _GRASP_DEFAULTS.top
    table_clearance: float = _GRASP_DEFAULTS.table_clearance
    approach_points: str = _GRASP_DEFAULTS.approach_points
    fingertips_on_table: bool = _GRASP_DEFAULTS.fingertips_on_table
    top_down: bool = _GRASP_DEFAULTS.top_down
    pinch: bool = _GRASP_DEFAULTS.pinch
    rollout_grasps: int = 24
    rollout_samples: int = 2
    rollout_processes: int = 1


@dc.dataclass
class TrialConfig:
    """The paper's real-robot test: reach, close, lift, return, rotate (metres, seconds, degrees).

    Args:
        pregrasp_distance: the hand waits this far back along the approach.
        lift_height: how far the grasped object is lifted.
        rotation_deg: the last joint turns by +this, then -this, about the grasp pose.
        close_duration: seconds the fingers take to close (the arm holds still).
        settle_duration: seconds held after each motion before the next starts.
        max_joint_speed_fraction: arm motions are timed so no joint exceeds this
            fraction of its velocity limit.
        min_motion_duration: no free arm motion is shorter than this.
        line_speed: palm speed (m/s) along the straight approach, lift and return.
        finger_close_angle: flexion motor target when closing (rad); contact stalls
            the fingers before it.
        finger_timing: "same_speed" (every motor ramps to finger_close_angle over
            close_duration) or "together" (each finger reaches the grasp's planned
            contact at the same moment, then all squeeze on; ``planning.hand_closing``).
        slip_tolerance: the object may move this far in the palm frame after the
            grasp closed and still count as held.
        drop_distance: farther than this from its grasped place, it has left the hand.
        min_clearance: IK keeps the robot this far from the table and from the
            estimated shape (except where the hand is meant to touch it).
        plan_timeout: on hardware, wall-clock seconds the completion, ranking and
            planning may take; a plan later than that ends the trial as a failure
            (``plan_late``), the arm held where it stood all along.
    """

    pregrasp_distance: float = _GRASP_DEFAULTS.pregrasp_distance
    lift_height: float = 0.20
    rotation_deg: float = 90.0
    close_duration: float = 1.0
    settle_duration: float = 0.2
    max_joint_speed_fraction: float = 0.5
    min_motion_duration: float = 1.0
    line_speed: float = 0.15
    finger_close_angle: float = 2.2
    finger_timing: str = "same_speed"
    slip_tolerance: float = 0.03
    drop_distance: float = 0.08
    min_clearance: float = 0.005
    plan_timeout: float = 120.0


@dc.dataclass
class Scenario:
    """A whole trial: Drake's hardware_sim sections plus this project's own.

    Args:
        random_seed: seeds MC-dropout sampling (and everything else random).
        simulation_duration: seconds simulated when the run stops after
            perception (``--until perception``); a full trial runs as long as its plan.
        table_frame: the frame whose z = 0 plane is the table top the object stands on.
        completion, grasping, trial: the pipeline's settings (see their classes).
    """

    random_seed: int = 0
    simulation_duration: float = 1.0
    simulator_config: SimulatorConfig = dc.field(
        default_factory=lambda: SimulatorConfig(max_step_size=0.01, use_error_control=False, accuracy=1e-2))
    plant_config: MultibodyPlantConfig = dc.field(
        default_factory=lambda: MultibodyPlantConfig(time_step=0.002, discrete_contact_approximation="sap",
                                                     contact_model="hydroelastic_with_fallback"))
    directives: typing.List[ModelDirective] = dc.field(default_factory=list)
    lcm_buses: typing.Mapping[str, DrakeLcmParams] = dc.field(default_factory=dict)
    model_drivers: typing.Mapping[str, DriverConfig] = dc.field(default_factory=dict)
    cameras: typing.Mapping[str, CameraConfig] = dc.field(default_factory=dict)
    visualization: VisualizationConfig = dc.field(default_factory=VisualizationConfig)
    table_frame: str = "table::table_top"
    object: ObjectConfig = dc.field(default_factory=ObjectConfig)
    perception: PerceptionConfig = dc.field(default_factory=PerceptionConfig)
    completion: CompletionConfig = dc.field(default_factory=CompletionConfig)
    grasping: GraspingConfig = dc.field(default_factory=GraspingConfig)
    trial: TrialConfig = dc.field(default_factory=TrialConfig)
