"""Benchmarks (``usn-drake bench ...``): JSON results with the machine noted.

Timing targets live here, never in unit tests: these machines are shared and
noisy, so compare numbers from one run.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from usn_drake.app.machine import machine_info
from usn_drake.grasping.candidates import DEFAULT_CANDIDATES

_STATION_WORKER = r"""
import json, sys, time
t0 = time.perf_counter()
from pathlib import Path
import numpy as np
from usn_drake.station.scenario import load_scenario
from usn_drake.station.builder import build_station
t_import = time.perf_counter() - t0
t = time.perf_counter()
path = Path(sys.argv[1])
scenario = load_scenario(path)
station = build_station(scenario, path)
context = station.diagram.CreateDefaultContext()
for name, driver in scenario.model_drivers.items():
    port = station.diagram.GetInputPort(name + (".position" if type(driver).__name__ == "PandaDriver" else ".command"))
    port.FixValue(context, np.asarray(driver.initial_position) if hasattr(driver, "initial_position") else np.zeros(4))
t_build = time.perf_counter() - t
t = time.perf_counter()
cam = scenario.perception.camera
station.diagram.GetOutputPort(cam + ".depth_image").Eval(context)
t_render = time.perf_counter() - t
t = time.perf_counter()
n = station.diagram.GetOutputPort("object_cloud").Eval(context).size()
t_cloud = time.perf_counter() - t
print(json.dumps({"import": t_import, "build": t_build, "first_render": t_render, "object_cloud": t_cloud,
                  "points": n}))
