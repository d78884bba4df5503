"""Typed scenario files, in the shape of Drake's hardware_sim scenarios.

A scenario YAML names the world (``directives``), the plant and simulator
settings, cameras, drivers and visualisation exactly as Drake's own
``examples/hardware_sim`` does, plus this project's sections (``object``,
``perception``). It is checked structurally first (unknown keys and bad
values are reported with file, line and key path), then loaded with pydrake's
``yaml_load_typed``, then checked for meaning (``validate_scenario``).
"""

# No "from __future__ import annotations": pydrake.yaml reads field types at run time.

import dataclasses as dc
import typing
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from pydrake.lcm import DrakeLcmParams
from pydrake.multibody.parsing import ModelDirective
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.sensors import CameraConfig
from pydrake.visualization import VisualizationConfig

from usn_drake.data.object_model import OBJECT_HYDROELASTIC_MODULUS, OBJECT_MODULUS_RANGE
from usn_drake.data.ycb import ycb_names
from usn_drake.geometry.cloud_io import MIN_CLOUD_POINTS
from usn_drake.grasping.candidates import APPROACH_POINTS
from usn_drake.grasping.robust import RobustGraspSettings
from usn_drake.planning.hand_closing import FINGER_TIMINGS
from usn_drake.station.yaml_check import ScenarioError, check_yaml_against_schema

REPO_ROOT = Path(__file__).resolve().parents[2]
SCENARIO_DIR = REPO_ROOT / "scenarios"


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


GRASP_METRICS = ("epsilon", "volume", "rollout")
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
        fingertips_on_table: the closed hand's fingertips (distal links) may land on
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


def load_scenario(*filenames: "str | Path", scenario_name: "str | None" = None) -> Scenario:
    """Load and check one scenario file, or a base file plus overlays.

    Each later file overrides only the keys it names (mappings such as
    ``cameras`` merge key by key). Any problem raises ScenarioError naming the
    file, and the key path where it can.
    """
    from usn_drake.data.user_meshes import absolute_path

    if not filenames:
        raise ScenarioError("no scenario file given")
    scenario = Scenario()
    origins = KeyOrigins()
    for filename in filenames:
        path = Path(filename)
        if path.is_dir():
            raise ScenarioError(f"{path}: is a folder, not a scenario file")
        if not path.is_file():
            raise ScenarioError(f"{path}: scenario file not found")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
        check_yaml_against_schema(text, Scenario, path, child_name=scenario_name)
        origins.record(text, path, scenario_name)
        text, removed = _without_removed_cameras(text, scenario_name)
        try:
            scenario = yaml_load_typed(schema=Scenario, data=text, child_name=scenario_name, defaults=scenario)
        except (RuntimeError, ValueError, TypeError, AssertionError) as exc:
            raise ScenarioError(f"{path}: {exc}") from None
        for name in removed:
            if name not in scenario.cameras:
                raise ScenarioError(f"{path}: cameras.{name}: null removes a camera, but there is none named "
                                    f"{name!r} (cameras: {', '.join(scenario.cameras) or 'none'})")
            del scenario.cameras[name]
        mesh = scenario.object.mesh_file
        if mesh and not Path(mesh).is_absolute():  # relative to the file that names it
            scenario.object.mesh_file = absolute_path(path.parent / mesh)   # a link keeps its name (and type)
        checkpoint = scenario.completion.checkpoint
        if checkpoint and not Path(checkpoint).is_absolute():
            scenario.completion.checkpoint = str((path.parent / checkpoint).resolve())
    o = scenario.object
    if o.source == "mesh":
        named = origins.keys.get("object.name", (-1, 0))[0]
        chosen = max(origins.keys.get(k, (-1, 0))[0] for k in ("object.source", "object.mesh_file"))
        if named < chosen:      # a name from before the mesh was chosen is another object's: the file's stem stands
            o.name = ""
    validate_scenario(scenario, origins)
    return scenario


