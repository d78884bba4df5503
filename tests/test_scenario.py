"""Scenario files: the shipped ones load; bad ones stop with file and key named."""

from pathlib import Path

import pytest

from usn_drake.station.scenario import BarrettDriver, PandaDriver, load_scenario
from usn_drake.station.yaml_check import ScenarioError

from conftest import DEFAULT_SCENARIO, REPO


@pytest.mark.parametrize("overlay", [None] + sorted((REPO / "scenarios" / "overlays").glob("*.yaml")),
                         ids=lambda p: p.name if p else "default")
def test_shipped_scenarios_load(overlay):
    s = load_scenario(DEFAULT_SCENARIO, *([overlay] if overlay else []))
    assert isinstance(s.model_drivers["panda"], PandaDriver)
    assert s.perception.camera in s.cameras


def test_default_scenario_contents(default_scenario):
    s = default_scenario
    assert s.object.source == "ycb" and s.object.name == "006_mustard_bottle"
    assert set(s.cameras) == {"camera_left", "camera_across"}
    assert isinstance(s.model_drivers["barrett"], BarrettDriver)
    assert s.plant_config.discrete_contact_approximation == "sap"


def _write(tmp_path: Path, extra: str) -> Path:
    """An overlay for the default scenario (appending to the base would repeat its top-level keys)."""
    path = tmp_path / "bad.yaml"
    path.write_text(extra)
    return path


@pytest.mark.parametrize("extra,key,words", [
    ("colour: red\n", "colour", "unknown key"),
    ("perception:\n  camera: camera_left\n  tabel_margin: 0.01\n", "perception.tabel_margin", "unknown key"),
    ("simulation_duration: soon\n", "simulation_duration", "expected a number"),
    ("random_seed: 1.5\n", "random_seed", "expected an integer"),
    ("perception:\n  workspace_min: 0.3\n", "perception.workspace_min", "expected a list"),
    ("model_drivers:\n  panda: !IiwaDriver {}\n", "model_drivers.panda", "unknown tag"),
    ("model_drivers:\n  panda: !PandaDriver {kp: [1, 2]}\n  barrett: !BarrettDriver {}\n",
     "model_drivers.panda.kp", "7 values"),
    ("object:\n  name: 999_unicorn\n", "object.name", "unknown YCB object"),
    ("object:\n  source: cad\n", "object.source", "'ycb' or 'mesh'"),
    ("object:\n  source: mesh\n  mesh_file: nowhere.obj\n", "object.mesh_file", "not found"),
    ("perception:\n  camera: camera_top\n", "perception.camera", "no camera named"),
    ("perception:\n  workspace_min: [1, 1, 1]\n", "perception.workspace_min", "below"),
    ("plant_config:\n  time_step: 0.0\n", "plant_config.time_step", "discrete"),
    ("cameras:\n  camera_left:\n    name: camera_left\n    widht: 3\n", "cameras.camera_left.widht", "unknown key"),
    ("completion:\n  method: gpt\n", "completion.method", "one of usn, sn, va, oracle"),
    ("completion:\n  samples: 0\n", "completion.samples", "must be in [1, 256]"),
    ("completion:\n  checkpoint: nowhere.pt\n", "completion.checkpoint", "not found"),
    ("grasping:\n  mu: .nan\n", "grasping.mu", "expected a finite number, got '.nan'"),
    ("object:\n  yaw_deg: +.inf\n", "object.yaw_deg", "must be in [-360.0, 360.0], got inf"),   # YAML's spelling
    ("grasping:\n  mu: -1.0\n", "grasping.mu", "must be in"),
    ("grasping:\n  metric: beauty\n", "grasping.metric", "one of epsilon, volume, rollout"),
    ("grasping:\n  candidates: 0\n", "grasping.candidates", "must be in"),
    ("trial:\n  lift_height: -0.2\n", "trial.lift_height", "must be in"),
    ("trial:\n  rotation_deg: 400\n", "trial.rotation_deg", "must be in"),
    ("trial:\n  slip_tolerance: 0.1\n  drop_distance: 0.05\n", "trial.drop_distance",
     "must be larger than trial.slip_tolerance (0.1)"),
    ("trial:\n  close_durashun: 1\n", "trial.close_durashun", "unknown key"),
    ("table_frame: table_top\n", "table_frame", "'model::frame'"),
    ("object:\n  x: 0.5\n  x: 0.6\n", "object.x", "given twice in one mapping (first on line 2)"),
    ("object:\n  source: mesh\n", "object.mesh_file", "is needed with object.source 'mesh'"),
    ("object:\n  mesh_file: block.obj\n", "object.mesh_file", "add `source: mesh`"),
    ("cameras:\n  camera_left:\n    name: cam_l\n", "bad.yaml:3: cameras.camera_left.name", "must equal its key"),
])
def test_bad_scenarios_name_file_and_key(tmp_path, extra, key, words):
    path = _write(tmp_path, extra)
    with pytest.raises(ScenarioError) as info:
        load_scenario(DEFAULT_SCENARIO, path)
    message = str(info.value)
    assert str(path) in message
    assert key in message
    assert words in message


