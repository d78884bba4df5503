"""``usn-drake run``'s exit status tells the outcome: 0 held, 3 ran and failed, 2 bad input."""

import json

import numpy as np
import pytest
import trimesh

from usn_drake.cli import EXIT_OK, EXIT_TRIAL_FAILED, EXIT_USER_ERROR, build_parser, main

from conftest import DEFAULT_SCENARIO

# A top-down grasp on a 5 x 7 x 10 cm box centred at (0.55, 0): the palm on its top, spread 90 deg.
BOX_GRASP = {"X_WP": [[1.0, 0.0, 0.0, 0.55], [0.0, -1.0, 0.0, 0.01175], [0.0, 0.0, -1.0, 0.110725],
                      [0.0, 0.0, 0.0, 1.0]],
             "spread": np.pi / 2, "joints": [np.pi / 2, 1.509377, 1.236164, 1.509377, 1.236164, 0.826828, 1.740521]}


@pytest.fixture()
def box_scene(tmp_path):
    trimesh.creation.box((0.05, 0.07, 0.10)).export(tmp_path / "box.obj")
    overlay = tmp_path / "box.yaml"
    overlay.write_text("object:\n  source: mesh\n  name: exit_box\n  mesh_file: box.obj\n  mass: 0.1\n"
                       "  yaw_deg: 0.0\ncompletion:\n  method: oracle\n")
    return overlay


def grasps_file(path, grasp):
    path.write_text(json.dumps({"grasps": [grasp]}))
    return str(path)


@pytest.mark.slow
def test_a_held_object_exits_0_and_an_unreachable_plan_exits_3(tmp_path, box_scene):
    held = main(["run", str(DEFAULT_SCENARIO), str(box_scene), "--grasps", grasps_file(tmp_path / "g.json", BOX_GRASP),
                 "--out", str(tmp_path / "held"), "--quiet"])
    assert json.loads((tmp_path / "held" / "result.json").read_text())["status"] == "success"
    assert held == EXIT_OK == 0
    far = json.loads(json.dumps(BOX_GRASP))
    far["X_WP"][0][3] += 1.5          # 1.5 m further out: beyond the arm's reach
    failed = main(["run", str(DEFAULT_SCENARIO), str(box_scene), "--grasps", grasps_file(tmp_path / "far.json", far),
                   "--out", str(tmp_path / "far"), "--quiet"])
    result = json.loads((tmp_path / "far" / "result.json").read_text())
    assert result["status"] == "failure" and result["reason"] == "plan_failed"
    assert failed == EXIT_TRIAL_FAILED == 3


def test_a_bad_input_exits_2_and_help_lists_the_statuses(tmp_path, box_scene, capsys):
    assert main(["run", str(DEFAULT_SCENARIO), str(box_scene), "--grasps", str(tmp_path / "missing.json"),
                 "--out", str(tmp_path / "o"), "--quiet"]) == EXIT_USER_ERROR == 2
    assert "grasps file not found" in capsys.readouterr().err
    run_help = next(a for a in build_parser()._subparsers._group_actions[0].choices.items() if a[0] == "run")[1]
    assert "3 the trial ran and failed" in run_help.format_help()


def test_every_user_error_kind_is_a_usn_drake_error_and_exits_2(monkeypatch, capsys):
    """One base for the errors a user can fix: the command line reports any of them in one line."""
    from usn_drake import cli, errors
    from usn_drake.experiments.store import ExperimentError
    from usn_drake.fileio import OutputError
    from usn_drake.station.yaml_check import ScenarioError

    kinds = (errors.CheckpointError, errors.DatasetError, errors.CloudError, errors.GraspFileError,
             errors.RequestError, ScenarioError, OutputError, ExperimentError, cli.UserError)
    assert issubclass(errors.PerceptionError, errors.UsnDrakeError)     # reported with the scene's files (run)
    assert all(issubclass(k, errors.UsnDrakeError) for k in kinds)
    assert all(issubclass(k, ValueError) for k in kinds if k is not cli.UserError)   # callers catching that still do
    for kind in kinds:
        def fail(args, kind=kind):
            raise kind(f"{kind.__name__} at fault")
        monkeypatch.setattr("usn_drake.commands.objects._cmd_objects", fail)
        assert main(["objects"]) == EXIT_USER_ERROR
        assert capsys.readouterr().err == f"usn-drake: error: {kind.__name__} at fault\n"