def _without_removed_cameras(text: str, child_name: "str | None") -> tuple[str, list[str]]:
    """An overlay's ``cameras: {<name>: null}`` entries, which remove that camera (e.g. for a rig
    with fewer cameras: on hardware every camera of the scenario must publish), and the text
    without them for the typed loader (unchanged when there are none)."""
    import yaml

    def entries(node, key):
        return next((v for k, v in node.value if k.value == key), None) if isinstance(node, yaml.MappingNode) else None

    document = yaml.compose(text, Loader=yaml.SafeLoader)    # nodes keep the tags (!PandaDriver, ...)
    cameras = entries(document if child_name is None else entries(document, child_name), "cameras")
    if not isinstance(cameras, yaml.MappingNode):
        return text, []
    removed = [k.value for k, v in cameras.value if isinstance(v, yaml.ScalarNode) and v.tag.endswith(":null")]
    if not removed:
        return text, []
    cameras.value = [(k, v) for k, v in cameras.value if k.value not in removed]
    return yaml.serialize(document), removed


class KeyOrigins:
    """Which file (and line) set each key path, the last file winning, so a value an overlay set
    is reported against the overlay, not the base scenario."""

    def __init__(self):
        self.files: list[Path] = []
        self.keys: dict[str, tuple[int, int]] = {}     # key path -> (index in files, line)

    def record(self, text: str, path: Path, child_name: "str | None" = None) -> None:
        import yaml

        index = len(self.files)
        self.files.append(path)
        root = yaml.compose(text, Loader=yaml.SafeLoader)    # valid: checked just before
        if child_name is not None and isinstance(root, yaml.MappingNode):
            root = next((v for k, v in root.value if k.value == child_name), None)

        def walk(node, prefix: str) -> None:
            if isinstance(node, yaml.MappingNode):
                for key, value in node.value:
                    sub = f"{prefix}.{key.value}" if prefix else str(key.value)
                    self.keys[sub] = (index, key.start_mark.line + 1)
                    walk(value, sub)

        walk(root, "")

    def locate(self, key: str) -> str:
        """``file:line`` of the last file that set ``key``, something under it, or (below the top
        level) the mapping holding it; the last file when no file set it."""
        wanted = [key]
        if "/" in key:                                     # "perception.workspace_min/max"
            first, second = key.split("/", 1)
            wanted = [first, first[: len(first) - len(second)] + second]    # ..._min/max: ..._max too
        hits = [v for k, v in self.keys.items() for w in wanted
                if k == w or k.startswith(w + ".") or (w.startswith(k + ".") and "." in k)]
        if not hits:
            return str(self.files[-1])
        index, line = max(hits)
        return f"{self.files[index]}:{line}"


def _bad(path: "Path | KeyOrigins", key: str, message: str) -> typing.NoReturn:
    where = path.locate(key) if isinstance(path, KeyOrigins) else str(path)
    raise ScenarioError(f"{where}: {key}: {message}")