"""


def bench_station(scenario: Path, repeats: int = 3) -> dict:
    """Fresh-process wall time of imports + station build + one render + the object cloud.

    The first repeat may also fill the object cache (convex decomposition); it is
    reported separately and the best of the rest is the headline number."""
    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", _STATION_WORKER, str(scenario)], capture_output=True,
                              text=True, check=False)
        wall = time.perf_counter() - t
        if proc.returncode != 0:
            raise RuntimeError(f"station benchmark failed:\n{proc.stderr[-2000:]}")
        stages = json.loads(proc.stdout.strip().splitlines()[-1])
        runs.append({"wall_s": round(wall, 3), **{k: round(v, 4) if isinstance(v, float) else v
                                                  for k, v in stages.items()}})
    best = min(runs[1:] or runs, key=lambda r: r["wall_s"])
    return {"benchmark": "station", "scenario": str(scenario), "target_s": 10.0,
            "best_wall_s": best["wall_s"], "meets_target": best["wall_s"] < 10.0,
            "runs": runs, "machine": machine_info()}


def bench_data(workers: int | None = None, examples_per_family: int = 24) -> dict:
    """Dataset generation throughput (examples/s) with every core, into a temporary folder."""
    import os
    import tempfile

    from usn_drake.data.dataset import DatasetSpec, build_dataset

    spec = DatasetSpec(procedural_per_family=4, procedural_holdout_per_family=0, use_ycb=True,
                       views_train=max(1, examples_per_family // 4), views_holdout_view=0, views_holdout_model=0,
                       shard_size=128)
    workers = workers or len(os.sched_getaffinity(0))
    with tempfile.TemporaryDirectory() as tmp:
        # Warm the caches (cleaned YCB meshes) so the number is the steady state.
        from usn_drake.data import catalog

        for name in spec.models("train"):
            catalog.load_object(name)
        t = time.perf_counter()
        manifest = build_dataset(Path(tmp) / "ds", spec, splits=("train",), workers=workers, progress=False)
        wall = time.perf_counter() - t
    n = manifest["splits"]["train"]["examples"]
    rate = n / wall
    return {"benchmark": "data", "examples": n, "workers": workers, "wall_s": round(wall, 3),
            "examples_per_s": round(rate, 1), "target_examples_per_s": 30.0, "meets_target": rate >= 30.0,
            "machine": machine_info()}


def bench_meshing(repeats: int = 5) -> dict:
    """Milliseconds to mesh one 40^3 probability grid (target grids of real objects, blurred
    like a network's output), with and without observed points."""
    import numpy as np
    from scipy import ndimage

    from usn_drake.data import catalog
    from usn_drake.data.dataset import DatasetSpec, make_example
    from usn_drake.geometry.meshing import grid_to_mesh

    spec = DatasetSpec()
    cases = []
    rng = np.random.default_rng(0)
    for name in ("006_mustard_bottle", "025_mug", "proc_bowl_0", "proc_superquadric_1", "proc_box_2"):
        ex = make_example(catalog.load_object(name), rng, spec)
        prob = ndimage.gaussian_filter(ex.targets.astype(np.float32), 1.0)
        cases.append((name, prob, ex.frame, ex.points_W))
    grid_to_mesh(cases[0][1], cases[0][2])  # warm-up
    per_case = {}
    for name, prob, frame, points in cases:
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            grid_to_mesh(prob, frame, observed_points_W=points)
            times.append(time.perf_counter() - t)
        per_case[name] = round(1000 * min(times), 2)
    worst = max(per_case.values())
    return {"benchmark": "meshing", "ms_per_grid": per_case, "worst_ms": worst, "target_ms": 50.0,
            "meets_target": worst < 50.0, "machine": machine_info()}


def bench_completion(samples: int = 20, repeats: int = 3, checkpoint: Path | None = None) -> dict:
    """The shipped USN: N samples plus N + 1 meshes for a real station cloud (target 1 s on 2 cores);
    the paper configuration's N-sample forward pass; training throughput of the shipped width."""
    import torch

    from usn_drake.completion.networks import PAPER_USN, USN, set_mc_dropout
    from usn_drake.completion.sampler import ShapeCompleter, completion_meshes
    from usn_drake.data import catalog
    from usn_drake.data.views import look_at, render_partial_view

    mesh = catalog.load_object("006_mustard_bottle").copy()
    mesh.apply_translation([0.55, 0.0, 0.0])
    X_WC = look_at([0.55, 0.65, 0.40], [0.55, 0.0, 0.08])
    view = render_partial_view(mesh, X_WC)
    completer = ShapeCompleter.from_checkpoint("usn", checkpoint)
    runs = []
    for i in range(repeats + 1):
        t = time.perf_counter()
        completion = completer.complete(view.points_W, X_WC[:3, :3], n_samples=samples, seed=i)
        completion_meshes(completion, view.points_W)
        total = time.perf_counter() - t
        if i:  # the first call warms up oneDNN kernels
            runs.append({"total_s": round(total, 3), **{k: round(v, 3) for k, v in completion.timings.items()}})
    best = min(r["total_s"] for r in runs)

    paper = set_mc_dropout(USN(PAPER_USN), True)
    x = torch.zeros(samples, 1, 40, 40, 40)
    with torch.no_grad():
        paper(x)
        t = time.perf_counter()
        paper(x)
        paper_forward = time.perf_counter() - t

    model = completer.model
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    xb = (torch.rand(32, 1, 40, 40, 40) > 0.9).float()
    times = []
    for _ in range(3):
        t = time.perf_counter()
        loss = torch.nn.functional.binary_cross_entropy(model(xb).clamp(1e-6, 1 - 1e-6), xb)
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t)
    return {"benchmark": "completion", "samples": samples, "meshes": samples + 1,
            "best_total_s": best, "target_s": 1.0, "meets_target": best <= 1.0, "runs": runs,
            "paper_config_forward_s": round(paper_forward, 3),
            "training_examples_per_s": round(32 / min(times), 1), "torch_threads": torch.get_num_threads(),
            "machine": machine_info()}


