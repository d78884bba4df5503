"""The real station: Drake plant, VTK depth rendering, segmentation, drivers."""

import dataclasses
import json

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from usn_drake.station.builder import build_station, points_in_object_frame

from conftest import DEFAULT_SCENARIO, fixed_context


@pytest.fixture(scope="module")
def station(default_scenario):
    return build_station(default_scenario, DEFAULT_SCENARIO)


@pytest.mark.parametrize("camera", ["camera_left", "camera_across"])
def test_camera_sees_the_object(default_scenario, camera):
    scenario = dataclasses.replace(default_scenario,
                                   perception=dataclasses.replace(default_scenario.perception, camera=camera))
    station = build_station(scenario, DEFAULT_SCENARIO)
    context = fixed_context(station)
    cloud = station.diagram.GetOutputPort("object_cloud").Eval(context).xyzs().T
    assert len(cloud) >= 500
    lo, hi = station.object_mesh.bounds
    p_O = points_in_object_frame(station, cloud)
    assert np.all(p_O >= lo - 0.005) and np.all(p_O <= hi + 0.005)
    # A single view: points cover the side facing the camera, not the far side.
    C_O = points_in_object_frame(station, station.X_WC[camera].translation()[None])[0]
    centre = (lo + hi) / 2
    towards = (C_O - centre)[:2] / np.linalg.norm((C_O - centre)[:2])
    assert np.mean((p_O - centre)[:, :2] @ towards > 0) > 0.8


def test_depth_image_is_metric(station):
    context = fixed_context(station)
    depth = np.squeeze(station.diagram.GetOutputPort("camera_left.depth_image").Eval(context).data)
    assert depth.shape == (480, 640)
    centre = depth[240, 320]
    # The camera is 0.65 m to the side of the object and 0.32 m above its middle.
    assert 0.55 < centre < 0.8


def test_object_rests_on_table_and_hand_tracks_commands(station, default_scenario):
    context = fixed_context(station)
    station.diagram.GetInputPort("barrett.command").FixValue(context, np.array([0.6, 0.9, 0.9, 0.9]))
    simulator = Simulator(station.diagram, context)
    simulator.AdvanceTo(0.6)
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(context)
    X = plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName("object"))
    assert np.linalg.norm(X.translation() - station.X_WO.translation()) < 0.005
    j = lambda name: plant.GetJointByName(name).get_angle(plant_context)
    assert j("bh_finger1_spread") == pytest.approx(0.6, abs=0.02)
    assert j("bh_finger2_spread") == pytest.approx(j("bh_finger1_spread"), abs=1e-3)  # mimic
    assert j("bh_finger3_proximal_joint") == pytest.approx(0.9, abs=0.03)
    assert j("bh_finger3_distal_joint") == pytest.approx(0.9 / 3 + np.deg2rad(42), abs=0.03)
    q_panda = plant.GetPositions(plant_context, plant.GetModelInstanceByName("panda"))
    np.testing.assert_allclose(q_panda, default_scenario.model_drivers["panda"].initial_position, atol=0.01)


def test_exported_ports(station):
    names = {station.diagram.get_input_port(i).get_name() for i in range(station.diagram.num_input_ports())}
    assert {"panda.position", "barrett.command"} <= names
    outs = {station.diagram.get_output_port(i).get_name() for i in range(station.diagram.num_output_ports())}
    assert {"object_cloud", "plant_state", "body_poses", "camera_left.depth_image",
            "camera_across.depth_image"} <= outs


@pytest.mark.slow
def test_cli_run_writes_summary_cloud_and_recording(tmp_path, capsys):
    from usn_drake.cli import main

    out = tmp_path / "run"
    html = tmp_path / "rec.html"
    assert main(["run", str(DEFAULT_SCENARIO), "--until", "perception", "--out", str(out), "--html", str(html)]) == 0
    said = capsys.readouterr().out   # the run says where it stopped and why there is no result.json
    assert "STOPPED after the picture (--until perception)" in said and str(out / "object_cloud.npz") in said
    assert not (out / "result.json").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["perception"]["point_count"] >= 500
    assert summary["object"]["name"] == "006_mustard_bottle"
    assert set(summary["timings"]) >= {"build", "perception", "total"}
    cloud = np.load(out / "object_cloud.npz")
    assert cloud["points"].shape == (summary["perception"]["point_count"], 3)
    assert cloud["X_WC"].shape == (4, 4)
    assert (out / "object_cloud.ply").stat().st_size > 1000
    text = html.read_text()
    assert "<html" in text.lower() and len(text) > 100_000
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp files left


