"""Does a grasp score predict the trial? ``usn-drake bench fidelity --against trials``.

For each object: the oracle's plan (the true mesh, the station's scene with the rollout
overlay's candidates and closing: ``scenarios/overlays/rollout.yaml``) offers its
best table-cleared grasps; each of the first ``grasps`` of them is then

* scored: Algorithm 1's epsilon, and the Drake rollout score on the true object
  along the grasp's planned motion (``planning.grasp_rollout``, as ``grasping.metric:
  rollout`` scores it);
* graded: executed in a whole trial of its own (``run_scenario`` with that one
  grasp offered: reach, close, lift, return, rotate on the full robot), success
  or failure as the trial's monitor says.

Only grasps the arm can execute are graded: the plan's best ``OFFERED`` are
looked through in order, each checked by the motion planner first (IK, as the
trial would), until ``grasps`` of them are graded.

The bench reports how well each score ranks the graded grasps (AUROC: the chance
that a held grasp scores above a dropped one, ties counted half), per object and
over all, and how often "the rollout held" agrees with the trial.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np

from usn_drake.data import catalog

DEFAULT_GRADED_OBJECTS = tuple(o for o in catalog.YCB_HOLDOUT)[:10]
DEFAULT_GRADED_GRASPS = 20
OFFERED = 60    # the plan's best table-cleared grasps looked through for executable ones


def auroc(scores, positives) -> float:
    """P(a positive scores above a negative) + 0.5 P(equal); NaN without both kinds."""
    from usn_drake.geometry.shape_metrics import variance_error_auroc  # the Mann-Whitney AUROC

    return float(variance_error_auroc(np.asarray(scores, float), np.asarray(positives, bool)))


def _scenario(name: str, folder: Path):
    """The default scene with the rollout overlay's candidates and closing (the top-down family,
    the fingers timed to touch together), planned on ``name``'s true mesh."""
    from usn_drake.station.scenario import SCENARIO_DIR, load_scenario

    overlay = folder / f"{name}.yaml"
    overlay.write_text(f"object:\n  name: {name}\ncompletion:\n  method: oracle\ngrasping:\n  top: {OFFERED}\n")
    base = Path(SCENARIO_DIR) / "default.yaml"
    overlays = (Path(SCENARIO_DIR) / "overlays" / "rollout.yaml", overlay)
    return load_scenario(base, *overlays), base, overlays


def grade_object(name: str, grasps: int = DEFAULT_GRADED_GRASPS, progress=None) -> dict:
    """Rows (one per offered grasp) for ``name`` at the default scene, with both scores and the trial."""
    from usn_drake.app.grasp_files import read_grasps
    from usn_drake.app.trial_run import run_scenario
    from usn_drake.planning.grasp_motion import GraspMotionPlanner, MotionPlanningError
    from usn_drake.planning.grasp_rollout import GraspRollouts, RolloutObject
    from usn_drake.planning.robot_plant import RobotPlantFactory
    from usn_drake.planning.rollout_ranking import RolloutScene
    from usn_drake.station.builder import build_station
    from usn_drake.station.scenario import PandaDriver

    t0 = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory(prefix="usn_drake_grade_") as tmp:
        folder = Path(tmp)
        scenario, base, overlays = _scenario(name, folder)
        planned = run_scenario(scenario, base, folder / "plan", until="planning", overlays=overlays)
        offered = read_grasps(planned.out_dir / "grasps.json")
        station = build_station(scenario, base)
        scene = RolloutScene.from_scenario(scenario, station.table_z)
        judge = GraspRollouts(RolloutObject(station.object_model.sdf_path, station.X_WO.GetAsMatrix4()),
                              scene.table_z, scene.plant_config, scene.driver, scene.trial)
        robot = RobotPlantFactory(scenario)(station.object_mesh_in_world())
        q0 = np.asarray(next(d for d in scenario.model_drivers.values() if isinstance(d, PandaDriver)).initial_position)
        planner = GraspMotionPlanner(robot, scenario.trial, q0, seed=scenario.random_seed)
        for g in offered:
            if len(rows) >= grasps:
                break
            try:   # as the trial's motion planner would: the same robot, obstacle, start and seed
                motion = planner.plan(g.X_WP, g.spread, g.joints)
            except MotionPlanningError:
                continue
            rollout = judge.run(g.X_WP, g.spread, planner.palm_path(motion), g.joints)
            trial = run_scenario(scenario, base, folder / f"grasp_{g.rank}", overlays=overlays, fixed_grasps=(g,))
            r = trial.result
            row = {"object": name, "rank": g.rank, "mean_epsilon": g.mean_epsilon, "rollout_score": rollout.score,
                   "rollout_held": rollout.held, "rollout_failed_stage": rollout.failed_stage,
                   "rollout_max_shift_m": round(rollout.max_shift, 4), "rollout_pushed_m": round(rollout.pushed, 4),
                   "rollout_wall_s": round(rollout.wall_time, 2), "trial_status": r["status"],
                   "trial_reason": r["reason"], "graded": r["reason"] != "plan_failed"}
            rows.append(row)
            if progress:
                progress(f"{name} #{g.rank}: rollout {'held' if rollout.held else 'dropped'}, "
                         f"trial {r['status']}" + (f" ({r['reason']})" if r["reason"] else ""))
    return {"object": name, "rows": rows, "wall_s": time.perf_counter() - t0}


