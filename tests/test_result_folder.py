"""Result folders: built beside their place and swapped in whole, never half-written."""

from __future__ import annotations

import pytest

from usn_drake.fileio import OutputError, ResultFolder, check_output_folder

from conftest import DEFAULT_SCENARIO


def test_a_new_result_replaces_the_old_one_whole(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "sample_19.obj").write_text("stale")
    (out / "summary.json").write_text("old")
    with ResultFolder(out) as work:
        (work / "summary.json").write_text("new")
        assert not (out / "summary.json").read_text() == "new"    # nothing visible before the end
    assert (out / "summary.json").read_text() == "new"
    assert not (out / "sample_19.obj").exists()                   # no stale file from the old run
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]   # no temporary folder left


def test_a_failed_run_leaves_the_old_result_untouched(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text("old")
    with pytest.raises(RuntimeError):
        with ResultFolder(out) as work:
            (work / "summary.json").write_text("half")
            raise RuntimeError("killed mid-way")
    assert (out / "summary.json").read_text() == "old"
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
