"""End to end on the shipped checkpoints: cloud file -> completion -> grasps -> re-scored on the truth."""

import json

import numpy as np
import pytest

from usn_drake.completion.sampler import DEFAULT_CHECKPOINTS
from usn_drake.geometry.cloud_io import read_cloud
from usn_drake.geometry.grids import CloudError


@pytest.fixture(scope="module")
def station_cloud(tmp_path_factory):
    """A real view of the mustard bottle, as the station's camera sees it."""
    from usn_drake.data import catalog
    from usn_drake.data.views import look_at, render_partial_view

    mesh = catalog.load_object("006_mustard_bottle").copy()
    mesh.apply_translation([0.55, 0.0, 0.0])
    X_WC = look_at([0.55, 0.65, 0.40], [0.55, 0.0, 0.08])
    view = render_partial_view(mesh, X_WC)
    folder = tmp_path_factory.mktemp("cloud")
    np.savez(folder / "cloud.npz", points=view.points_W, X_WC=X_WC)
    np.save(folder / "cloud_camera.npy", view.points_C)
    mesh.export(folder / "truth.obj")
    return folder, view, mesh


def test_cloud_files(tmp_path, station_cloud):
    folder, view, _ = station_cloud
    c = read_cloud(folder / "cloud.npz")
    assert c.frame == "world" and len(c.points) == len(view.points_W)
    c = read_cloud(folder / "cloud_camera.npy")
    assert c.frame == "camera" and np.allclose(c.X_WC, np.eye(4))
    bad = tmp_path / "bad.npz"
    np.savez(bad, pts=np.zeros((3, 3)))
    with pytest.raises(CloudError, match="needs a 'points' array"):
        read_cloud(bad)
    np.save(tmp_path / "flat.npy", np.zeros((5, 2)))
    with pytest.raises(CloudError, match="Nx3"):
        read_cloud(tmp_path / "flat.npy")
    np.save(tmp_path / "nan.npy", np.full((5, 3), np.nan))
    with pytest.raises(CloudError, match="no finite points"):
        read_cloud(tmp_path / "nan.npy")
    (tmp_path / "x.xyz").write_text("1 2 3")
    with pytest.raises(CloudError, match="unknown cloud format"):
        read_cloud(tmp_path / "x.xyz")


def test_shipped_checkpoints_load():
    from usn_drake.completion.checkpoints import load_checkpoint

    for kind, path in (("usn", DEFAULT_CHECKPOINTS["usn"]), ("va", DEFAULT_CHECKPOINTS["va"])):
        assert path.stat().st_size <= 25 * 2 ** 20
        load_checkpoint(path, expect_kind=kind)


@pytest.fixture(scope="module")
def holdout_examples():
    """One view of every holdout model the shipped checkpoints were measured on (the 13 procedural
    families of their dataset, 12 YCB), made as the dataset makes them. Families added since
    (issue 11: thin, long and hollow shapes) are not in their published figure."""
    from usn_drake.data import catalog, procedural
    from usn_drake.data.dataset import DatasetSpec, jobs_for, make_example

    published = tuple(procedural.FAMILIES)[:13]   # new families are appended; these keep their shapes
    spec = DatasetSpec(procedural_holdout_per_family=1, views_holdout_model=1)
    jobs = [j for j in jobs_for(spec, "holdout_model")
            if not j.object_name.startswith("proc_") or j.object_name.rsplit("_", 1)[0][5:] in published]
    assert len(jobs) == 25
    return [make_example(catalog.load_object(j.object_name), np.random.default_rng(j.seed), spec) for j in jobs]


# The model card's holdout-model Jaccard is a mean over 512 examples; 25 others scatter about it
# with the standard error of their own mean (sd / sqrt(25), ~0.035 for SN, ~0.065 for VA). A
# measured mean more than 3 standard errors off means the shipped weights are not the ones measured.
JACCARD_STANDARD_ERRORS = 3.0


@pytest.mark.parametrize("kind", ["usn", "va"])
def test_shipped_checkpoints_complete_holdout_objects_as_published(kind, holdout_examples):
    """Measured, not read back: grid Jaccard of the shipped network (dropout off: SN for usn.pt)
    against the true shapes of objects it never saw, near what its metadata claims."""
    import torch

    from usn_drake.completion.checkpoints import load_checkpoint
    from usn_drake.completion.networks import set_mc_dropout
    from usn_drake.geometry.jaccard import jaccard_grids

    model, meta = load_checkpoint(DEFAULT_CHECKPOINTS[kind], expect_kind=kind)
    set_mc_dropout(model, False)
    x = torch.from_numpy(np.stack([e.inputs for e in holdout_examples]).astype(np.float32))[:, None]
    with torch.no_grad():
        p = model(x)[:, 0].numpy()
    j = np.array([jaccard_grids(p[i], e.targets) for i, e in enumerate(holdout_examples)])
    seen_only = np.mean([jaccard_grids(e.inputs, e.targets) for e in holdout_examples])   # ~0.13
    standard_error = j.std(ddof=1) / np.sqrt(len(j))
    assert abs(j.mean() - meta["holdout_model_jaccard"]) < JACCARD_STANDARD_ERRORS * standard_error, (
        j.mean(), meta["holdout_model_jaccard"], standard_error)
    assert j.mean() > seen_only + 0.3           # it completes: far more than the visible voxels
    if kind == "usn":
        assert j.mean() > 0.7                   # the model card: SN 0.81 vs VA 0.58 on holdout models


