"""`usn-drake evaluate`'s tables on a small real dataset with the shipped checkpoint."""

import numpy as np
import pytest

from usn_drake.app.completion_eval import evaluate_completion, evenly_spaced, object_group, table_markdown
from usn_drake.completion.sampler import DEFAULT_CHECKPOINTS
from usn_drake.data.dataset import DatasetError, DatasetSpec, build_dataset


@pytest.fixture(scope="module")
def small_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval") / "ds"
    spec = DatasetSpec(procedural_per_family=1, procedural_holdout_per_family=1, use_ycb=False, views_train=1,
                       views_holdout_view=1, views_holdout_model=1, shard_size=64)
    build_dataset(out, spec, workers=1, progress=False)
    return out


@pytest.mark.slow
def test_evaluate_scores_meshes_hull_groups_and_auroc(small_data):
    limit = 6
    r = evaluate_completion(small_data, DEFAULT_CHECKPOINTS["usn"], None, samples=4, limit=limit,
                            compare_usn=DEFAULT_CHECKPOINTS["usn"], progress=False)
    h = r["holdout_model"]
    # --limit holds for the holdout-model pass and its groups too (it used to be ignored there).
    assert h["examples"] == limit
    assert sum(g["examples"] for g in r["holdout_model_groups"]["usn"].values()) == limit
    assert sum(f["examples"] for f in h["families"].values()) == limit
    expected = [h_rec["object"] for h_rec in h["records"]]
    names = sorted(r["holdout_model"]["objects"])
    assert sorted(set(expected)) == names
    for rec in h["records"]:
        for k in ("hull_mesh_jaccard", "usn_mesh_jaccard", "sn_mesh_jaccard", "usn_grid_jaccard"):
            assert 0.0 <= rec[k] <= 1.0
        assert 0.0 <= rec["usn_auroc"] <= 1.0 and rec["usn_mean_variance"] >= 0
    # The comparison checkpoint is the same file with the same seeds: the same numbers.
    assert h["all"]["usn_mesh_jaccard"] == h["all"]["usn_compare_mesh_jaccard"]
    assert r["table"]["usn"]["holdout_model"]["jaccard"] == r["table"]["usn_compare"]["holdout_model"]["jaccard"]
    # A real completion beats nothing: USN's mesh Jaccard is well above zero on these shapes.
    assert h["all"]["usn_mesh_jaccard"] > 0.4
    assert 0.0 <= h["at_or_above_hull"]["usn"]["fraction"] <= 1.0
    text = table_markdown(r)
    assert "visible hull" in text and "AUROC" in text and "Mesh Jaccard" in text


def test_evaluate_refuses_a_dataset_that_does_not_re_render(small_data, tmp_path):
    """The holdout pass re-renders each view from the job list; a shard from other code is named."""
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(small_data, bad)
    shard = bad / "holdout_model" / "shard-00000.npz"
    with np.load(shard) as z:
        arrays = dict(z)
    arrays["inputs"] = np.roll(arrays["inputs"], 1, axis=0)
    np.savez_compressed(shard, **arrays)
    with pytest.raises(DatasetError, match="does not re-render"):
        evaluate_completion(bad, DEFAULT_CHECKPOINTS["usn"], None, samples=2, limit=2, meshes=False,
                            progress=False)


def test_groups_and_spacing():
    assert object_group("025_mug") == "ycb"
    assert object_group("proc_bracket_1000000") == "unseen_family"
    assert object_group("proc_tube_1000000") == "seen_family"
    assert list(evenly_spaced(10, 3)) == [0, 4, 9] and len(evenly_spaced(5, None)) == 5
