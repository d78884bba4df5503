"""The experiments package: resumable store, statistics, and tiny end-to-end runs (local and on Ray)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from usn_drake.experiments.store import ExperimentError, ResultStore

# A tiny E2: one object, one view, few candidates, two USN sample counts and SN (no oracle: its
# fine mesh SDF is the slow part). Real networks, real closure and quality kernels.
TINY = ["--objects", "013_apple", "--views", "1", "--candidates", "12", "--samples", "2",
        "--methods", "usn,sn"]


def test_store_resumes_skips_torn_lines_and_refuses_other_settings(tmp_path):
    store = ResultStore(tmp_path, "demo", {"a": 1})
    store.append({"key": "x", "value": 1.0})
    store.append({"key": "y", "value": 2.0})
    with open(store.rows_path, "a") as f:
        f.write('{"key": "z", "val')          # killed mid-write
    again = ResultStore(tmp_path, "demo", {"a": 1})
    assert again.done_keys() == {"x", "y"}
    assert [r["value"] for r in again.rows()] == [1.0, 2.0]
    with pytest.raises(ExperimentError, match="a differ"):
        ResultStore(tmp_path, "demo", {"a": 2})
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "dataset.json").write_text("{}")
    with pytest.raises(ExperimentError, match="not an experiment's folder"):
        ResultStore(tmp_path / "other", "demo", {})


def test_runner_runs_only_missing_items_and_records_errors(tmp_path):
    from usn_drake.experiments.fanout import FanOut
    from usn_drake.experiments.runner import ordered_rows, run_items

    store = ResultStore(tmp_path, "demo", {})
    items = [(f"k{i}", {"x": i}) for i in range(5)]
    first = run_items(_square, items, store, FanOut(), limit=2, progress=False)
    assert (first.ran, first.skipped) == (2, 0)
    second = run_items(_square, items, store, FanOut(), progress=False)
    assert (second.ran, second.skipped, second.failed) == (2, 2, 1)   # x = 3 raises
    assert [r["y"] for r in ordered_rows(store, items)] == [0, 1, 4, 16]
    assert [e["key"] for e in store.errors()] == ["k3"]


def _square(params):
    if params["x"] == 3:
        raise ValueError("three")
    return {"y": params["x"] ** 2}


def test_wilcoxon_and_mcnemar_match_scipy_and_hand_counts():
    from scipy import stats

    from usn_drake.experiments.stats import mcnemar_exact, success_rate, wilcoxon_greater

    rng = np.random.default_rng(0)
    b = rng.random(30)
    a = b + rng.normal(0.05, 0.05, 30)
    a[:3] = b[:3]                          # ties are dropped, as Wilcoxon does
    t = wilcoxon_greater(a, b)
    ref = stats.wilcoxon(a[3:], b[3:], alternative="greater")
    assert (t.nonzero, t.statistic, t.p) == (27, ref.statistic, pytest.approx(ref.pvalue))
    assert t.p < 0.01 and wilcoxon_greater(b, a).p > 0.99
    assert wilcoxon_greater(b, b).p is None
    m = mcnemar_exact(np.array([1, 1, 1, 1, 0, 1], bool), np.array([0, 0, 0, 1, 0, 0], bool))
    assert (m["a_only"], m["b_only"], m["p"]) == (4, 0, pytest.approx(0.125))
    r = success_rate(59, 100)
    assert r.ci_low < 0.59 < r.ci_high and r.ci_high - r.ci_low == pytest.approx(0.19, abs=0.01)


def test_power_of_paired_trials_against_the_known_value():
    """Connor's approximation: 30 % of the pairs disagreeing, a 10-point difference needs 233
    pairs for 80 % power at alpha 0.05 (two-sided); and 233 pairs detect those 10 points back."""
    from usn_drake.experiments.stats import mcnemar_detectable_difference, mcnemar_pairs_needed, power_analysis

    # (1.959964 sqrt(0.3) + 0.841621 sqrt(0.29))^2 / 0.01, by hand
    assert mcnemar_pairs_needed(0.3, 0.10) == pytest.approx(233.09, abs=0.01)
    assert mcnemar_detectable_difference(233, 0.3) == pytest.approx(0.0999, abs=0.0005)
    # 120 pairs: d = 0.1387, as (1.0735 + 0.8416 sqrt(0.3 - 0.01924))^2 / 0.01924 = 120.0
    assert mcnemar_detectable_difference(120, 0.3) == pytest.approx(0.1387, abs=0.0005)
    with pytest.raises(ValueError, match="difference"):
        mcnemar_pairs_needed(0.01, 0.2)            # a difference can be no larger than the discordance allows
    a = np.array([1, 1, 0, 1, 0, 1, 1, 0, 1, 1], bool)
    b = np.array([1, 0, 0, 1, 1, 1, 0, 0, 1, 1], bool)
    out = power_analysis(a, b)
    assert out["pairs"] == 10 and out["discordant_fraction"] == pytest.approx(0.3)
    assert out["pairs_needed_for_difference"] == 234


def test_the_object_stratified_test_against_a_hand_computed_cmh():
    """Two objects, each a 2 x 2 table (method x success). By hand, without continuity correction:
    object 1 [[8, 2], [5, 5]]: E = 10 * 13 / 20 = 6.5, V = 10 * 10 * 13 * 7 / (400 * 19) = 1.19737;
    object 2 [[6, 4], [3, 7]]: E = 10 * 9 / 20 = 4.5, V = 10 * 10 * 9 * 11 / (400 * 19) = 1.30263;
    CMH = ((8 - 6.5) + (6 - 4.5))^2 / (1.19737 + 1.30263) = 9 / 2.5 = 3.6, p = 0.0578 (chi2, 1 dof).
    An object where both methods always succeed says nothing and is left out."""
    from usn_drake.experiments.stats import stratified_test

    def outcomes(successes, n=10):
        return [True] * successes + [False] * (n - successes)

    a = outcomes(8) + outcomes(6) + outcomes(10)
    b = outcomes(5) + outcomes(3) + outcomes(10)
    strata = ["one"] * 10 + ["two"] * 10 + ["easy"] * 10
    out = stratified_test(np.array(a), np.array(b), strata)
    assert out["statistic"] == pytest.approx(3.6, abs=1e-9) and out["p"] == pytest.approx(0.05778, abs=1e-4)
    assert out["strata"] == 3 and out["informative_strata"] == 2 and out["pooled_odds_ratio"] > 1
    assert stratified_test(np.ones(4, bool), np.ones(4, bool), ["x"] * 4)["p"] is None


def test_grasp_sim_end_to_end_resumes_and_rows_rerun_alone(tmp_path, capsys):
    from usn_drake.cli import main
    from usn_drake.experiments import grasp_sim

    out = tmp_path / "e2"
    assert main(["experiment", "grasp-sim", "--out", str(out), "--quiet", *TINY]) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["complete"] and doc["this_run"]["ran"] == 1
    assert {"rows.csv", "table.md", "per_object_eps.png", "per_object_vol.png"} <= set(doc["files"])
    table = doc["summary"]["table"]
    assert set(table) == {"usn2", "sn"}
    [row] = [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]
    assert row["usn2_samples"] == 2 and row["sn_samples"] == 1 and row["sn_reached"] > 0
    assert 0 <= row["sn_eps"] <= 1 and row["sn_vol"] >= 0
    # Re-running resumes: nothing left to do.
    assert main(["experiment", "grasp-sim", "--out", str(out), "--quiet", *TINY]) == 0
    assert json.loads((out / "summary.json").read_text())["this_run"]["ran"] == 0
    # Other settings into the same folder are refused with exit status 2.
    assert main(["experiment", "grasp-sim", "--out", str(out), "--quiet", *TINY[:-1], "usn"]) == 2
    assert "other settings" in capsys.readouterr().err
    # So is the same command after the shipped network changed (its digest is a setting).
    from usn_drake.completion.sampler import DEFAULT_CHECKPOINTS

    retrained = tmp_path / "retrained.pt"
    retrained.write_bytes(DEFAULT_CHECKPOINTS["usn"].read_bytes() + b"\0")
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(DEFAULT_CHECKPOINTS, "usn", retrained)
        assert main(["experiment", "grasp-sim", "--out", str(out), "--quiet", *TINY]) == 2
    assert "networks differ" in capsys.readouterr().err
    assert json.loads((out / "config.json").read_text())["networks"]["usn"] == doc["config"]["networks"]["usn"]
    # The stored row carries its seeds: the item re-runs alone to the same numbers.
    config = grasp_sim.GraspSimConfig(objects=("013_apple",), views=1, candidates=12, samples=(2,),
                                      methods=("usn", "sn"))
    [(key, params)] = grasp_sim.items(config)
    assert key == row["key"] and params["dropout_seed"] == row["dropout_seed"]
    again = grasp_sim.grasp_sim_item(params)
    for k, v in again.items():
        if k != "timings":
            assert row[k] == pytest.approx(v), k


def test_bad_object_is_a_clear_error(tmp_path, capsys):
    from usn_drake.cli import main

    assert main(["experiment", "grasp-sim", "--out", str(tmp_path / "x"), "--objects", "no_such_thing"]) == 2
    assert "--objects: no_such_thing" in capsys.readouterr().err


@pytest.mark.slow
def test_ray_results_equal_the_local_run(tmp_path):
    ray = pytest.importorskip("ray")
    from usn_drake.experiments import grasp_sim
    from usn_drake.experiments.fanout import FanOut
    from usn_drake.experiments.runner import ordered_rows, run_items

    config = grasp_sim.GraspSimConfig(objects=("013_apple", "077_rubiks_cube"), views=1, candidates=24,
                                      samples=(2,), methods=("usn", "sn"))
    items = grasp_sim.items(config)
    local = ResultStore(tmp_path / "local", "grasp-sim", config.as_json())
    run_items(grasp_sim.grasp_sim_item, items, local, FanOut(), progress=False)
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    try:
        on_ray = ResultStore(tmp_path / "ray", "grasp-sim", config.as_json())
        stats = run_items(grasp_sim.grasp_sim_item, items, on_ray, FanOut(workers=2, ray_address="127.0.0.1"),
                          progress=False)
        assert stats.ran == 2 and stats.failed == 0
    finally:
        ray.shutdown()
    for a, b in zip(ordered_rows(local, items), ordered_rows(on_ray, items), strict=True):
        assert a.keys() == b.keys()
        for k in a:
            if k != "timings":
                assert a[k] == pytest.approx(b[k]), k


@pytest.mark.slow
def test_jaccard_and_uncertainty_end_to_end(tmp_path):
    from usn_drake.cli import main

    args = ["--per-split", "1", "--splits", "holdout_model,train", "--samples", "4", "--quiet"]
    assert main(["experiment", "jaccard", "--out", str(tmp_path / "e1"), *args]) == 0
    doc = json.loads((tmp_path / "e1" / "summary.json").read_text())
    table = doc["summary"]["table"]
    assert set(table) == {"holdout_model", "train"}
    for split in table.values():
        for m in ("va", "sn", "usn"):
            assert 0.0 < split[f"{m}_grid_jaccard"] <= 1.0 and 0.0 < split[f"{m}_mesh_jaccard"] <= 1.0
        assert 0.0 <= split["hull_mesh_jaccard"] <= 1.0
    assert (tmp_path / "e1" / "jaccard.png").stat().st_size > 1000
    assert main(["experiment", "uncertainty", "--out", str(tmp_path / "unc"), *args]) == 0
    row = json.loads((tmp_path / "unc" / "rows.jsonl").read_text().splitlines()[0])
    assert 0.5 < row["auroc"] <= 1.0     # the spread flags errors better than chance
    assert sum(row["var_bin_count"]) == sum(row["prob_bin_count"]) > 0
    assert sum(row["var_bin_wrong"]) <= row["wrong_voxels"]


def test_jaccard_on_an_augmented_dataset_rerenders_its_training_views(tmp_path):
    """E1's items re-render each view from its seed; an augmented train view must be re-rendered
    with the augmentation (and scored against the rescaled object), else it is not the stored one."""
    from usn_drake.cli import main
    from usn_drake.data.dataset import DatasetSpec, build_dataset
    from usn_drake.experiments import completion_items

    spec = DatasetSpec(procedural_per_family=1, procedural_holdout_per_family=1, use_ycb=False, views_train=1,
                       views_holdout_view=1, views_holdout_model=1, shard_size=64, augment=True)
    build_dataset(tmp_path / "aug", spec, workers=1, progress=False)
    args = ["--data", str(tmp_path / "aug"), "--splits", "train", "--per-split", "2", "--samples", "2", "--quiet"]
    assert main(["experiment", "jaccard", "--out", str(tmp_path / "e1"), *args]) == 0
    doc = json.loads((tmp_path / "e1" / "summary.json").read_text())
    assert doc["complete"] and doc["errors"] == []
    # The truth is the mesh that was rendered: rescaled, so not the catalogue's.
    config = completion_items.CompletionItemsConfig(data=str(tmp_path / "aug"), per_split=2, splits=("train",))
    [(_, params), _] = completion_items.items(config)
    truth, ex = completion_items.render(params)
    from usn_drake.data import catalog

    plain = catalog.load_object(params["object"])
    assert not np.allclose(truth.extents, plain.extents)


def test_trial_items_load_as_the_named_scenario(tmp_path):
    from usn_drake.experiments import trials
    from usn_drake.station.scenario import SCENARIO_DIR, load_scenario

    config = trials.TrialsConfig(objects=("025_mug", "011_banana"), methods=("usn", "oracle"), samples=7)
    its = trials.items(config)
    assert len(its) == 2 * 2 * 5 * 2 and len({k for k, _ in its}) == len(its)
    key, p = its[21]                   # yaw-major: yaw 144, across, the mug, oracle
    assert key == "025_mug/across/yaw_144/oracle"
    first = [k.split("/") for k, _ in its[:8]]   # a --limit 8 prefix: both objects and views at yaw 0
    assert {(o, v, y) for o, v, y, _ in first} == {(o, v, "yaw_000") for o in ("025_mug", "011_banana")
                                                   for v in ("left", "across")}
    overlay = tmp_path / "o.yaml"
    overlay.write_text(trials.trial_overlay(p))
    s = load_scenario(p["scenario"], SCENARIO_DIR / "overlays" / f"{p['view']}.yaml",
                      SCENARIO_DIR / "overlays" / f"{p['yaw']}.yaml", overlay)
    assert (s.object.name, s.object.yaw_deg, s.perception.camera, s.completion.method) == \
        ("025_mug", 144.0, "camera_across", "oracle")
    assert its[0][1]["samples"] == 7 and p["samples"] == 1


def test_ten_yaws_are_the_five_and_the_five_between_them(tmp_path):
    """``--yaws 10``: 240 paired scenes on the 12 objects; the protocol's five headings keep their
    shipped overlays and keys, the others go in the trial's own overlay; a count that does not
    divide 360 degrees is refused; only a non-default count enters the folder's settings."""
    from usn_drake.experiments import trials
    from usn_drake.experiments.store import ExperimentError
    from usn_drake.station.scenario import SCENARIO_DIR, load_scenario

    assert trials.yaw_labels(5) == trials.YAWS
    ten = trials.yaw_labels(10)
    assert ten[::2] == trials.YAWS and ten[1] == "yaw_036"
    config = trials.TrialsConfig(methods=("usn", "oracle"), yaws=10)
    its = trials.items(config)
    assert len(its) == 12 * 2 * 10 * 2 and len({k for k, _ in its}) == len(its)
    params = dict(its)
    between = params["025_mug/left/yaw_036/usn"]
    overlay = tmp_path / "o.yaml"
    overlay.write_text(trials.trial_overlay(between))
    overlays = trials._yaw_overlays(SCENARIO_DIR / "overlays", "yaw_036")
    s = load_scenario(between["scenario"], SCENARIO_DIR / "overlays" / "left.yaml", *overlays, overlay)
    assert overlays == () and (s.object.name, s.object.yaw_deg) == ("025_mug", 36.0)
    assert "yaw_deg" not in trials.trial_overlay(params["025_mug/left/yaw_072/usn"])
    with pytest.raises(ExperimentError, match="--yaws 7"):
        trials.items(trials.TrialsConfig(yaws=7))
    assert "yaws" not in trials.TrialsConfig().as_json() and config.as_json()["yaws"] == 10