def test_error_reports_line_number(tmp_path):
    path = tmp_path / "typo.yaml"
    path.write_text("random_seed: 3\nsimulation_durashun: 2.0\n")
    with pytest.raises(ScenarioError, match=r"typo\.yaml:2: simulation_durashun: unknown key"):
        load_scenario(path)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "absent.yaml")
    with pytest.raises(ScenarioError, match="is a folder, not a scenario file"):
        load_scenario(tmp_path)
    for text in ("", "# nothing but a comment\n", "{}\n", "---\n"):
        (tmp_path / "empty.yaml").write_text(text)
        with pytest.raises(ScenarioError, match="empty.yaml: holds no keys"):
            load_scenario(DEFAULT_SCENARIO, tmp_path / "empty.yaml")
    (tmp_path / "alone.yaml").write_text("object:\n  name: 048_hammer\n")
    with pytest.raises(ScenarioError, match="is this an overlay"):
        load_scenario(tmp_path / "alone.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("cameras: [unclosed\n")
    with pytest.raises(ScenarioError,
                       match=r"broken.yaml:2:1: not valid YAML: while parsing a flow sequence.*began at 1:10\)"):
        load_scenario(broken)


def test_overlay_overrides_only_what_it_names(tmp_path):
    overlay = tmp_path / "o.yaml"
    overlay.write_text("perception:\n  camera: camera_across\nobject:\n  yaw_deg: 5.0\n")
    s = load_scenario(DEFAULT_SCENARIO, overlay)
    assert s.perception.camera == "camera_across"
    assert s.perception.table_margin == pytest.approx(0.004)
    assert s.object.yaw_deg == 5.0 and s.object.name == "006_mustard_bottle"
    assert set(s.cameras) == {"camera_left", "camera_across"}


def test_an_overlay_removes_a_camera_with_null(tmp_path):
    """A rig with one camera: on hardware every camera of the scenario must publish."""
    overlay = tmp_path / "one_camera.yaml"
    overlay.write_text("cameras:\n  camera_across: null\nobject:\n  yaw_deg: 5.0\n")
    s = load_scenario(DEFAULT_SCENARIO, overlay)
    assert set(s.cameras) == {"camera_left"} and s.object.yaw_deg == 5.0
    assert s.model_drivers["panda"].hand_model_name == "barrett"      # tagged entries came through whole
    flow = tmp_path / "flow.yaml"
    flow.write_text("cameras: {camera_left: null}\nperception: {camera: camera_across}\n")
    assert set(load_scenario(DEFAULT_SCENARIO, flow).cameras) == {"camera_across"}
    nowhere = tmp_path / "nowhere.yaml"
    nowhere.write_text("cameras:\n  camera_top: null\n")
    with pytest.raises(ScenarioError, match=r"nowhere.yaml: cameras.camera_top: null removes a camera, but there "
                                            r"is none named 'camera_top' \(cameras: camera_left, camera_across\)"):
        load_scenario(DEFAULT_SCENARIO, nowhere)
    seen = tmp_path / "seen.yaml"
    seen.write_text("cameras:\n  camera_left: null\n")
    with pytest.raises(ScenarioError, match="perception.camera: no camera named 'camera_left'"):
        load_scenario(DEFAULT_SCENARIO, seen)


def test_mesh_file_is_relative_to_the_file_naming_it(tmp_path):
    import trimesh

    trimesh.creation.box(extents=[0.05, 0.05, 0.1]).export(tmp_path / "block.obj")
    overlay = tmp_path / "mesh.yaml"
    overlay.write_text("object:\n  source: mesh\n  name: block\n  mesh_file: block.obj\n")
    s = load_scenario(DEFAULT_SCENARIO, overlay)
    assert Path(s.object.mesh_file) == (tmp_path / "block.obj").resolve()
    assert s.object.name == "block"


def test_a_mesh_object_is_not_called_by_the_name_an_earlier_file_gave_another_object(tmp_path):
    """The default scenario names the mustard bottle; an overlay that swaps in a mesh without
    a name of its own gets the file's stem, not the bottle's name (in every output and cache)."""
    import trimesh

    from usn_drake.station.builder import load_object_mesh

    trimesh.creation.box(extents=[0.05, 0.05, 0.1]).export(tmp_path / "block.obj")
    overlay = tmp_path / "mesh.yaml"
    overlay.write_text("object:\n  source: mesh\n  mesh_file: block.obj\n")
    s = load_scenario(DEFAULT_SCENARIO, overlay)
    assert load_object_mesh(s, overlay)[0] == "block"
    renamed = tmp_path / "name.yaml"
    renamed.write_text("object:\n  name: my_block\n")
    assert load_object_mesh(load_scenario(DEFAULT_SCENARIO, overlay, renamed), renamed)[0] == "my_block"
    from usn_drake.station.scenario import object_display_name

    assert object_display_name(s) == "block"     # what the hardware twin, with no object model, reports


def test_trial_sections_default_to_the_paper_protocol(default_scenario):
    s = default_scenario
    assert (s.completion.method, s.completion.samples) == ("usn", 20)
    assert (s.grasping.candidates, s.grasping.metric, s.grasping.mu) == (600, "epsilon", 1.0)
    assert (s.trial.pregrasp_distance, s.trial.lift_height, s.trial.rotation_deg) == (0.20, 0.20, 90.0)


@pytest.mark.parametrize("overlay,check", [
    ("yaw_144.yaml", lambda s: s.object.yaw_deg == 144.0),
    ("across.yaml", lambda s: s.perception.camera == "camera_across"),
    ("left.yaml", lambda s: s.perception.camera == "camera_left"),
    ("oracle.yaml", lambda s: s.completion.method == "oracle"),
])
def test_protocol_overlays(overlay, check):
    assert check(load_scenario(DEFAULT_SCENARIO, REPO / "scenarios" / "overlays" / overlay))


def test_unknown_table_frame_is_reported(tmp_path, default_scenario):
    import dataclasses

    from usn_drake.station.builder import build_station

    bad = dataclasses.replace(default_scenario, table_frame="table::tabletop")
    with pytest.raises(ScenarioError, match="table_frame: no frame 'table::tabletop'"):
        build_station(bad)


def test_object_stiffness_is_a_scenario_setting(tmp_path, default_scenario):
    """``object.hydroelastic_modulus`` defaults to the object models' and an overlay can set it."""
    from usn_drake.data.object_model import OBJECT_HYDROELASTIC_MODULUS

    assert default_scenario.object.hydroelastic_modulus == OBJECT_HYDROELASTIC_MODULUS
    overlay = tmp_path / "stiff.yaml"
    overlay.write_text("object:\n  hydroelastic_modulus: 2.0e7\n")
    s = load_scenario(DEFAULT_SCENARIO, overlay)
    assert s.object.hydroelastic_modulus == 2.0e7 and s.object.friction == default_scenario.object.friction
