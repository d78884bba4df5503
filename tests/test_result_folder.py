"""Result folders: built beside their place and swapped in whole, never half-written."""

from __future__ import annotations

import pytest

from usn_drake.fileio import OutputError, ResultFolder, check_output_folder

from conftest import DEFAULT_SCENARIO

OLD = '{"command": "complete", "note": "old"}'


def test_a_new_result_replaces_the_old_one_whole(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "sample_19.obj").write_text("stale")
    (out / "summary.json").write_text(OLD)
    with ResultFolder(out, command="complete") as work:
        (work / "summary.json").write_text("new")
        assert (out / "summary.json").read_text() == OLD           # nothing visible before the end
    assert (out / "summary.json").read_text() == "new"
    assert not (out / "sample_19.obj").exists()                   # no stale file from the old run
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]   # no temporary folder left


def test_a_failed_run_leaves_the_old_result_untouched(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text(OLD)
    with pytest.raises(RuntimeError):
        with ResultFolder(out) as work:
            (work / "summary.json").write_text("half")
            raise RuntimeError("killed mid-way")
    assert (out / "summary.json").read_text() == OLD
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_output_paths_are_checked_before_any_work(tmp_path, capsys):
    from usn_drake.cli import main

    a_file = tmp_path / "taken"
    a_file.write_text("not a folder")
    with pytest.raises(OutputError, match="not a folder"):
        check_output_folder(a_file)
    assert main(["run", str(DEFAULT_SCENARIO), "--out", str(a_file), "--quiet"]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err
    assert main(["run", str(DEFAULT_SCENARIO), "--out", str(tmp_path / "o"), "--html", str(tmp_path / "x.png"),
                 "--quiet"]) == 2
    assert "must end in .html" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert a_file.read_text() == "not a folder"


def test_files_a_user_added_to_a_result_are_never_deleted_by_the_next_run(tmp_path):
    """A result lists what it wrote (``summary.json``'s ``result_files``): re-running into it
    replaces those, but a file the user put there since stops the run before any work."""
    import json

    out = tmp_path / "res"
    with ResultFolder(out, command="complete") as work:
        (work / "summary.json").write_text('{"command": "complete"}')
        (work / "meshes").mkdir()
        (work / "meshes" / "mean.obj").write_text("v 0 0 0")
    assert json.loads((out / "summary.json").read_text())["result_files"] == ["meshes/mean.obj", "summary.json"]
    with ResultFolder(out, command="complete") as work:        # only its own files: replaced
        (work / "summary.json").write_text('{"command": "complete"}')
    (out / "notes.txt").write_text("what I saw")
    (out / "sub").mkdir()
    (out / "sub" / "plot.png").write_bytes(b"png")
    with pytest.raises(OutputError, match=r"did not write \(notes.txt, sub/plot.png\)"):
        ResultFolder(out, command="complete")
    assert (out / "notes.txt").read_text() == "what I saw" and (out / "sub" / "plot.png").exists()
    (out / "notes.txt").unlink()
    (out / "sub" / "plot.png").unlink()
    (out / ".DS_Store").write_bytes(b"browser")             # a file browser's own litter never blocks
    with ResultFolder(out, command="complete") as work:
        (work / "summary.json").write_text('{"command": "complete"}')
        (work / "meshes").mkdir()
        (work / "meshes" / "mean.obj").write_text("v 1 1 1")
        (out / "late.txt").write_text("added while it ran")  # after the check: kept, moved across
        (out / "meshes").mkdir()
        (out / "meshes" / "mean.obj").write_text("mine")    # a clash with a new result file: kept aside
    assert (out / "late.txt").read_text() == "added while it ran"
    assert (out / "meshes" / "mean.obj").read_text() == "v 1 1 1"
    assert (out / "meshes" / "mean.obj.kept").read_text() == "mine"


def test_a_meshcat_page_is_never_written_into_another_result_folder(tmp_path, capsys):
    from usn_drake.cli import main

    other = tmp_path / "completed"
    other.mkdir()
    (other / "summary.json").write_text('{"command": "complete"}')
    assert main(["run", str(DEFAULT_SCENARIO), "--out", str(tmp_path / "o"), "--html", str(other / "x.html"),
                 "--quiet"]) == 2
    assert "inside a `complete` result folder" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and sorted(p.name for p in other.iterdir()) == ["summary.json"]


def test_ply_clouds_carry_their_frame(tmp_path):
    """A world-frame cloud written as .ply reads back as world-frame with its camera pose; a plain
    .ply (no usn_drake comments) is still a camera-frame cloud."""
    import numpy as np
    import trimesh

    from usn_drake.geometry.cloud_io import ply_with_frame, read_cloud

    rng = np.random.default_rng(0)
    points = rng.uniform(-0.05, 0.05, (200, 3)) + [0.55, 0.0, 0.05]
    X_WC = np.eye(4)
    X_WC[:3, 3] = [0.55, 0.65, 0.4]
    plain = trimesh.PointCloud(points).export(file_type="ply")
    (tmp_path / "world.ply").write_bytes(ply_with_frame(plain, "world", X_WC))
    (tmp_path / "plain.ply").write_bytes(plain)
    world = read_cloud(tmp_path / "world.ply")
    assert world.frame == "world"
    np.testing.assert_array_equal(world.X_WC, X_WC)
    np.testing.assert_allclose(world.points, points, atol=1e-6)     # float32 in the file
    assert read_cloud(tmp_path / "plain.ply").frame == "camera"


def test_only_a_result_of_the_same_command_is_replaced(tmp_path):
    """A result folder is replaced whole: a folder of someone's files, another command's result,
    or a folder holding an input is refused before any work, and left as it was."""
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    with pytest.raises(OutputError, match="not a usn-drake result"):
        ResultFolder(mine, command="complete")
    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.json").write_text('{"stages_run": ["perception"]}')    # an older `run` result
    with pytest.raises(OutputError, match="holds a `run` result"):
        ResultFolder(run, command="complete")
    with pytest.raises(OutputError, match="holds the input"):
        check_output_folder(run, "run", inputs=[run / "object_cloud.npz"])
    assert (mine / "thesis.tex").read_text() == "years of work"
    check_output_folder(tmp_path / "empty", "complete")                    # new: fine


def test_a_killed_runs_leftovers_are_tidied_and_an_old_result_restored(tmp_path):
    """A SIGKILL leaves a hidden half-built folder (and, between the two renames, the old result
    moved aside); the next run of that folder removes the first and restores the second."""
    import subprocess
    import sys

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    out = tmp_path / "res"
    (tmp_path / f".res.{dead}.abc.tmp").mkdir()
    old = tmp_path / f".res.{dead}.def.old"
    old.mkdir()
    (old / "summary.json").write_text(OLD)
    with pytest.raises(RuntimeError):
        with ResultFolder(out, command="complete"):
            raise RuntimeError("this run fails too")
    assert (out / "summary.json").read_text() == OLD
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def _can_cloud(folder):
    import numpy as np
    import trimesh

    from usn_drake.data.views import look_at, render_partial_view

    can = trimesh.creation.cylinder(radius=0.035, height=0.12, sections=64)
    can.apply_translation([0.55, 0.0, 0.06])
    X_WC = look_at([0.55, 0.65, 0.40], [0.55, 0.0, 0.06])
    path = folder / "can.npz"
    np.savez(path, points=render_partial_view(can, X_WC).points_W, X_WC=X_WC)
    return path


def test_rerunning_complete_with_fewer_samples_leaves_no_stale_mesh(tmp_path):
    import json

    from usn_drake.cli import main

    cloud, out = _can_cloud(tmp_path), tmp_path / "res"
    assert main(["complete", "--cloud", str(cloud), "--samples", "3", "--no-plot", "--out", str(out)]) == 0
    assert (out / "sample_02.obj").exists()
    assert main(["complete", "--cloud", str(cloud), "--samples", "2", "--no-plot", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["command"] == "complete" and summary["samples"] == 2
    assert sorted(p.name for p in out.iterdir()) == ["grids.npz", "mean.obj", "sample_00.obj", "sample_01.obj",
                                                     "summary.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["can.npz", "res"]      # no temporary folder left


def test_grasp_writes_its_figure_beside_the_json_never_over_it(tmp_path):
    import json

    from usn_drake.cli import main

    cloud, out = _can_cloud(tmp_path), tmp_path / "g.json"
    args = ["grasp", "--cloud", str(cloud), "--samples", "2", "--candidates", "12", "--out", str(out)]
    assert main(args) == 0
    doc = json.loads(out.read_text())
    assert doc["grasps"] and doc["figure"] == "g.png"
    assert (tmp_path / "g.png").read_bytes()[:4] == b"\x89PNG"
    assert main(args + ["--no-plot"]) == 0                # the old figure would no longer match: it goes
    assert json.loads(out.read_text())["figure"] is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["can.npz", "g.json"]