def test_trials_summary_counts_rates_and_pairs():
    from usn_drake.experiments import trials

    rows = []
    for i in range(6):
        for m, ok in (("usn", i < 5), ("sn", i < 2)):
            rows.append({"object": "o", "view": "left", "yaw": f"y{i}", "method": m, "success": ok,
                         "stage": None if ok else "lift", "reason": None if ok else "dropped_during_lift",
                         "t_completion": 1.0, "t_grasp_evaluation": 2.0, "t_total": 20.0})
    s = trials.summarize(rows)
    assert (s["table"]["usn"]["successes"], s["table"]["sn"]["successes"]) == (5, 2)
    assert s["table"]["sn"]["failures_by_stage"] == {"lift": 4}
    [test] = s["paired_tests"]
    assert (test["a_only"], test["b_only"], test["pairs"]) == (3, 0, 6)


def test_bench_with_no_name_runs_every_benchmark(monkeypatch):
    from pathlib import Path

    import usn_drake.benchmarks.fidelity as fidelity
    from usn_drake.benchmarks import BENCHMARKS, suite

    called = []
    for name in ("station", "data", "meshing", "completion", "grasping", "trial", "hardware"):
        def fake(*a, _n=name, **k):
            called.append(_n)
            if _n == "data":
                raise RuntimeError("disk full")
            return {"benchmark": _n}
        monkeypatch.setattr(suite, f"bench_{name}", fake)
    monkeypatch.setattr(fidelity, "bench_fidelity", lambda *a, **k: called.append("fidelity") or {"ok": 1})
    doc = suite.bench_all(Path("x.yaml"))
    assert called == list(BENCHMARKS) and set(doc["results"]) == set(BENCHMARKS)
    assert doc["results"]["data"]["error"] == "RuntimeError: disk full"
    assert doc["versions"]["drake"] and "load_average_1m" in doc["machine"]