def _graded_summary(rows: list[dict]) -> dict:
    graded = [r for r in rows if r["graded"]]
    success = np.array([r["trial_status"] == "success" for r in graded], bool)
    rollout = np.array([r["rollout_score"] for r in graded], float)
    epsilon = np.array([r["mean_epsilon"] for r in graded], float)
    held = np.array([r["rollout_held"] for r in graded], bool)
    out = {"graded": len(graded), "offered": len(rows), "trial_successes": int(success.sum()),
           "auroc_rollout": auroc(rollout, success), "auroc_epsilon": auroc(epsilon, success)}
    if len(graded):
        out.update({"rollout_held_agrees_with_trial": float(np.mean(held == success)),
                    "trial_success_when_rollout_held": float(success[held].mean()) if held.any() else None,
                    "trial_success_when_rollout_dropped": float(success[~held].mean()) if (~held).any() else None})
    return out


def bench_against_trials(objects: tuple[str, ...] = DEFAULT_GRADED_OBJECTS, grasps: int = DEFAULT_GRADED_GRASPS,
                         workers: int = 1, progress=None, rows_file: Path | None = None) -> dict:
    """The JSON of ``bench fidelity --against trials``: every row, per-object and overall AUROC of
    the rollout score and of epsilon against the trials. ``rows_file``: each object's rows are
    appended there as they finish (JSON lines), so a long run shows its progress."""
    from usn_drake.app.machine import machine_info

    t0 = time.perf_counter()
    results = []

    def keep(result: dict) -> None:
        results.append(result)
        if rows_file is not None:
            with open(rows_file, "a") as f:
                for row in result["rows"]:
                    f.write(json.dumps(row) + "\n")
        if progress:
            progress(f"{result['object']}: {len(result['rows'])} grasps graded in {result['wall_s']:.0f} s "
                     f"({time.perf_counter() - t0:.0f} s so far)")

    if workers > 1 and len(objects) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        from usn_drake.data.object_model import ObjectModelOptions, build_object_model
        from usn_drake.data.ycb_masses import published_mass

        for name in objects:   # CoACD once, before the workers could race to write the cache
            build_object_model(name, catalog.load_object(name), ObjectModelOptions(mass=published_mass(name)))
        with ProcessPoolExecutor(min(workers, len(objects)), mp_context=multiprocessing.get_context("spawn")) as pool:
            for future in as_completed([pool.submit(grade_object, name, grasps) for name in objects]):
                keep(future.result())
    else:
        for name in objects:
            keep(grade_object(name, grasps, progress))
    results.sort(key=lambda r: objects.index(r["object"]))
    rows = [row for r in results for row in r["rows"]]
    return {"benchmark": "fidelity", "against": "trials", "objects": list(objects), "grasps_per_object": grasps,
            "workers": workers,
            "setup": "oracle plan at the default scene (yaw as the scenario, camera_left); each offered grasp "
                     "scored by epsilon and by one Drake rollout on the true object, then executed in a whole "
                     "trial of its own (run --grasps); AUROC = P(a trial success scores above a failure)",
            "overall": _graded_summary(rows),
            "per_object": {r["object"]: _graded_summary(r["rows"]) for r in results},
            "rows": rows, "timings": {"total_s": round(time.perf_counter() - t0, 1)},
            "machine": machine_info()}
