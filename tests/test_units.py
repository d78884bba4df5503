"""Small core pieces: clouds, atomic files, the Barrett driver mapping, YCB cleaning."""

import numpy as np
import pytest
import trimesh

from usn_drake.fileio import write_atomically, write_with
from usn_drake.geometry.clouds import crop_to_object, finite_points, transform_points


def test_crop_drops_table_outside_and_nonfinite():
    pts = np.array([[0.5, 0, 0.001], [0.5, 0, 0.05], [2.0, 0, 0.05], [np.nan, 0, 0.1], [0.5, 0.1, np.inf]])
    out = crop_to_object(pts, [0, -1, -1], [1, 1, 1], table_z=0.0, table_margin=0.004)
    np.testing.assert_array_equal(out, [[0.5, 0, 0.05]])
    assert finite_points(np.empty((0, 3))).shape == (0, 3)


def test_transform_points():
    X = np.eye(4)
    X[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    X[:3, 3] = [1, 2, 3]
    np.testing.assert_allclose(transform_points(X, [[1, 0, 0]]), [[1, 3, 3]])


def test_atomic_write_keeps_old_file_on_failure(tmp_path):
    target = tmp_path / "f.txt"
    write_atomically(target, "old")

    def explode(f):
        f.write(b"half")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError):
        write_with(target, explode)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.txt"]


def test_atomic_write_gives_the_permissions_open_would(tmp_path):
    """mkstemp makes 0600 files; the renamed result must get what open() gives under the umask."""
    import os

    old_mask = os.umask(0o027)
    try:
        write_atomically(tmp_path / "atomic.txt", "x")
        with open(tmp_path / "plain.txt", "w") as f:
            f.write("x")
    finally:
        os.umask(old_mask)
    mode = lambda name: (tmp_path / name).stat().st_mode & 0o777  # noqa: E731
    assert mode("plain.txt") == 0o640
    assert mode("atomic.txt") == mode("plain.txt")


def test_barrett_motor_mapping():
    from usn_drake.robots.barrett import coupled_distal
    from usn_drake.systems.drivers import BarrettMotorsToDesiredState

    joints = ["bh_finger1_spread", "bh_finger1_proximal_joint", "bh_finger1_distal_joint",
              "bh_finger2_proximal_joint", "bh_finger2_distal_joint", "bh_finger3_proximal_joint",
              "bh_finger3_distal_joint"]
    q = BarrettMotorsToDesiredState(joints).joint_targets(np.array([0.4, 1.0, 0.5, 2.0]))
    np.testing.assert_allclose(q, [0.4, 1.0, coupled_distal(1.0), 0.5, coupled_distal(0.5), 2.0, coupled_distal(2.0)])


def test_ycb_catalogue_and_cleaning():
    from usn_drake.data.ycb import ObjectNotFoundError, load_ycb, ycb_mesh_path, ycb_names

    assert len(ycb_names()) == 78
    mesh = load_ycb("006_mustard_bottle")
    assert mesh.is_watertight and mesh.volume > 0
    lo, hi = mesh.bounds
    assert lo[2] == pytest.approx(0.0)
    np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-9)
    with pytest.raises(ObjectNotFoundError, match="did you mean 006_mustard_bottle"):
        ycb_mesh_path("mustard")


def test_clean_mesh_drops_slivers():
    from usn_drake.data.ycb import clean_mesh

    body = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    sliver = trimesh.creation.box(extents=[0.001, 0.001, 0.001])
    sliver.apply_translation([0.2, 0, 0])
    cleaned = clean_mesh(trimesh.util.concatenate([body, sliver]))
    assert cleaned.is_watertight
    assert len(cleaned.split(only_watertight=False)) == 1


def test_object_model_cache(tmp_path, monkeypatch):
    from usn_drake.data.object_model import build_object_model

    monkeypatch.setenv("USN_DRAKE_CACHE", str(tmp_path))
    mesh = trimesh.creation.box(extents=[0.05, 0.06, 0.1])
    model = build_object_model("box", mesh)
    assert model.sdf_path.exists() and len(model.collision_paths) == 1  # convex: its own hull
    assert model.mass == pytest.approx(500.0 * 0.05 * 0.06 * 0.1)
    assert "vn " in model.visual_path.read_text()  # normals for the VTK renderer
    again = build_object_model("box", mesh)
    assert again.sdf_path == model.sdf_path
    with pytest.raises(ValueError, match="not watertight"):
        build_object_model("open", trimesh.Trimesh(mesh.vertices, mesh.faces[:-2]))


def test_cli_starts_without_the_heavy_libraries():
    """`usn-drake objects` and argument errors should not wait seconds for torch or pydrake to load."""
    import subprocess
    import sys

    heavy = ("torch", "pydrake", "trimesh", "numba")
    code = f"import sys, usn_drake.cli; print(sorted(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
