"""The ``usn-drake`` commands' results, through ``usn_drake.cli.main`` in-process: the same seed
gives the same files, another seed changes what it should; ``data show``, ``evaluate`` (on known
answers) and ``grasp --planner anneal``."""

import json

import numpy as np
import pytest

from usn_drake.cli import main

# Keys of the JSON results that measure or name the machine, not the result.
TIMING_KEYS = ("timings", "pairs_per_s", "machine")

DATA_MAKE = ["--procedural", "1", "--procedural-holdout", "1", "--no-ycb", "--views", "1",
             "--views-holdout-view", "1", "--views-holdout-model", "1", "--workers", "1"]


def _without_timings(doc: dict) -> dict:
    return {k: v for k, v in doc.items() if k not in TIMING_KEYS}


def _npz(path) -> dict:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """35 examples: one view of each of 11 training and 13 holdout models (plus a new view each)."""
    out = tmp_path_factory.mktemp("data") / "ds"
    assert main(["data", "make", "--out", str(out), "--seed", "0", *DATA_MAKE]) == 0
    return out


# --- seeds --------------------------------------------------------------------------------------

def test_data_make_is_reproducible_from_its_seed(tmp_path, dataset):
    """Shards are compressed archives with timestamps inside: their arrays are what must repeat."""
    args = ["--splits", "holdout_model", *DATA_MAKE]
    assert main(["data", "make", "--out", str(tmp_path / "same"), "--seed", "0", *args]) == 0
    assert main(["data", "make", "--out", str(tmp_path / "other"), "--seed", "1", *args]) == 0
    ours = _npz(dataset / "holdout_model" / "shard-00000.npz")
    same = _npz(tmp_path / "same" / "holdout_model" / "shard-00000.npz")
    other = _npz(tmp_path / "other" / "holdout_model" / "shard-00000.npz")
    assert list(same) == list(ours)
    for k in ours:
        np.testing.assert_array_equal(same[k], ours[k], err_msg=k)
    # Another seed: other viewpoints of the same objects.
    np.testing.assert_array_equal(other["object_index"], ours["object_index"])
    assert not np.array_equal(other["X_WC"], ours["X_WC"])
    assert not np.array_equal(other["inputs"], ours["inputs"])


