"""``bench trial``: the default trial with every stage timed, then the default object at five
yaws from two viewpoints for each method."""

from __future__ import annotations

import time
from pathlib import Path

from usn_drake.app.machine import machine_info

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