@pytest.mark.slow
def test_trials_experiment_runs_one_real_trial(tmp_path):
    from usn_drake.cli import main

    out = tmp_path / "e3"
    assert main(["experiment", "trials", "--out", str(out), "--objects", "077_rubiks_cube", "--methods", "oracle",
                 "--limit", "1", "--quiet"]) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["items_total"] == 10 and doc["items_stored"] == 1 and not doc["complete"]
    [row] = [json.loads(x) for x in (out / "rows.jsonl").read_text().splitlines()]
    assert row["status"] in ("success", "failure") and row["t_grasp_evaluation"] > 0
    assert (out / "per_object_success.png").exists()


def _pid(params: dict) -> dict:
    import os

    return {"pid": os.getpid()}


def test_workers_are_replaced_after_their_items():
    """``FanOut(items_per_worker=N)`` (for work that leaks, like Drake trials) runs even one worker in
    a child process and replaces it after N items; without it one worker is this process."""
    import os

    from usn_drake.experiments.fanout import FanOut, fan_out

    items = [(f"k{i}", {"i": i}) for i in range(5)]
    here = {row["pid"] for row in fan_out(_pid, items, FanOut())}
    assert here == {os.getpid()}
    recycled = [row["pid"] for row in fan_out(_pid, items, FanOut(items_per_worker=2))]
    assert len(recycled) == 5 and os.getpid() not in recycled
    assert len(set(recycled)) == 3            # 2 + 2 + 1 items
    assert FanOut(items_per_worker=2).describe() == "1 local process"