def bench_grasping(candidates: int = DEFAULT_CANDIDATES, samples: int = 20, checkpoint: Path | None = None,
                   reference_pairs: int = 300, repeats: int = 5) -> dict:
    """Closure and epsilon of ``candidates`` x ``samples`` (target 2 s on 2 cores): Algorithm 1
    on USN samples of the station's mustard-bottle view.

    Also measured in the same run: the volumes of the 20 kept grasps and of every
    pair (what ranking by volume costs), qhull on a random subset of the pairs
    (the reference for both errors, and the cost of the old all-qhull path), and
    Algorithm 1 end to end from the cloud (``algorithm1_end_to_end``, target 2 s: the median
    of ``repeats`` runs)."""
    import numpy as np

    from usn_drake.completion.sampler import ShapeCompleter
    from usn_drake.data import catalog
    from usn_drake.data.views import look_at, render_partial_view
    from usn_drake.grasping.closure import close_hand
    from usn_drake.grasping.planner import (
        DEFAULT_TOP,
        default_candidates,
        rank_candidates,
        score_closures,
        wrench_volumes,
    )
    from usn_drake.grasping.quality import grasp_quality
    from usn_drake.grasping.sdf import occupied_bounds, sdf_from_probability_grids

    mesh = catalog.load_object("006_mustard_bottle").copy()
    mesh.apply_translation([0.55, 0.0, 0.0])
    X_WC = look_at([0.55, 0.65, 0.40], [0.55, 0.0, 0.08])
    view = render_partial_view(mesh, X_WC)
    completer = ShapeCompleter.from_checkpoint("usn", checkpoint)
    completion = completer.complete(view.points_W, X_WC[:3, :3], samples)
    t = time.perf_counter()  # the first call in the process also loads the compiled transforms
    sdf = sdf_from_probability_grids(completion.samples, completion.frame, observed_points_W=view.points_W)
    t_sdf = time.perf_counter() - t
    t = time.perf_counter()
    sdf_from_probability_grids(completion.samples, completion.frame, observed_points_W=view.points_W)
    t_sdf_again = time.perf_counter() - t
    cands = default_candidates(occupied_bounds(sdf), candidates, min_height=0.03)
    t = time.perf_counter()  # the first call compiles (or loads from numba's cache)
    score_closures(close_hand(cands.X_WP[:2], cands.spread[:2], sdf), sdf, volume=False)
    t_first = time.perf_counter() - t
    t = time.perf_counter()
    closure = close_hand(cands.X_WP, cands.spread, sdf)
    t_close = time.perf_counter() - t
    t = time.perf_counter()
    scores = score_closures(closure, sdf, volume=False)
    t_eps = time.perf_counter() - t
    kept = np.zeros(len(cands), bool)
    kept[rank_candidates(scores, "epsilon")[:DEFAULT_TOP]] = True
    t = time.perf_counter()
    wrench_volumes(closure, sdf, kept)
    t_vol = time.perf_counter() - t
    t = time.perf_counter()  # what ranking by volume costs: every pair's whole hull
    all_volumes = wrench_volumes(closure, sdf, np.ones(len(cands), bool))
    t_vol_all = time.perf_counter() - t

    rng = np.random.default_rng(0)
    pick = rng.choice(len(cands) * samples, size=min(reference_pairs, len(cands) * samples), replace=False)
    errors, volume_errors, t = [], [], time.perf_counter()
    for c, s in zip(*np.unravel_index(pick, (len(cands), samples))):
        mask = closure.in_contact[c, s]
        ref = grasp_quality(closure.contact_points[c, s][mask], closure.contact_normals[c, s][mask],
                            sdf.stats[s].centroid, sdf.stats[s].max_radius)
        errors.append(abs(ref.epsilon - scores.epsilon[c, s]))
        volume_errors.append(abs(ref.volume - all_volumes[c, s]) / max(ref.volume, 1e-12))
    qhull_per_pair = (time.perf_counter() - t) / len(pick)
    end_to_end = _algorithm1_end_to_end(completer, view.points_W, X_WC, samples, candidates, repeats)
    pairs = len(cands) * samples
    total = t_close + t_eps
    return {"benchmark": "grasping", "candidates": len(cands), "samples": samples, "pairs": pairs,
            "signed_distance_s": round(t_sdf, 3), "signed_distance_again_s": round(t_sdf_again, 3),
            "first_call_s": round(t_first, 3),
            "closure_s": round(t_close, 3), "epsilon_s": round(t_eps, 3),
            "closure_and_quality_s": round(total, 3), "pairs_per_s": round(pairs / total, 1), "target_s": 2.0,
            "meets_target": total <= 2.0, "reached_fraction": float(closure.touched.mean()),
            f"volumes_of_top_{DEFAULT_TOP}_s": round(t_vol, 3), "volumes_of_all_pairs_s": round(t_vol_all, 2),
            "qhull_reference": {"pairs": len(pick), "epsilon_max_abs_error": float(max(errors)),
                                "volume_max_rel_error": float(max(volume_errors)),
                                "s_per_pair_one_core": round(qhull_per_pair, 5),
                                "all_pairs_on_2_cores_s": round(qhull_per_pair * pairs / 2, 2),
                                "epsilon_speedup": round(qhull_per_pair * pairs / 2 / t_eps, 1),
                                "volume_speedup": round(qhull_per_pair * pairs / 2 / t_vol_all, 1)},
            "algorithm1_end_to_end": end_to_end,
            "machine": machine_info()}