@pytest.mark.slow
def test_complete_cli_on_a_station_view(tmp_path, station_cloud):
    import trimesh

    from usn_drake.cli import main
    from usn_drake.geometry.jaccard import jaccard_meshes

    folder, view, truth = station_cloud
    out = tmp_path / "c"
    assert main(["complete", "--cloud", str(folder / "cloud.npz"), "--samples", "8", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["samples"] == 8 and set(summary["timings"]) >= {"forward", "meshing", "total"}
    mean = trimesh.load(out / "mean.obj")
    assert mean.is_watertight
    assert jaccard_meshes(mean, truth, 40) > 0.5  # a real completion, in the cloud's (world) frame
    grids = np.load(out / "grids.npz")
    assert grids["samples"].shape == (8, 40, 40, 40) and grids["variance"].max() > 0
    assert len(list(out.glob("sample_*.obj"))) == 8


@pytest.mark.slow
def test_grasp_and_quality_cli(tmp_path, station_cloud):
    from usn_drake.cli import main

    folder, _, _ = station_cloud
    grasps = tmp_path / "grasps.json"
    assert main(["grasp", "--cloud", str(folder / "cloud.npz"), "--samples", "4", "--candidates", "60",
                 "--out", str(grasps)]) == 0
    doc = json.loads(grasps.read_text())
    g = doc["grasps"]
    assert g and set(doc["timings"]) >= {"completion", "closure", "quality", "total"}
    means = [x["mean_epsilon"] for x in g]
    assert means == sorted(means, reverse=True)
    for x in g[:3]:
        assert len(x["epsilon"]) == 4 and np.isclose(np.mean(x["epsilon"]), x["mean_epsilon"])
        assert np.asarray(x["X_WP"]).shape == (4, 4) and len(x["joints"]) == 7
    assert g[0]["mean_epsilon"] > 0
    assert len(g) <= 20 and all(np.all(np.isfinite(x["volume"])) for x in g)  # the kept grasps get volumes
    assert grasps.with_suffix(".png").read_bytes()[:4] == b"\x89PNG"
    by_volume = tmp_path / "by_volume.json"
    assert main(["grasp", "--cloud", str(folder / "cloud.npz"), "--samples", "4", "--candidates", "60",
                 "--metric", "volume", "--top", "3", "--no-plot", "--out", str(by_volume)]) == 0
    volumes = [x["mean_volume"] for x in json.loads(by_volume.read_text())["grasps"]]
    assert len(volumes) == 3 and volumes == sorted(volumes, reverse=True) and volumes[0] > 0
    assert not by_volume.with_suffix(".png").exists()
    scored = tmp_path / "q.json"
    assert main(["quality", "--mesh", str(folder / "truth.obj"), "--grasps", str(grasps), "--out", str(scored)]) == 0
    results = json.loads(scored.read_text())["results"]
    assert len(results) == len(g) and any(r["epsilon"] > 0 for r in results[:10])
    assert all("soft_finger_epsilon" not in r for r in results)
    # Soft fingers only add to the wrench space: never a smaller epsilon than point contacts (the
    # kernel and qhull agree to ~1e-7).
    soft = tmp_path / "q_soft.json"
    assert main(["quality", "--mesh", str(folder / "truth.obj"), "--grasps", str(grasps), "--torsion-radius", "0.006",
                 "--out", str(soft)]) == 0
    soft_doc = json.loads(soft.read_text())
    assert soft_doc["torsion_radius"] == 0.006
    assert all(s["soft_finger_epsilon"] >= r["epsilon"] - 1e-6 for s, r in zip(soft_doc["results"], results))
    assert any(s["soft_finger_epsilon"] > r["epsilon"] + 1e-6 for s, r in zip(soft_doc["results"], results))


def test_cli_names_a_bad_checkpoint(tmp_path, station_cloud, capsys):
    from usn_drake.cli import main

    folder, _, _ = station_cloud
    bad = tmp_path / "broken.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["complete", "--cloud", str(folder / "cloud.npz"), "--checkpoint", str(bad),
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "broken.pt" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()
