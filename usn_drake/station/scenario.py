"""Typed scenario files, in the shape of Drake's hardware_sim scenarios.

A scenario YAML names the world (``directives``), the plant and simulator
settings, cameras, drivers and visualisation exactly as Drake's own
``examples/hardware_sim`` does, plus this project's sections (``object``,
``perception``). It is checked structurally first (unknown keys and bad
values are reported with file, line and key path), then loaded with pydrake's
``yaml_load_typed``, then checked for meaning (``validate_scenario``).
"""

# No "from __future__ import annotations": pydrake.yaml reads field types at run time.

import typing
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load_typed

from usn_drake.data.object_model import OBJECT_MODULUS_RANGE
from usn_drake.data.ycb import ycb_names
from usn_drake.geometry.cloud_io import MIN_CLOUD_POINTS
from usn_drake.grasping.candidates import APPROACH_POINTS
from usn_drake.planning.hand_closing import FINGER_TIMINGS
from usn_drake.scene.schema import (  # noqa: F401 (re-exported)
    BarrettDriver,
    CompletionConfig,
    DriverConfig,
    GraspingConfig,
    ObjectConfig,
    PandaDriver,
    PerceptionConfig,
    Scenario,
    TrialConfig,
)
from usn_drake.station.yaml_check import ScenarioError, check_yaml_against_schema

REPO_ROOT = Path(__file__).resolve().parents[2]
SCENARIO_DIR = REPO_ROOT / "scenarios"
GRASP_METRICS = ("epsilon", "volume", "rollout")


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
    _in_range(path, "grasping.rollout_processes", g.rollout_processes, 1, 64)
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