def _algorithm1_end_to_end(completer, points_W, X_WC, samples: int, candidates: int, repeats: int = 1) -> dict:
    """Algorithm 1 from the cloud ``repeats`` times, with the kernels and the network already
    loaded (what every grasp after the first costs in a process): completion, signed distances of
    the mean and the samples, closure on both, epsilon, volumes of the kept grasps. Target 2 s;
    the first call in a fresh process adds numba's start, about 0.3 s (``usn-drake
    grasp``). Reports the median run (its parts, and whether it meets the target) and every run's
    total: on a shared machine one run says little."""
    runs = sorted((_algorithm1_once(completer, points_W, X_WC, samples, candidates) for _ in range(repeats)),
                  key=lambda run: run["total_s"])
    median = runs[(len(runs) - 1) // 2]
    totals = [run["total_s"] for run in runs]
    return {**median, "runs": len(runs), "run_totals_s": totals,
            "runs_meeting_target": sum(t <= median["target_s"] for t in totals)}


def _algorithm1_once(completer, points_W, X_WC, samples: int, candidates: int) -> dict:
    from usn_drake.grasping.planner import DEFAULT_TOP, default_candidates, plan_grasps
    from usn_drake.grasping.robust import sdfs_from_samples
    from usn_drake.grasping.sdf import occupied_bounds

    t0 = time.perf_counter()
    completion = completer.complete(points_W, X_WC[:3, :3], samples, seed=1)
    t_completion = time.perf_counter() - t0
    t = time.perf_counter()
    mean_sdf, sample_sdf = sdfs_from_samples(completion.samples, completion.frame, points_W)
    t_sdf = time.perf_counter() - t
    cands = default_candidates(occupied_bounds(mean_sdf), candidates, min_height=0.03)
    plan = plan_grasps(mean_sdf, sample_sdf, cands, top=DEFAULT_TOP)
    total = time.perf_counter() - t0
    return {"total_s": round(total, 3), "target_s": 2.0, "meets_target": total <= 2.0,
            "completion_s": round(t_completion, 3), "signed_distance_s": round(t_sdf, 3),
            **{f"{k}_s": round(v, 3) for k, v in plan.timings.items()},
            "pairs_closed": plan.pairs_closed, "pairs_scored": plan.pairs_scored, "grasps": len(plan.grasps)}


TRIAL_YAWS = ("yaw_000", "yaw_072", "yaw_144", "yaw_216", "yaw_288")
TRIAL_VIEWS = ("left", "across")
TRIAL_TIMINGS = ("build", "perception", "completion", "grasp_evaluation", "motion_planning", "simulation",
                 "real_time_factor", "total")


def _trial_row(result: dict, label: dict) -> dict:
    t = result["timings"]
    return {**label, "status": result["status"], "reason": result["reason"], "stage": result["stage"],
            "chosen_rank": (result["chosen_grasp"] or {}).get("rank"), "rejected": result["rejected"]["count"],
            **{k: t.get(k) for k in TRIAL_TIMINGS}}


def bench_trial(scenario: Path, sweep: bool = True, methods: tuple[str, ...] = ("usn", "oracle"),
                out_dir: Path | None = None, progress: bool = True) -> dict:
    """The default trial with every stage timed (the paper's Table III columns: completion and
    grasp evaluation, plus planning and simulation with its real-time factor), then the default
    object at the five yaws from both viewpoints for each method, with the success count.

    Every run is a full ``run_scenario`` (its files go to ``out_dir`` or a temporary folder);
    the networks are loaded once per method."""
    import dataclasses
    import tempfile

    from tqdm import tqdm

    from usn_drake.app.trial import load_completer
    from usn_drake.app.trial_run import run_scenario
    from usn_drake.station.scenario import SCENARIO_DIR, load_scenario

    overlays = SCENARIO_DIR / "overlays"
    base = load_scenario(scenario)
    completers = {m: load_completer(dataclasses.replace(base, completion=dataclasses.replace(base.completion,
                                                                                             method=m)))
                  for m in methods}
    jobs = [("default", base.completion.method, [])]
    if sweep:
        jobs += [(f"{view}/{yaw}", m, [overlays / f"{view}.yaml", overlays / f"{yaw}.yaml"])
                 for m in methods for view in TRIAL_VIEWS for yaw in TRIAL_YAWS]
    rows = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="usn_drake_bench_trial_") as tmp:
        root = Path(out_dir) if out_dir else Path(tmp)
        for name, method, extra in tqdm(jobs, desc="trials", unit="trial", disable=not progress):
            s = load_scenario(scenario, *extra)
            s = dataclasses.replace(s, completion=dataclasses.replace(s.completion, method=method))
            completer = completers.get(method) or (load_completer(s) if method != "oracle" else None)
            run = run_scenario(s, Path(scenario), root / method / name.replace("/", "_"), completer=completer,
                               overlays=tuple(extra), changes=f"completion.method {method}")
            rows.append(_trial_row(run.result, {"trial": name, "method": method}))
    default = rows[0]
    summary = {}
    for m in methods:
        mine = [r for r in rows[1:] if r["method"] == m]
        if mine:
            summary[m] = {"trials": len(mine), "successes": sum(r["status"] == "success" for r in mine),
                          "failures_by_reason": {why: sum(r["reason"] == why for r in mine)
                                                 for why in sorted({r["reason"] for r in mine if r["reason"]})}}
    return {"benchmark": "trial", "scenario": str(scenario),
            "default_trial": default, "meets_target_60s": (default["total"] or 1e9) <= 60.0,
            "sweep": rows[1:], "success": summary, "wall_s": round(time.perf_counter() - t0, 1),
            "machine": machine_info()}