def validate_scenario(s: Scenario, path: "Path | KeyOrigins") -> None:
    """Checks of meaning that the schema cannot express; ``path`` (or the file that set the key
    at fault, for a ``KeyOrigins``) is named in the error."""
    if s.simulation_duration < 0:
        _bad(path, "simulation_duration", f"must be >= 0, got {s.simulation_duration}")
    if s.plant_config.time_step <= 0:
        _bad(path, "plant_config.time_step", "the station needs a discrete plant (time_step > 0)")
    if s.plant_config.discrete_contact_approximation not in ("sap", "lagged", "similar"):
        _bad(path, "plant_config.discrete_contact_approximation",
             "the Barrett's coupled spread (drake:mimic) and the PD drivers need a SAP-family "
             f"approximation ('sap', 'similar' or 'lagged'), got {s.plant_config.discrete_contact_approximation!r}")
    o = s.object
    if o.source not in ("ycb", "mesh"):
        _bad(path, "object.source", f"must be 'ycb' or 'mesh', got {o.source!r}")
    if o.source == "ycb" and o.name not in ycb_names():
        close = [n for n in ycb_names() if o.name.lower() in n.lower()][:5]
        hint = f"; did you mean {', '.join(close)}?" if close else "; run `usn-drake objects` for the list"
        _bad(path, "object.name", f"unknown YCB object {o.name!r}{hint}")
    if o.source == "mesh":
        if not o.mesh_file:
            _bad(path, "object.mesh_file", "is needed with object.source 'mesh': the path of a closed mesh "
                                           "(.obj, .stl, .ply, .off, .glb; metres)")
        if not Path(o.mesh_file).is_file():
            _bad(path, "object.mesh_file", f"mesh file {o.mesh_file!r} not found")
        from usn_drake.data.user_meshes import mesh_file_problem

        problem = mesh_file_problem(o.mesh_file)
        if problem:
            _bad(path, "object.mesh_file", f"{o.mesh_file}: {problem}")
    if o.source == "ycb" and o.mesh_file and isinstance(path, KeyOrigins) and \
            path.keys.get("object.mesh_file", (-1, 0))[0] >= path.keys.get("object.source", (-1, 0))[0]:
        _bad(path, "object.mesh_file", "is set but object.source is 'ycb', so it would be ignored; add "
                                       "`source: mesh` to use the mesh")
    p = s.perception
    for key, cam in s.cameras.items():
        if cam.name != key:
            _bad(path, f"cameras.{key}.name", f"must equal its key, got {cam.name!r} (give each camera "
                                               f"`name: {key}`)")
    if p.camera not in s.cameras:
        hint = ""
        if not s.cameras and not s.directives:
            hint = ("; is this an overlay? Give the base scenario first, e.g. "
                    "`usn-drake run scenarios/default.yaml OVERLAY.yaml`")
        _bad(path, "perception.camera", f"no camera named {p.camera!r} (cameras: {', '.join(s.cameras) or 'none'})"
             + hint)
    cam = s.cameras[p.camera]
    if not cam.depth:
        _bad(path, f"cameras.{p.camera}.depth", "the perception camera must render depth")
    if len(p.workspace_min) != 3 or len(p.workspace_max) != 3:
        _bad(path, "perception.workspace_min/max", "need 3 values each (x, y, z)")
    if np.any(np.asarray(p.workspace_min) >= np.asarray(p.workspace_max)):
        _bad(path, "perception.workspace_min", "must be below workspace_max in every axis")
    _in_range(path, "perception.settle_time", p.settle_time, 0.0, 10.0)
    _in_range(path, "perception.min_points", p.min_points, MIN_CLOUD_POINTS, 1_000_000)
    _in_range(path, "perception.table_margin", p.table_margin, 0.0, 0.1)
    _in_range(path, "simulation_duration", s.simulation_duration, 0.0, 3600.0)
    _in_range(path, "random_seed", s.random_seed, 0, 2 ** 32 - 1)
    _in_range(path, "object.x", o.x, -2.0, 2.0)
    _in_range(path, "object.y", o.y, -2.0, 2.0)
    _in_range(path, "object.yaw_deg", o.yaw_deg, -360.0, 360.0)
    _in_range(path, "object.mass", o.mass, 0.0, 20.0)
    _in_range(path, "object.density", o.density, 1.0, 25000.0)
    _in_range(path, "object.friction", o.friction, 0.0, 10.0, lo_open=True)
    _in_range(path, "object.hydroelastic_modulus", o.hydroelastic_modulus, *OBJECT_MODULUS_RANGE)
    for name, driver in s.model_drivers.items():
        key = f"model_drivers.{name}"
        _in_range(path, f"{key}.status_timeout", driver.status_timeout, lo=0.0, lo_open=True)
        if driver.lcm_bus != "default" and driver.lcm_bus not in s.lcm_buses:
            _bad(path, f"{key}.lcm_bus", f"no LCM bus named {driver.lcm_bus!r} in lcm_buses")
        if isinstance(driver, PandaDriver):
            for field in ("kp", "kd", "initial_position"):
                if len(getattr(driver, field)) != 7:
                    _bad(path, f"{key}.{field}", f"needs 7 values, got {len(getattr(driver, field))}")
            if driver.hand_model_name not in s.model_drivers:
                _bad(path, f"{key}.hand_model_name", f"no driver for hand model {driver.hand_model_name!r}")
        else:
            _in_range(path, f"{key}.grip_torque", driver.grip_torque, 0.0, 20.0, lo_open=True)
    _validate_pipeline(s, path)
    if "panda" not in s.model_drivers or not isinstance(s.model_drivers["panda"], PandaDriver):
        _bad(path, "model_drivers.panda", "a !PandaDriver for the model instance 'panda' is required")