def _moved_bounds(out, summary, X_WO):
    """Bounds of the object's cached visual mesh moved to X_WO (the run's true_mesh.obj must match)."""
    import trimesh

    from usn_drake.data import catalog
    from usn_drake.data.object_model import ObjectModelOptions, build_object_model
    from usn_drake.data.ycb_masses import published_mass

    name = summary["object"]["name"]
    model = build_object_model(name, catalog.load_object(name), ObjectModelOptions(mass=published_mass(name)))
    mesh = trimesh.load(model.visual_path, force="mesh", process=False)
    mesh.apply_transform(X_WO)
    return mesh.bounds


@pytest.mark.slow
def test_run_keeps_the_scenario_as_run_and_overlay_runs_keep_their_own_folder(tmp_path, monkeypatch, capsys):
    """A run with an overlay goes to runs/default+across by default (not over runs/default), names
    every file it came from, and keeps the merged scenario: run again from it, the same picture."""
    from pydrake.common.yaml import yaml_dump_typed

    from usn_drake.cli import main
    from usn_drake.station.scenario import load_scenario

    monkeypatch.chdir(tmp_path)
    across = DEFAULT_SCENARIO.parent / "overlays" / "across.yaml"
    assert main(["run", str(DEFAULT_SCENARIO), str(across), "--until", "perception", "--quiet"]) == 0
    out = tmp_path / "runs" / "default+across"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario_files"] == [str(DEFAULT_SCENARIO), str(across)]
    assert summary["files"]["scenario"] == "scenario.yaml" and "scenario.yaml" in summary["result_files"]
    kept = load_scenario(out / "scenario.yaml")
    assert yaml_dump_typed(kept) == yaml_dump_typed(load_scenario(DEFAULT_SCENARIO, across))
    assert summary["perception"]["camera"] == "camera_across"
    # the object's own mesh where the camera saw it: the cloud lies on it (world frame, metres)
    import trimesh

    truth = trimesh.load(out / summary["files"]["true_mesh"], force="mesh")
    points = np.load(out / "object_cloud.npz")["points"]
    _, distance, _ = trimesh.proximity.closest_point(truth, points[::25])
    assert np.percentile(distance, 95) < 0.003, np.percentile(distance, [50, 95])
    # ... at the pose of the picture: the object settled from where it was put (1 mm up)
    X_picture, X_initial = (np.array(summary["object"][k]) for k in ("X_WO_at_picture", "X_WO_initial"))
    np.testing.assert_allclose(truth.bounds, _moved_bounds(out, summary, X_picture), atol=1e-6)
    assert 1e-5 < abs(X_picture[2, 3] - X_initial[2, 3]) < 0.005
    assert main(["run", str(out / "scenario.yaml"), "--until", "perception", "--out", str(tmp_path / "again"),
                 "--quiet"]) == 0
    np.testing.assert_array_equal(np.load(tmp_path / "again" / "object_cloud.npz")["points"],
                                  np.load(out / "object_cloud.npz")["points"])
    assert not (tmp_path / "runs" / "default").exists()