def _abort_on_two(params: dict) -> dict:
    import os

    if params["i"] == 2:
        os.abort()            # as a C++ assertion in Drake does: no Python exception
    return {"i": params["i"]}


def test_a_dying_worker_costs_only_its_batch():
    """A worker killed mid-item (SIGABRT) breaks its pool: that batch's unfinished items come back
    as error rows (the next run retries them) and later batches run in a fresh pool."""
    from usn_drake.experiments.fanout import FanOut, fan_out

    items = [(f"k{i}", {"i": i}) for i in range(6)]
    rows = list(fan_out(_abort_on_two, items, FanOut(items_per_worker=2)))
    assert sorted(r["key"] for r in rows) == [f"k{i}" for i in range(6)]
    errors = {r["key"] for r in rows if "error" in r}
    assert "k2" in errors and errors <= {"k2", "k3"}
    assert {r["i"] for r in rows if "error" not in r} >= {0, 1, 4, 5}


def _exits(params: dict) -> dict:
    raise SystemExit("Failure at multibody_plant.h: condition 'AllFinite(q_v)' failed.")


def test_an_item_raising_system_exit_is_an_error_row():
    """pydrake raises a C++ failure inside a Python system as SystemExit: one item's error row,
    not the end of the run."""
    from usn_drake.experiments.fanout import call_item

    row = call_item(_exits, "k", {"i": 0}, None)
    assert row["key"] == "k" and "AllFinite" in row["error"]