COMPLETION_METHODS = ("usn", "sn", "va", "oracle")


def object_display_name(s: Scenario) -> str:
    """The object's name in every output: the YCB name, or for a mesh its name or the file's stem."""
    o = s.object
    return o.name or (Path(o.mesh_file).stem if o.source == "mesh" and o.mesh_file else "object")


def _in_range(path: Path, key: str, value, lo=None, hi=None, lo_open=False) -> None:
    ok = np.isfinite(value) and (lo is None or (value > lo if lo_open else value >= lo)) and (hi is None or value <= hi)
    if not ok:
        rng = f"{'(' if lo_open else '['}{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"
        _bad(path, key, f"must be in {rng}, got {value}")


def _validate_pipeline(s: Scenario, path: Path) -> None:
    c, g, t = s.completion, s.grasping, s.trial
    if c.method not in COMPLETION_METHODS:
        _bad(path, "completion.method", f"must be one of {', '.join(COMPLETION_METHODS)}, got {c.method!r}")
    _in_range(path, "completion.samples", c.samples, 1, 256)
    if c.checkpoint and not Path(c.checkpoint).is_file():
        _bad(path, "completion.checkpoint", f"checkpoint file {c.checkpoint!r} not found")
    _in_range(path, "grasping.candidates", g.candidates, 1, 20000)
    if g.metric not in GRASP_METRICS:
        _bad(path, "grasping.metric", f"must be one of {', '.join(GRASP_METRICS)}, got {g.metric!r}")
    _in_range(path, "grasping.rollout_grasps", g.rollout_grasps, 1, 200)
    _in_range(path, "grasping.rollout_samples", g.rollout_samples, 1, 256)
    if g.approach_points not in APPROACH_POINTS:
        _bad(path, "grasping.approach_points", f"must be one of {', '.join(APPROACH_POINTS)}, got {g.approach_points!r}")
    _in_range(path, "grasping.mu", g.mu, 0.0, 10.0, lo_open=True)
    _in_range(path, "grasping.top", g.top, 1, 1000)
    _in_range(path, "grasping.table_clearance", g.table_clearance, 0.0, 0.2)
    _in_range(path, "trial.pregrasp_distance", t.pregrasp_distance, 0.02, 0.5)
    _in_range(path, "trial.lift_height", t.lift_height, 0.0, 0.5, lo_open=True)
    _in_range(path, "trial.rotation_deg", t.rotation_deg, 0.0, 160.0)
    _in_range(path, "trial.close_duration", t.close_duration, 0.1, 10.0)
    _in_range(path, "trial.settle_duration", t.settle_duration, 0.0, 10.0)
    _in_range(path, "trial.max_joint_speed_fraction", t.max_joint_speed_fraction, 0.0, 1.0, lo_open=True)
    _in_range(path, "trial.min_motion_duration", t.min_motion_duration, 0.05, 30.0)
    _in_range(path, "trial.line_speed", t.line_speed, 0.0, 1.0, lo_open=True)
    _in_range(path, "trial.finger_close_angle", t.finger_close_angle, 0.1, 2.44)
    if t.finger_timing not in FINGER_TIMINGS:
        _bad(path, "trial.finger_timing", f"must be one of {', '.join(FINGER_TIMINGS)}, got {t.finger_timing!r}")
    _in_range(path, "trial.slip_tolerance", t.slip_tolerance, 0.0, 0.5, lo_open=True)
    if np.isfinite(t.slip_tolerance) and np.isfinite(t.drop_distance) and t.drop_distance <= t.slip_tolerance:
        _bad(path, "trial.drop_distance", f"must be larger than trial.slip_tolerance ({t.slip_tolerance}): an "
             f"object that left the hand has slipped first; got {t.drop_distance}")
    _in_range(path, "trial.drop_distance", t.drop_distance, t.slip_tolerance, 1.0, lo_open=True)
    _in_range(path, "trial.min_clearance", t.min_clearance, 0.0, 0.1)
    _in_range(path, "trial.plan_timeout", t.plan_timeout, 0.0, 3600.0, lo_open=True)
    if "::" not in s.table_frame:
        _bad(path, "table_frame", f"must be 'model::frame', got {s.table_frame!r}")