READY_TIMEOUT = 120.0   # s for the loopback robot to render its images and get on the bus


def _first_line(stream, timeout: float) -> str | None:
    """The first line of a child's stdout, or None if none comes within ``timeout`` seconds."""
    import selectors

    with selectors.DefaultSelector() as selector:
        selector.register(stream, selectors.EVENT_READ)
        if not selector.select(timeout):
            return None
    return stream.readline().strip()


def bench_hardware(scenario: Path, until: str | None = None, timeout: float = 180.0, faults=None) -> dict:
    """``run --hardware`` against the stand-in robot (``station.loopback_robot``) in a process of
    its own, over a UDP multicast bus on this machine: the real-time side of a hardware run, which
    simulation cannot show. The figure is the robot's view of the arm commands: their wall-clock
    gaps against the 50 ms after which Drake's Franka driver takes a command as expired.
    ``faults``: a ``station.loopback_robot.LoopbackFaults`` for the robot to play."""
    import random
    import tempfile

    from pydrake.lcm import DrakeLcm

    from usn_drake.app.trial_run import run_scenario
    from usn_drake.station.scenario import load_scenario

    url = f"udpm://239.241.129.92:{random.randint(20000, 29999)}?ttl=0"   # this machine only, a port of its own
    loaded = load_scenario(scenario)
    with tempfile.TemporaryDirectory(prefix="usn_drake_bench_hardware_") as tmp:
        report, errors = Path(tmp) / "robot.json", Path(tmp) / "robot.err"
        with open(errors, "w") as err, subprocess.Popen(
                [sys.executable, "-m", "usn_drake.cli", "loopback-robot", str(scenario), "--bus", url,
                 "--report", str(report), "--duration", str(timeout), "--quiet", *_fault_flags(faults)],
                stdout=subprocess.PIPE, stderr=err, text=True) as robot:
            try:
                ready = _first_line(robot.stdout, READY_TIMEOUT)
                if ready != "ready":
                    raise RuntimeError("the loopback robot did not start: " + (
                        f"no word in {READY_TIMEOUT:.0f} s" if ready is None else
                        f"it exited (status {robot.wait()})" if ready == "" else f"it said {ready!r}"))
                t = time.perf_counter()
                run = run_scenario(loaded, Path(scenario), Path(tmp) / "run", until=until, hardware=True,
                                   lcm=DrakeLcm(url))
                wall = time.perf_counter() - t
                if robot.poll() is not None:   # the interface would have gone on with its last status
                    raise RuntimeError(f"the loopback robot stopped during the run (exit {robot.returncode})")
            except BaseException as exc:
                robot.kill()
                robot.wait()
                output = errors.read_text().strip()
                if output:
                    exc.add_note(f"the loopback robot's output:\n{output[-2000:]}")
                raise
            finally:
                if robot.poll() is None:
                    robot.send_signal(signal.SIGINT)
                    try:
                        robot.wait(30)
                    except subprocess.TimeoutExpired:
                        robot.kill()
                        robot.wait()
        if not report.exists():
            raise RuntimeError(f"the loopback robot wrote no report:\n{errors.read_text()[-2000:]}")
        commands = json.loads(report.read_text())
    arm = commands["arm"]
    timings = {k: round(v, 3) for k, v in run.timings.items()}
    return {"benchmark": "hardware", "scenario": str(scenario), "bus": url, "until": until or "whole trial",
            "status": run.result["status"] if run.result else "perception only", "run_wall_s": round(wall, 2),
            "perception_points": run.summary["perception"]["point_count"],
            "timings": timings, "arm_commands": arm, "hand_commands": commands["hand_commands"],
            "last_arm_position": commands["last_arm_position"], "last_hand_command": commands["last_hand_command"],
            "max_arm_step_rad": commands["max_arm_step_rad"], "status_sent": commands["status_sent"],
            "status_dropped": commands["status_dropped"], "faults": commands["faults"],
            "target": f"no gap between arm commands over {arm['expiry_s']} s",
            "meets_target": arm["gaps_over_expiry"] == 0, "machine": machine_info()}