_NAPPER = '''
import os, sys, time
from pathlib import Path

def nap(params):
    Path(params["dir"], f"worker_{os.getpid()}").write_text("")
    time.sleep(120)
    return {}

if __name__ == "__main__":
    from usn_drake.experiments.fanout import FanOut, fan_out
    import napper
    items = [(f"k{i}", {"dir": sys.argv[1]}) for i in range(2)]
    try:
        for row in fan_out(napper.nap, items, FanOut(workers=2)):
            pass
    except KeyboardInterrupt:
        sys.exit(130)
'''


def _alive(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as f:   # a zombie is as good as gone
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:                  # reaped in between
        return False


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_stopping_a_pooled_run_stops_its_workers(tmp_path, sig):
    """SIGTERM to the parent stops the items in progress; SIGKILL (no cleanup possible) still
    leaves no worker running on: each notices its parent is gone."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    (tmp_path / "napper.py").write_text(_NAPPER)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(Path(__file__).parents[1])])}
    parent = subprocess.Popen([sys.executable, str(tmp_path / "napper.py"), str(tmp_path)], env=env)
    workers = []
    try:
        deadline = time.monotonic() + 60
        while len(list(tmp_path.glob("worker_*"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
        workers = [int(p.name.split("_")[1]) for p in tmp_path.glob("worker_*")]
        assert len(workers) == 2, "the workers never started"
        parent.send_signal(getattr(signal, sig))
        rc = parent.wait(timeout=30)
        assert rc == (130 if sig == "SIGTERM" else -signal.SIGKILL)   # SIGTERM: the interrupt path ran
        deadline = time.monotonic() + 10
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(_alive(w) for w in workers), f"workers still running after {sig} to their parent"
    finally:   # a failure leaves nothing sleeping behind
        parent.kill()
        for pid in workers:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_jaccard_scores_a_given_network_on_own_meshes(tmp_path):
    """``--usn`` reaches the workers (a barely trained network scores far below the shipped
    one on the same views) and is a setting (its digest); own meshes are the group own_mesh."""
    import hashlib

    import trimesh

    from usn_drake.cli import main
    from usn_drake.completion.checkpoints import save_checkpoint
    from usn_drake.completion.networks import USN, USNConfig

    trimesh.creation.box((0.06, 0.05, 0.10)).export(tmp_path / "block.obj")
    assert main(["data", "make", "--out", str(tmp_path / "ds"), "--procedural", "0", "--procedural-holdout", "0",
                 "--no-ycb", "--meshes-holdout", str(tmp_path / "block.obj"), "--views", "1",
                 "--views-holdout-model", "2", "--splits", "holdout_model", "--workers", "1"]) == 0
    save_checkpoint(tmp_path / "untrained.pt", USN(USNConfig(width=0.125)))
    args = ["--data", str(tmp_path / "ds"), "--splits", "holdout_model", "--per-split", "2", "--samples", "2",
            "--quiet"]
    scores = {}
    for name, extra in (("shipped", []), ("untrained", ["--usn", str(tmp_path / "untrained.pt")])):
        assert main(["experiment", "jaccard", "--out", str(tmp_path / name), *args, *extra]) == 0
        rows = [json.loads(line) for line in (tmp_path / name / "rows.jsonl").read_text().splitlines()]
        assert {r["group"] for r in rows} == {"own_mesh"} and len(rows) == 2
        scores[name] = np.mean([r["sn_grid_jaccard"] for r in rows])
        config = json.loads((tmp_path / name / "config.json").read_text())
    assert scores["untrained"] < scores["shipped"] - 0.2
    digest = hashlib.sha256((tmp_path / "untrained.pt").read_bytes()).hexdigest()[:16]
    assert config["usn_checkpoint"] == str(tmp_path / "untrained.pt") and config["networks"]["usn"] == digest


def test_one_stored_row_reruns_alone_from_the_command_line(tmp_path, capsys):
    """``--only KEY`` into a new folder with the same options runs that item alone, to the
    numbers stored for it; a key the experiment does not have is a clear error."""
    import trimesh

    from usn_drake.cli import main

    trimesh.creation.cylinder(0.03, 0.09).export(tmp_path / "can.stl")
    assert main(["data", "make", "--out", str(tmp_path / "ds"), "--procedural", "0", "--procedural-holdout", "0",
                 "--no-ycb", "--meshes-holdout", str(tmp_path / "can.stl"), "--views", "1",
                 "--views-holdout-model", "3", "--splits", "holdout_model", "--workers", "1"]) == 0
    args = ["--data", str(tmp_path / "ds"), "--splits", "holdout_model", "--per-split", "3", "--samples", "2",
            "--quiet"]
    assert main(["experiment", "uncertainty", "--out", str(tmp_path / "all"), *args]) == 0
    rows = [json.loads(line) for line in (tmp_path / "all" / "rows.jsonl").read_text().splitlines()]
    assert len(rows) == 3
    assert main(["experiment", "uncertainty", "--out", str(tmp_path / "one"), *args, "--only", rows[1]["key"]]) == 0
    [again] = [json.loads(line) for line in (tmp_path / "one" / "rows.jsonl").read_text().splitlines()]
    assert again["key"] == rows[1]["key"]
    for k, v in rows[1].items():
        if "time" not in k and "wall" not in k:
            assert again[k] == pytest.approx(v), k
    assert main(["experiment", "uncertainty", "--out", str(tmp_path / "none"), *args, "--only", "holdout_model/99"]) == 2
    assert "--only: 'holdout_model/99' is not an item" in capsys.readouterr().err
    assert not (tmp_path / "none").exists()


def test_benchmarks_end_to_end_algorithm1_is_the_planner_from_the_cloud():
    """``bench grasping``'s end-to-end entry runs the real completion, signed distances and
    planner on a real view, and its parts add up to no more than its total."""
    from usn_drake.benchmarks.grasping import _algorithm1_end_to_end
    from usn_drake.completion.sampler import ShapeCompleter
    from usn_drake.data import catalog
    from usn_drake.data.views import look_at, render_partial_view

    mesh = catalog.load_object("005_tomato_soup_can").copy()
    mesh.apply_translation([0.55, 0.0, 0.0])
    X_WC = look_at([0.55, 0.65, 0.40], [0.55, 0.0, 0.05])
    view = render_partial_view(mesh, X_WC)
    out = _algorithm1_end_to_end(ShapeCompleter.from_checkpoint("usn"), view.points_W, X_WC, 2, 24, repeats=3)
    assert out["grasps"] > 0 and 0 < out["pairs_closed"] <= 24 * 2
    # The median of three runs, and every run's total.
    assert out["runs"] == 3 and out["run_totals_s"] == sorted(out["run_totals_s"])
    assert out["total_s"] == out["run_totals_s"][1]
    assert out["runs_meeting_target"] == sum(t <= 2.0 for t in out["run_totals_s"])
    parts = ("completion_s", "signed_distance_s", "closure_s", "epsilon_bounds_s", "quality_s", "volume_of_kept_s")
    assert all(out[p] > 0 for p in parts) and sum(out[p] for p in parts) <= out["total_s"] + 1e-3
    assert out["meets_target"] == (out["total_s"] <= out["target_s"] == 2.0)


def test_where_candidates_start_is_part_of_each_experiments_settings(tmp_path):
    """Folders made with the authors' approach points (the default, and every folder made before
    the option) keep their settings; a radial run has other settings, so the store refuses to
    resume one into the other instead of mixing them."""
    from usn_drake.experiments import grasp_sim, trials

    from conftest import DEFAULT_SCENARIO

    assert "approach_points" not in trials.TrialsConfig().as_json()
    radial = tmp_path / "radial.yaml"
    assert "\ngrasping:" not in DEFAULT_SCENARIO.read_text()      # so appending it gives no repeated key
    radial.write_text(DEFAULT_SCENARIO.read_text() + "\ngrasping:\n  approach_points: radial\n")
    assert trials.TrialsConfig(scenario=str(radial)).as_json()["approach_points"] == "radial"
    assert "approach_points" not in grasp_sim.GraspSimConfig().as_json()
    ResultStore(tmp_path / "e2", "grasp-sim", grasp_sim.GraspSimConfig().as_json())
    with pytest.raises(ExperimentError, match="other settings"):
        ResultStore(tmp_path / "e2", "grasp-sim", grasp_sim.GraspSimConfig(approach_points="radial").as_json())


def test_how_the_hand_closes_is_part_of_the_trials_settings(tmp_path):
    """Rows closed with the fingers timed together, or another grip, are not mixed with rows
    closed at the defaults (every folder made before the options)."""
    from usn_drake.experiments import trials

    from conftest import DEFAULT_SCENARIO

    default = trials.TrialsConfig().as_json()
    assert "finger_timing" not in default and "grip_torque" not in default
    together = tmp_path / "together.yaml"
    assert "\ntrial:" not in DEFAULT_SCENARIO.read_text()
    together.write_text(DEFAULT_SCENARIO.read_text() + "\ntrial:\n  finger_timing: together\n")
    assert trials.TrialsConfig(scenario=str(together)).as_json()["finger_timing"] == "together"
    grip = tmp_path / "grip.yaml"
    grip.write_text(DEFAULT_SCENARIO.read_text().replace("barrett: !BarrettDriver {}",
                                                         "barrett: !BarrettDriver\n    grip_torque: 3.0"))
    assert trials.TrialsConfig(scenario=str(grip)).as_json()["grip_torque"] == [3.0]
    ResultStore(tmp_path / "e3", "trials", default)
    with pytest.raises(ExperimentError, match="other settings"):
        ResultStore(tmp_path / "e3", "trials", trials.TrialsConfig(scenario=str(together)).as_json())