@pytest.mark.slow
def test_run_until_planning_plans_but_plots_no_motion(tmp_path, capsys):
    """--until planning: the plan and its grasps, scored again on the true mesh, but no trial figure
    (there is no motion to plot)."""
    from usn_drake.cli import main

    out = tmp_path / "planned"
    assert main(["run", str(DEFAULT_SCENARIO), "--until", "planning", "--out", str(out), "--quiet"]) == 0
    assert capsys.readouterr().out.splitlines()[-2] == "PLANNED (not executed: --until planning)"
    result = json.loads((out / "result.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    assert result["status"] == "planned" and result["chosen_grasp"] is not None
    assert not (out / "trial.png").exists() and "trial_figure" not in summary["files"]
    assert {"grasps", "mean_mesh", "true_mesh", "scenario", "result"} <= set(summary["files"])
    assert main(["quality", "--mesh", str(out / "true_mesh.obj"), "--grasps", str(out / "grasps.json")]) == 0
    said = capsys.readouterr().out.splitlines()[-1]
    assert said.startswith(f"20 grasps scored on {out / 'true_mesh.obj'}: ") and "20 touched the mesh" in said


def test_cli_reports_user_errors_without_traceback(tmp_path, capsys):
    from usn_drake.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("object:\n  name: not_an_object\n")
    assert main(["run", str(DEFAULT_SCENARIO), str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "object.name" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_cli_reports_camera_that_misses_the_object(tmp_path, capsys):
    from usn_drake.cli import main

    bad = tmp_path / "away.yaml"
    bad.write_text("object:\n  name: 006_mustard_bottle\n  x: -0.3\n")
    assert main(["run", str(DEFAULT_SCENARIO), str(bad), "--until", "perception", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "sees only" in err and "object.x" in err and str(bad) in err     # names the overlay that moved it


def _object_moduli(station) -> set[float]:
    plant, inspector = station.plant, station.scene_graph.model_inspector()
    body = plant.GetBodyByName("object")
    ids = plant.GetCollisionGeometriesForBody(body)
    return {inspector.GetProximityProperties(g).GetProperty("hydroelastic", "hydroelastic_modulus") for g in ids}


def test_object_modulus_comes_from_the_scenario(station, default_scenario):
    """``object.hydroelastic_modulus`` reaches every collision piece of the object in the plant."""
    from usn_drake.data.object_model import OBJECT_HYDROELASTIC_MODULUS

    assert _object_moduli(station) == {OBJECT_HYDROELASTIC_MODULUS}
    stiff = dataclasses.replace(default_scenario,
                                object=dataclasses.replace(default_scenario.object, hydroelastic_modulus=3.0e7))
    assert _object_moduli(build_station(stiff, DEFAULT_SCENARIO)) == {3.0e7}



def _object_mass(station) -> float:
    plant = station.plant
    return plant.GetBodyByName("object").default_mass()


def test_ycb_object_weighs_its_published_mass(station, default_scenario, tmp_path):
    """The mustard bottle weighs the YCB set's 603 g in the plant; ``object.mass`` overrides it;
    a mesh file (no published mass) is density x volume; the run summary's object record says
    which, with the mass."""
    import trimesh

    from usn_drake.app.run_files import object_summary
    from usn_drake.data.ycb_masses import published_mass

    def summary(st):
        return object_summary(st, st.scenario, st.diagram.CreateDefaultContext())

    assert default_scenario.object.name == "006_mustard_bottle" and default_scenario.object.mass == 0.0
    assert _object_mass(station) == pytest.approx(0.603)
    assert summary(station)["mass_source"] == "published" and summary(station)["mass"] == pytest.approx(0.603)
    heavy = build_station(dataclasses.replace(default_scenario, object=dataclasses.replace(
        default_scenario.object, mass=1.5)), DEFAULT_SCENARIO)
    assert _object_mass(heavy) == pytest.approx(1.5) and summary(heavy)["mass_source"] == "scenario"
    box = trimesh.creation.box((0.05, 0.06, 0.08))
    box.apply_translation([0, 0, 0.04])
    box.export(tmp_path / "block.obj")
    block = build_station(dataclasses.replace(default_scenario, object=dataclasses.replace(
        default_scenario.object, source="mesh", mesh_file=str(tmp_path / "block.obj"), density=800.0)),
        DEFAULT_SCENARIO)
    assert _object_mass(block) == pytest.approx(800.0 * 0.05 * 0.06 * 0.08)
    assert summary(block)["mass_source"] == "density"
    assert published_mass("077_rubiks_cube") is None     # newer than the table: density x volume


def test_published_masses_name_real_ycb_objects():
    """Every entry names one of the shipped YCB meshes (a typo would silently fall back to
    density x volume), with a positive mass; and the holdout objects the trials use that the
    table lists all have one."""
    from usn_drake.data import catalog
    from usn_drake.data.ycb import ycb_names
    from usn_drake.data.ycb_masses import PUBLISHED_MASS_G, published_mass

    assert set(PUBLISHED_MASS_G) <= set(ycb_names())
    assert all(g > 0 for g in PUBLISHED_MASS_G.values())
    listed = [n for n in catalog.YCB_HOLDOUT if n != "077_rubiks_cube"]
    assert all(published_mass(n) is not None for n in listed)
    assert published_mass("048_hammer") == pytest.approx(0.665)


def _open_descriptors() -> int:
    import os

    return len(os.listdir("/proc/self/fd"))


@pytest.mark.skipif(not __import__("os").path.isdir("/proc/self/fd"), reason="needs /proc (Linux)")
def test_simulated_station_opens_no_file_descriptors(default_scenario):
    """With image publishing off and no LCM buses, the cameras get Drake's null LCM bus, not a
    UDP LCM each (4 sockets and 8 pipes a station): pydrake never frees a diagram that holds a
    Python system, so every station a process built kept them, and long runs ran out."""
    build_station(default_scenario, DEFAULT_SCENARIO)       # first build: lazy library set-up
    before = _open_descriptors()
    stations = [build_station(default_scenario, DEFAULT_SCENARIO) for _ in range(2)]
    assert _open_descriptors() == before
    assert all(s.diagram.HasSubsystemNamed("rgbd_sensor_camera_left") for s in stations)