def _fault_flags(faults) -> list[str]:
    """``loopback-robot``'s flags for ``faults`` (None: none)."""
    if faults is None:
        return []
    flags = ["--drop-status", str(faults.drop_status), "--status-delay", str(faults.status_delay)]
    for flag, value in (("--silent-after", faults.silent_after), ("--nan-after", faults.nan_after)):
        if value is not None:
            flags += [flag, str(value)]
    return flags


def bench_hardware_trials(scenario: Path, trials: int = 1, progress=None) -> dict:
    """``bench_hardware`` ``trials`` times: every trial's gaps, how many met the target, and the
    99th percentile and the longest gap over all of them."""
    runs = []
    for i in range(trials):
        runs.append(bench_hardware(scenario))
        arm = runs[-1]["arm_commands"]
        if progress:
            progress(f"hardware trial {i + 1}/{trials}: {runs[-1]['status']}, {arm['commands']} arm commands, "
                     f"{arm['gaps_over_expiry']} gaps over {arm['expiry_s']} s, longest {arm['max_gap_s']} s")
    if trials == 1:
        return runs[0]
    arms = [r["arm_commands"] for r in runs]
    return {"benchmark": "hardware", "scenario": str(scenario), "trials": trials,
            "target": runs[0]["target"],
            "trials_meeting_target": sum(r["meets_target"] for r in runs),
            "gaps_over_expiry_per_trial": [a["gaps_over_expiry"] for a in arms],
            "p99_gap_s_per_trial": [a.get("p99_gap_s") for a in arms],
            "max_gap_s_per_trial": [a["max_gap_s"] for a in arms],
            "max_gap_s": max(a["max_gap_s"] for a in arms if a["max_gap_s"] is not None),
            "statuses": [r["status"] for r in runs], "runs": runs, "machine": machine_info()}