def test_complete_is_reproducible_from_its_seed(tmp_path, can_cloud):
    def complete(name, seed):
        out = tmp_path / name
        assert main(["complete", "--cloud", str(can_cloud), "--samples", "2", "--seed", str(seed), "--no-plot",
                     "--out", str(out)]) == 0
        return out

    a, b, c = complete("a", 7), complete("b", 7), complete("c", 8)
    names = sorted(p.name for p in a.iterdir())
    assert names == ["grids.npz", "mean.obj", "sample_00.obj", "sample_01.obj", "summary.json"]
    assert sorted(p.name for p in b.iterdir()) == names
    for name in ("mean.obj", "sample_00.obj", "sample_01.obj"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    ga, gb, gc = _npz(a / "grids.npz"), _npz(b / "grids.npz"), _npz(c / "grids.npz")
    for k in ga:
        np.testing.assert_array_equal(ga[k], gb[k], err_msg=k)
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert _without_timings(sa) == _without_timings(sb)
    # Another seed: other dropout masks, so other samples and mean; the same input and frame.
    for k in ("input", "frame", "X_WC"):
        np.testing.assert_array_equal(gc[k], ga[k], err_msg=k)
    assert not np.array_equal(gc["samples"], ga["samples"])
    assert (c / "mean.obj").read_bytes() != (a / "mean.obj").read_bytes()


def test_grasp_is_reproducible_from_its_seed(tmp_path, can_cloud):
    def grasp(name, seed):
        out = tmp_path / name
        assert main(["grasp", "--cloud", str(can_cloud), "--samples", "2", "--candidates", "12", "--seed", str(seed),
                     "--no-plot", "--out", str(out)]) == 0
        return json.loads(out.read_text())

    a, b, c = grasp("a.json", 7), grasp("b.json", 7), grasp("c.json", 8)
    assert a["grasps"] and _without_timings(a) == _without_timings(b)
    assert a["approach_points"] == "ellipsoid"  # where the candidates started is part of the record
    # Another seed: other sampled shapes, so other per-sample scores; the uniform grid of
    # candidates does not depend on the seed.
    assert c["seed"] == 8 and c["candidates"] == a["candidates"] == 12
    eps_a = {g["candidate"]: g["epsilon"] for g in a["grasps"]}
    eps_c = {g["candidate"]: g["epsilon"] for g in c["grasps"]}
    assert any(eps_c[k] != eps_a[k] for k in eps_a.keys() & eps_c.keys())


def test_grasp_with_the_annealing_planner(tmp_path, can_cloud):
    """--planner anneal: max(4, candidates // 20) chains, each returning its best state; the same
    seed gives the same grasps, another seed other chains. SN completes deterministically, so
    only the annealing sees the seed."""
    def grasp(name, seed):
        out = tmp_path / name
        assert main(["grasp", "--cloud", str(can_cloud), "--method", "sn", "--candidates", "80", "--planner",
                     "anneal", "--seed", str(seed), "--no-plot", "--out", str(out)]) == 0
        return json.loads(out.read_text())

    a, b, c = grasp("a.json", 3), grasp("b.json", 3), grasp("c.json", 4)
    assert a["planner"] == "anneal" and a["candidates"] == 4
    assert 1 <= len(a["grasps"]) <= 4
    means = [g["mean_epsilon"] for g in a["grasps"]]
    assert means == sorted(means, reverse=True) and means[0] > 0
    for g in a["grasps"]:
        assert g["epsilon"] == [g["mean_epsilon"]]                # one (deterministic) shape
    assert _without_timings(a) == _without_timings(b)
    poses = lambda doc: np.array([g["X_WP"] for g in doc["grasps"]])  # noqa: E731
    assert poses(c).shape != poses(a).shape or not np.allclose(poses(c), poses(a))


# --- data show ----------------------------------------------------------------------------------

def test_data_show_writes_a_png(tmp_path, dataset, monkeypatch, capsys):
    out = tmp_path / "ex.png"
    assert main(["data", "show", "--data", str(dataset), "--split", "holdout_model", "--index", "12",
                 "--out", str(out)]) == 0
    png = out.read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    # Without --out: under runs/, named after the dataset, not loose in the working folder.
    monkeypatch.chdir(tmp_path)
    assert main(["data", "show", "--data", str(dataset)]) == 0
    assert (tmp_path / "runs" / "data_show" / f"{dataset.name}-train-0.png").read_bytes()[:4] == b"\x89PNG"
    assert not (tmp_path / "train-0.png").exists()
    capsys.readouterr()


@pytest.mark.parametrize("args,message", [
    (["--split", "holdout_model", "--index", "999"], "--index 999: split 'holdout_model' has "),
    (["--split", "nope"], "no split 'nope'"),
])
def test_data_show_rejects_a_bad_example(tmp_path, dataset, capsys, args, message):
    out = tmp_path / "bad.png"
    assert main(["data", "show", "--data", str(dataset), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()


# --- evaluate -----------------------------------------------------------------------------------

def _saturated_checkpoints(folder):
    """Networks with known outputs: a USN that predicts every voxel occupied, whatever its dropout
    masks, and a VA that predicts the grid's half i < 20."""
    import torch

    from usn_drake.completion.checkpoints import save_checkpoint
    from usn_drake.completion.networks import USN, VA, USNConfig, VAConfig

    usn, va = USN(USNConfig(width=0.125)), VA(VAConfig(filters=2, hidden=(4,)))
    half = np.zeros((40, 40, 40), bool)
    half[:20] = True
    with torch.no_grad():
        usn.dec3.weight.zero_()
        usn.dec3.bias.fill_(50.0)                      # sigmoid(50) = 1 in float32
        last = va.head[-1]
        last.weight.zero_()
        last.bias.copy_(torch.from_numpy(np.where(half.ravel(), 50.0, -50.0)))
    return save_checkpoint(folder / "usn.pt", usn), save_checkpoint(folder / "va.pt", va), half


def test_evaluate_measures_known_jaccards(tmp_path, dataset, capsys):
    from usn_drake.data.dataset import load_split
    from usn_drake.geometry.jaccard import jaccard_grids

    usn, va, half = _saturated_checkpoints(tmp_path)
    out = tmp_path / "eval.json"
    assert main(["evaluate", "--data", str(dataset), "--usn", str(usn), "--va", str(va), "--samples", "2",
                 "--limit", "0", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    result = json.loads(out.read_text())
    full = np.ones((40, 40, 40), bool)
    for split in ("train", "holdout_view", "holdout_model"):
        data = load_split(dataset, split)
        targets = data.unpack("targets", np.arange(len(data)))
        occupied = np.array([jaccard_grids(full, t) for t in targets])   # = |target| / 40^3
        halves = np.array([jaccard_grids(half, t) for t in targets])
        for method, expected in (("sn", occupied), ("usn", occupied), ("va", halves)):
            cell = result["table"][method][split]
            assert cell["examples"] == len(data)
            assert cell["jaccard"] == pytest.approx(expected.mean(), abs=1e-12), (method, split)
        if split == "holdout_model":
            # New seeds of the training families and the families never trained on, one each.
            from usn_drake.data.procedural import HOLDOUT_FAMILIES

            unseen = np.array([any(n.startswith(f"proc_{f}_") for f in HOLDOUT_FAMILIES) for n in data.object_names])
            groups = result["holdout_model_groups"]
            assert set(groups["sn"]) == {"seen_family", "unseen_family"}
            from usn_drake.data.procedural import TRAINING_FAMILIES

            assert groups["va"]["unseen_family"]["examples"] == unseen.sum() == len(HOLDOUT_FAMILIES)
            assert groups["va"]["seen_family"]["examples"] == len(TRAINING_FAMILIES)
            assert groups["va"]["unseen_family"]["jaccard"] == pytest.approx(halves[unseen].mean(), abs=1e-12)
            assert groups["usn"]["seen_family"]["jaccard"] == pytest.approx(occupied[~unseen].mean(), abs=1e-12)
    assert 0.05 < occupied.mean() < 0.5 and 0 < halves.mean() < 1    # not degenerate answers
    sn_row = next(line for line in printed.splitlines() if line.startswith("| SN"))
    assert f"{result['table']['sn']['train']['jaccard']:.3f}" in sn_row


# Evaluate's batches and this test's batch hold the same two examples, so the probabilities agree
# to float32 rounding; a voxel at exactly 0.5 could still flip, moving a Jaccard by 1/|union|
# (unions here hold thousands of voxels). Pairing a prediction with another example's truth moves it by > 0.05.
PAIRED_JACCARD_TOL = 1e-3


def test_evaluate_pairs_each_prediction_with_its_own_example(tmp_path, dataset, capsys):
    """--limit 2: the first and the last example of each split (evenly spaced), each scored
    against its own truth: the shipped network's SN Jaccard, measured here independently."""
    import torch

    from usn_drake.completion.sampler import DEFAULT_CHECKPOINTS, ShapeCompleter
    from usn_drake.data.dataset import load_split
    from usn_drake.geometry.jaccard import jaccard_grids

    out = tmp_path / "eval.json"
    assert main(["evaluate", "--data", str(dataset), "--no-va", "--samples", "1", "--limit", "2",
                 "--out", str(out)]) == 0
    capsys.readouterr()
    result = json.loads(out.read_text())
    assert set(result["table"]) == {"sn", "usn"} and result["usn_checkpoint"] == str(DEFAULT_CHECKPOINTS["usn"])
    model = ShapeCompleter.from_checkpoint("sn").model
    for split in ("train", "holdout_view", "holdout_model"):
        data = load_split(dataset, split)
        ends = [0, len(data) - 1]
        x = torch.from_numpy(data.unpack("inputs", np.array(ends)).astype(np.float32))[:, None]
        with torch.no_grad():
            p = model(x)[:, 0].numpy()
        own = [jaccard_grids(p[k], data.unpack("targets", i)) for k, i in enumerate(ends)]
        swapped = [jaccard_grids(p[k], data.unpack("targets", i)) for k, i in enumerate(ends[::-1])]
        cell = result["table"]["sn"][split]
        assert cell["examples"] == 2
        assert cell["jaccard"] == pytest.approx(np.mean(own), abs=PAIRED_JACCARD_TOL), split
        assert abs(np.mean(swapped) - np.mean(own)) > 50 * PAIRED_JACCARD_TOL


def test_the_trial_report_says_what_was_chosen_and_warns_when_it_has_no_force_closure():
    from usn_drake.cli import trial_report_lines

    def result(status: str, mean_epsilon: float) -> dict:
        return {"status": status, "success": False, "reason": "never_grasped", "stage": "lift", "plan_failure": None,
                "method": "oracle", "samples": 1, "grasps_ranked": 560, "candidates": 600,
                "table_check_rejections_in_whole_ranking": 532, "chosen_grasp": {"rank": 498, "mean_epsilon": mean_epsilon},
                "rejected": {"count": 498, "by_reason": {"pregrasp_below_table": 497, "grasp_ik_failed": 1}}}

    planned = trial_report_lines(result("planned", 0.0))
    assert planned[1].startswith("chose (not executed) #498 (ranks count from 0; mean epsilon 0.0000); the 498")
    assert "no grasp the robot can execute is in force closure" in planned[2]
    assert planned[-1] == "PLANNED (not executed: --until planning)"
    failed = trial_report_lines(result("failure", 0.0123))
    assert failed[1].startswith("executed #498") and not any("warning" in line for line in failed)
    assert failed[-1] == "FAILURE: never_grasped (during lift)"


def test_a_cloud_without_a_camera_pose_is_said_to_be_read_in_the_camera_frame(tmp_path, can_cloud, capsys):
    """Points alone in a .npz are taken as camera-frame; a world-frame cloud saved that way would
    give a wrong completion with no error, so `complete` says what it assumed (not for .npy, whose
    frame is documented, nor for a cloud that brings its X_WC)."""
    bare = tmp_path / "bare.npz"
    np.savez(bare, points=np.load(can_cloud)["points"])
    args = ["--samples", "1", "--no-plot", "--no-sample-meshes"]
    assert main(["complete", "--cloud", str(bare), *args, "--out", str(tmp_path / "a")]) == 0
    assert "bare.npz has no camera pose" in capsys.readouterr().err
    assert main(["complete", "--cloud", str(can_cloud), *args, "--out", str(tmp_path / "b")]) == 0
    assert "has no camera pose" not in capsys.readouterr().err