BENCHMARKS = ("station", "data", "meshing", "completion", "grasping", "trial", "fidelity", "hardware")


def versions() -> dict:
    """Versions of the packages the figures depend on, and the source commit."""
    from importlib import metadata

    out = {}
    for package in ("usn_drake", "drake", "torch", "numpy", "scipy", "numba", "trimesh", "ray"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = None
    try:
        repo = Path(__file__).resolve().parents[2]
        out["git_commit"] = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True,
                                           text=True, check=True).stdout.strip()
        out["git_dirty"] = bool(subprocess.run(["git", "-C", str(repo), "status", "--porcelain"],
                                               capture_output=True, text=True, check=True).stdout.strip())
    except (OSError, subprocess.CalledProcessError):
        out["git_commit"] = None
    return out


def bench_all(scenario: Path, repeats: int = 5, sweep: bool = True, fidelity_objects: tuple[str, ...] | None = None,
              fidelity_poses: int | None = None, workers: int = 1, progress=None) -> dict:
    """Every benchmark in turn (``usn-drake bench`` with no name), into one JSON: the machine, the
    versions, each benchmark's figures and wall time. One that fails is recorded with its error and
    the others still run."""
    say = progress or (lambda message: None)
    runs = {
        "station": lambda: bench_station(scenario, repeats=repeats),
        "data": bench_data,
        "meshing": lambda: bench_meshing(repeats=repeats),
        "completion": lambda: bench_completion(repeats=repeats),
        "grasping": lambda: bench_grasping(repeats=repeats),
        "trial": lambda: bench_trial(scenario, sweep=sweep, progress=progress is not None),
        "hardware": lambda: bench_hardware(scenario),
    }

    def fidelity():
        from usn_drake.app.fidelity import DEFAULT_OBJECTS, DEFAULT_POSES, bench_fidelity

        return bench_fidelity(fidelity_objects or DEFAULT_OBJECTS, poses=fidelity_poses or DEFAULT_POSES,
                              workers=workers, progress=progress)

    runs["fidelity"] = fidelity
    results, walls, t0 = {}, {}, time.perf_counter()
    for name in BENCHMARKS:
        say(f"bench {name} ...")
        t = time.perf_counter()
        try:
            results[name] = runs[name]()
        except Exception as exc:   # recorded; the other benchmarks still run
            results[name] = {"benchmark": name, "error": f"{type(exc).__name__}: {exc}"}
        walls[name] = round(time.perf_counter() - t, 1)
        say(f"bench {name}: {walls[name]} s")
    return {"benchmark": "all", "benchmarks": list(BENCHMARKS), "results": results, "wall_s": walls,
            "total_wall_s": round(time.perf_counter() - t0, 1), "versions": versions(), "machine": machine_info()}
