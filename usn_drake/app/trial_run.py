"""One scenario run: the camera looks, the network completes, Algorithm 1 ranks, the arm tries.

``run_scenario`` builds the trial diagram (``app.trial``), simulates it to the
picture, lets the completion, grasp-selection and motion-planning events run,
plays the motion, and writes what happened:

- ``result.json``: the outcome (success, or the stage and reason of the
  failure), the chosen grasp, the grasps rejected before execution and why,
  stage times, and the timings of the paper's Table III;
- ``summary.json`` (object, camera, cloud, files, machine, timings),
  ``object_cloud.npz`` / ``.ply``, ``perception.png``, ``grasps.json``,
  ``mean.obj``, ``trial.png`` (the object in the palm through the stages);
- with ``html``, the whole trial as a self-contained Meshcat page.

``until="perception"`` stops after the picture (and holds the robot still for
``simulation_duration``), as the first version of the product did.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from usn_drake.app.machine import machine_info
from usn_drake.app.plots import save_perception_figure
from usn_drake.errors import PerceptionError
from usn_drake.fileio import (
    OutputError,
    ResultFolder,
    check_output_file,
    check_output_folder,
    write_atomically,
    write_json,
    write_with,
)
from usn_drake.geometry.cloud_io import ply_with_frame
from usn_drake.station.scenario import Scenario, object_display_name

STAGES = ("perception", "completion", "grasp_selection", "motion_planning", "execution")
PLAN_WAIT = 1.0          # s of simulated time allowed for the three planning events to run


@dataclass
class RunResult:
    out_dir: Path
    object_cloud_W: np.ndarray
    summary: dict
    timings: dict[str, float] = field(default_factory=dict)
    result: dict | None = None


def _cloud_files(out_dir: Path, points_W: np.ndarray, X_WC: np.ndarray) -> dict[str, str]:
    """The cloud as .npz (points in the world, plus the camera pose) and as .ply."""
    npz = out_dir / "object_cloud.npz"
    write_with(npz, lambda f: np.savez_compressed(f, points=points_W.astype(np.float64), X_WC=X_WC, frame="world"))
    ply = out_dir / "object_cloud.ply"
    write_atomically(ply, ply_with_frame(trimesh.PointCloud(points_W).export(file_type="ply"), "world", X_WC))
    return {"npz": npz.name, "ply": ply.name}


def _perception_images(diagram, context, scenario: Scenario):
    p = scenario.perception
    depth = np.squeeze(diagram.GetOutputPort(f"{p.camera}.depth_image").Eval(context).data).copy()
    color = None
    if scenario.cameras[p.camera].rgb:
        color = diagram.GetOutputPort(f"{p.camera}.color_image").Eval(context).data.copy()
    return color, depth


def _check_points(points_W: np.ndarray, scenario: Scenario) -> None:
    p = scenario.perception
    if len(points_W) < p.min_points:
        raise PerceptionError(
            f"camera {p.camera!r} sees only {len(points_W)} object points (perception.min_points = "
            f"{p.min_points}); check where the object is (object.x, object.y: on the table, in front of the camera), "
            "the camera pose and perception.workspace_min/max")


def run_scenario(scenario: Scenario, scenario_path: Path | None, out_dir: Path, until: str | None = None,
                 html: Path | None = None, meshcat=None, progress=None, completer=None,
                 hardware: bool = False, lcm=None, overlays: tuple[Path, ...] = (), changes: str = "",
                 arm_source=None, hand_source=None, first_message_timeout: float | None = None,
                 fixed_grasps: tuple | None = None) -> RunResult:
    """Run ``scenario`` up to the stage ``until`` (default: the whole trial).

    The result folder keeps the scenario as run, every overlay applied (``scenario.yaml``: give it
    to ``usn-drake run`` to run the same trial again), and ``summary.json`` names the files it
    came from (``scenario_files``: ``scenario_path``, then ``overlays``) and ``changes`` made to it
    in code after loading them (``scenario_changes``, e.g. an experiment's own object and method).

    With ``hardware`` the same trial diagram drives the real robot through the LCM hardware
    interface, in real time; nothing there knows the object's true pose, so the outcome is
    left to the operator (``status`` "executed"). ``first_message_timeout``: how long (wall
    clock) each of its subscribers waits for a first message (default 10 s).

    ``arm_source`` / ``hand_source``: another controller in place of the plan players
    (``trial.build_trial``); ``summary.json`` names the classes used (``command_sources``).
    ``fixed_grasps``: offered to the motion planner in place of the ranking (``run --grasps``)."""
    from pydrake.geometry import Meshcat, Rgba
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

    say = progress or (lambda message: None)
    if first_message_timeout is not None and not hardware:
        raise ValueError("first_message_timeout applies to the hardware interface only (hardware=True)")
    out_dir = check_output_folder(out_dir, "run")
    if html is not None:
        html = Path(html)
        if _inside(html, out_dir) is None:   # elsewhere: never into another result folder, never over a folder
            check_output_file(html, ".html", "--html")
        elif html.exists() and html.is_dir():
            raise OutputError(f"--html {html}: is a folder, not a file")
        elif html.suffix.lower() != ".html":
            raise OutputError(f"--html {html}: must end in .html")
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    if html is not None and meshcat is None:
        meshcat = Meshcat()
    t = time.perf_counter()
    full = until != "perception"
    if full:
        from usn_drake.app.trial import build_trial

        say("building the trial diagram (station, completion, grasp selection, motion planning, monitor)")
        trial = build_trial(scenario, scenario_path, meshcat=meshcat, completer=completer, hardware=hardware,
                            lcm=lcm, arm_source=arm_source, hand_source=hand_source,
                            first_message_timeout=first_message_timeout, fixed_grasps=fixed_grasps)
        diagram, station = trial.diagram, trial.station
    else:
        from usn_drake.app.trial import build_hold_still
        from usn_drake.station.hardware import make_station

        trial, station = None, make_station(scenario, scenario_path, meshcat=meshcat, hardware=hardware,
                                            **({"lcm": lcm, "first_message_timeout": first_message_timeout}
                                               if hardware else {}))
        hold = build_hold_still(station, scenario, arm_source, hand_source)
        diagram, command_sources = hold.diagram, hold.command_sources
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    timings["build"] = time.perf_counter() - t
    if hardware or (meshcat is not None and html is None):
        simulator.set_target_realtime_rate(1.0)  # the real robot, or live viewing: wall-clock speed
        # Pace from now: Initialize may have waited seconds for the first LCM messages, and Drake
        # would otherwise catch up on that time by racing through the settle and the hold.
        simulator.ResetStatistics()
    if meshcat is not None and html is not None:
        meshcat.StartRecording(set_visualizations_while_recording=True)

    say("taking the picture")
    t = time.perf_counter()
    p = scenario.perception
    simulator.AdvanceTo(p.settle_time)
    cloud = diagram.GetOutputPort("object_cloud").Eval(context)
    points_W = np.asarray(cloud.xyzs().T, dtype=float)
    color, depth = _perception_images(station.diagram, station.diagram.GetMyContextFromRoot(context), scenario)
    timings["perception"] = time.perf_counter() - t
    X_WO_picture = _object_pose(station, context)
    _check_points(points_W, scenario)
    if meshcat is not None:
        meshcat.SetObject("perception/object_cloud", cloud, point_size=0.004, rgba=Rgba(0.1, 0.8, 0.2, 1.0))

    result = None
    if full:
        result = _run_trial(trial, simulator, scenario, timings, meshcat, points_W, say,
                            execute=until != "planning")
    elif scenario.simulation_duration > simulator.get_context().get_time():
        # No trial: the robot holds still until the scenario's simulation_duration (a live viewer
        # or the recording shows the scene), timed as such.
        t = time.perf_counter()
        simulator.AdvanceTo(scenario.simulation_duration)
        timings["held_still_to_simulation_duration"] = time.perf_counter() - t

    say("writing results")
    # Everything goes to a sibling folder that replaces out_dir at the end: a killed run leaves
    # the old result whole, or nothing new.
    with ResultFolder(out_dir, command="run") as work:
        X_WC = station.X_WC[p.camera].GetAsMatrix4()
        files = _cloud_files(work, points_W, X_WC)
        write_atomically(work / "scenario.yaml", _scenario_as_run(scenario, scenario_path, overlays, changes))
        files["scenario"] = "scenario.yaml"
        t = time.perf_counter()
        object_name = _object_name(station, scenario)
        save_perception_figure(work / "perception.png", color, depth, points_W, f"{object_name} seen by {p.camera}")
        files["figure"] = "perception.png"
        if full:
            files.update(_trial_files(work, trial, context, scenario, result, executed=until != "planning"))
        if X_WO_picture is not None:   # simulation: the truth, for `quality --mesh`
            files["true_mesh"] = _write_true_mesh(work / "true_mesh.obj", station, X_WO_picture)
        timings["figures"] = time.perf_counter() - t
        if meshcat is not None and html is not None:
            meshcat.StopRecording()
            meshcat.PublishRecording()
            inside = _inside(html, out_dir)
            write_atomically(work / inside if inside else html, meshcat.StaticHtml())
            files["html"] = str(html)
        timings["total"] = time.perf_counter() - t_start
        summary = {
            "scenario": str(scenario_path) if scenario_path else None,
            "scenario_files": [str(f) for f in ([scenario_path] if scenario_path else []) + list(overlays)],
            **({"scenario_changes": changes} if changes else {}),
            "stages_run": ["perception"] if not full else list(STAGES[:-1]) if until == "planning" else list(STAGES),
            "hardware": hardware,
            "command_sources": trial.command_sources if trial is not None else command_sources,
            "object": {**_object_summary(station, scenario, context),
                       **({"X_WO_at_picture": X_WO_picture.tolist()} if X_WO_picture is not None else {})},
            "perception": {
                "camera": p.camera,
                "X_WC": X_WC.tolist(),
                "point_count": int(len(points_W)),
                "cloud_bounds_world": [points_W.min(0).tolist(), points_W.max(0).tolist()],
            },
            "files": files,
            "sim_time": simulator.get_context().get_time(),
            "random_seed": scenario.random_seed,
            "machine": machine_info(),
            "timings": {k: round(v, 4) for k, v in timings.items()},
        }
        if result is not None:
            result["timings"] = summary["timings"]
            result["machine"] = summary["machine"]
            write_json(work / "result.json", result)
            summary["outcome"] = {k: result[k] for k in ("status", "reason", "stage")}
        write_json(work / "summary.json", summary)
    return RunResult(out_dir=out_dir, object_cloud_W=points_W, summary=summary, timings=timings, result=result)


def _object_pose(station, context) -> np.ndarray | None:
    """The object's pose in the world now (4 x 4); None on hardware, which has no ground truth."""
    if not station.simulated:
        return None
    plant = station.plant
    return plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context), plant.GetBodyByName("object")).GetAsMatrix4()


def _write_true_mesh(path: Path, station, X_WO: np.ndarray) -> str:
    """The object's own mesh at ``X_WO``, where it stood for the picture (world frame, metres): what
    the completion is judged against, and what ``usn-drake quality --mesh`` scores the grasps on."""
    mesh = trimesh.load(station.object_model.visual_path, force="mesh", process=False)
    mesh.apply_transform(X_WO)
    write_atomically(path, mesh.export(file_type="obj"))
    return path.name


def _scenario_as_run(scenario: Scenario, scenario_path: Path | None, overlays: tuple[Path, ...],
                     changes: str = "") -> str:
    """The scenario with every overlay applied, as YAML that ``load_scenario`` reads back to the same
    scenario (paths are absolute, as loading made them)."""
    from pydrake.common.yaml import yaml_dump_typed

    sources = [str(f) for f in ([scenario_path] if scenario_path else []) + list(overlays)]
    header = "# The scenario as run" + (f", from {' + '.join(sources)}" if sources else "") + \
        (f", then {changes}" if changes else "") + ": `usn-drake run` this file to run the same trial again.\n"
    return header + yaml_dump_typed(scenario)


def _inside(path: Path, folder: Path) -> Path | None:
    """``path`` relative to ``folder`` when it lies inside it (then it is written with the folder)."""
    try:
        return Path(path).resolve().relative_to(Path(folder).resolve())
    except ValueError:
        return None


def _object_name(station, scenario: Scenario) -> str:
    return station.object_model.name if station.simulated else object_display_name(scenario)


def _object_summary(station, scenario: Scenario, context) -> dict:
    """What the run knows of the object: everything in simulation, only the name on hardware."""
    if not station.simulated:
        return {"source": scenario.object.source, "name": _object_name(station, scenario)}
    plant = station.plant
    X_WO_final = plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context),
                                           plant.GetBodyByName("object")).GetAsMatrix4()
    m = station.object_model
    from usn_drake.station.builder import mass_source

    return {"source": scenario.object.source, "name": m.name, "mass": m.mass,
            "mass_source": mass_source(scenario, m.name),
            "collision_pieces": len(m.collision_paths), "X_WO_initial": station.X_WO.GetAsMatrix4().tolist(),
            "X_WO_final": X_WO_final.tolist(), "bounds_object_frame": m.bounds.tolist()}


def play_in_real_time(simulator, end: float) -> None:
    """Advance to ``end``, paced from now if the simulator runs at a target real-time rate.

    Drake paces against the wall clock since the last ``ResetStatistics``. In simulation the
    completion, grasp ranking and motion planning events block it for seconds (on hardware,
    reading and drawing the results still takes a moment); without a reset the simulator
    would then race to catch up, and the robot would be sent the motion faster than planned."""
    if simulator.get_target_realtime_rate() > 0:
        simulator.ResetStatistics()
    simulator.AdvanceTo(end)


def _run_trial(trial, simulator, scenario: Scenario, timings: dict, meshcat, points_W: np.ndarray, say,
               execute: bool = True) -> dict:
    """Let the planning events run, then play the motion (unless not ``execute``); returns
    result.json's contents."""
    from usn_drake.systems.outcome_monitor import MONITOR_PERIOD

    context = simulator.get_mutable_context()
    diagram = trial.diagram
    say(f"completing the shape ({scenario.completion.method}), ranking grasps, planning the motion")
    t = time.perf_counter()
    background = trial.worker is not None
    # on hardware the diagram runs in real time: its clock is the wall clock
    deadline = context.get_time() + (scenario.trial.plan_timeout if background else PLAN_WAIT)
    plan = None
    try:
        while plan is None and context.get_time() < deadline:
            simulator.AdvanceTo(context.get_time() + 0.01)
            plan = diagram.GetOutputPort("plan").Eval(context)
    finally:
        if background:     # the worker's part is done (or failed): its process goes
            trial.worker.close()
    wall_planning = time.perf_counter() - t
    estimate, selection = _planning_results(trial, context)
    if plan is None and background:   # the watchdog: the arm was held all along; nothing moves now
        return _late_plan_result(trial, scenario, estimate, selection, wall_planning)
    if plan is None:
        raise RuntimeError("the planning events did not produce a plan (see the log above)")
    timings["completion"] = estimate.timings["completion"]
    timings["grasp_evaluation"] = selection.timings["grasp_evaluation"]
    timings["motion_planning"] = plan.timings["motion_planning"]
    if "rollouts" in plan.timings:   # grasping.metric rollout: part of the motion planning's time
        timings["rollouts"] = plan.timings["rollouts"]
    # On hardware the drawing waits until after the motion: meanwhile no command would go out,
    # and the driver takes a command older than ~50 ms as expired.
    draw_after = background
    if meshcat is not None and not draw_after:
        _draw_planning(meshcat, points_W, estimate, selection, plan)
    sim_seconds = 0.0
    simulation_error = None
    if plan.ok and execute:
        say(f"executing grasp #{plan.chosen_rank} ({plan.motion.duration:.1f} s of motion)")
        t = time.perf_counter()
        end = plan.start_time + plan.motion.duration + 2 * MONITOR_PERIOD
        sim_seconds = end - context.get_time()
        try:
            play_in_real_time(simulator, end)
        except (RuntimeError, SystemExit) as exc:
            # The physics went non-finite (seen once, the hammer in E3); pydrake raises a C++
            # failure inside a Python system as SystemExit. A failed trial, not a dead run.
            simulation_error = str(exc)
        timings["simulation"] = time.perf_counter() - t
        timings["real_time_factor"] = sim_seconds / max(timings["simulation"], 1e-9)
    if meshcat is not None and draw_after:
        _draw_planning(meshcat, points_W, estimate, selection, plan)
    from usn_drake.systems.outcome_monitor import TrialOutcome

    if trial.monitor is not None:
        outcome = diagram.GetOutputPort("outcome").Eval(context)
    else:   # hardware: nobody here sees the object; the operator judges
        outcome = TrialOutcome("executed", None, None, 0.0, 0.0, 0.0, None) if plan.ok else \
            TrialOutcome("failure", "plan_failed", "planning", 0.0, 0.0, 0.0, None)
    if not execute and plan.ok:
        outcome = TrialOutcome("planned", None, None, 0.0, 0.0, 0.0, None)
    if simulation_error is not None:
        t_plan = context.get_time() - plan.start_time
        stage = next((st.name for st in plan.motion.stages if st.start <= t_plan < st.end), None)
        outcome = TrialOutcome("failure", "simulation_failed", stage, 0.0, 0.0, 0.0, None)
    # The ranking is Algorithm 1's over every grasp that reached the mean shape. What the user
    # needs is why the better-ranked grasps were not executed; the table check's verdicts on
    # the rest of the ranking are only counted.
    # With no grasp executed, the refusals above the last one offered: the ranking is exact that far
    # (``planner.plan_grasps`` orders the rest by upper bounds of epsilon).
    everything = sorted(((int(r), why) for r, why in plan.rejected), key=lambda x: x[0])
    cut = plan.chosen_rank if plan.chosen_rank is not None else \
        (selection.grasps[-1].rank + 1 if selection.grasps else 0)
    rejected = [{"rank": r, "reason": why} for r, why in everything if r < cut]
    return {
        "status": outcome.status, "reason": outcome.reason, "stage": outcome.stage,
        "success": outcome.status == "success",
        "method": scenario.completion.method, "samples": estimate.num_samples,
        "object": _object_name(trial.station, scenario),
        "monitor": outcome.as_dict(),
        "chosen_grasp": None if plan.grasp is None else {
            "rank": plan.chosen_rank, **{k: v for k, v in plan.grasp.to_json().items()
                                         if k in ("X_WP", "X_WP_start", "spread", "joints", "mean_epsilon",
                                                  "mean_volume", "epsilon", "volume", "rollout",
                                                  "mean_rollout")}},
        "candidates": selection.candidates, "grasps_ranked": selection.reached,
        "grasps_offered_to_the_motion_planner": len(selection.grasps),
        "grasps_tried_by_the_motion_planner": _grasps_tried(selection.grasps, plan.chosen_rank),
        "rejected": {"count": len(rejected), "by_reason": dict(Counter(r["reason"] for r in rejected)),
                     "grasps": rejected,
                     "note": "grasps ranked above the chosen one (executed, or only planned with --until "
                             "planning; with none chosen, above the last one offered), and why each was passed over"},
        "table_check_rejections_in_whole_ranking": sum(why.endswith("below_table") for _, why in everything),
        "grasps_given": int(selection.timings.get("given_grasps", 0)),   # run --grasps: offered, not ranked
        "plan_failure": plan.failure,
        "simulation_error": simulation_error,
        "stages": [] if plan.motion is None else [
            {"name": st.name, "start": round(plan.start_time + st.start, 4), "end": round(plan.start_time + st.end, 4)}
            for st in plan.motion.stages],
        "ik_solves": plan.timings.get("ik_solves"),
        "rollouts_run": plan.timings.get("rollouts_run"),   # grasping.metric rollout: Drake rollouts the plan ran
        "planning_wall_s": round(wall_planning, 4),
        "simulated_motion_s": round(sim_seconds, 4),
    }


def _late_plan_result(trial, scenario: Scenario, estimate, selection, wall_planning: float) -> dict:
    """result.json for a hardware trial whose plan did not come within ``trial.plan_timeout``."""
    reached = "planning" if selection is not None else "grasp ranking" if estimate is not None else "completion"
    return {
        "status": "failure", "reason": "plan_late", "stage": "planning", "success": False,
        "method": scenario.completion.method, "object": _object_name(trial.station, scenario),
        "plan_failure": f"no plan within trial.plan_timeout = {scenario.trial.plan_timeout:g} s (still in the "
                        f"{reached}); the arm was held where it stood, and nothing was executed",
        "chosen_grasp": None, "rejected": {"count": 0, "by_reason": {}, "grasps": []}, "stages": [],
        "planning_wall_s": round(wall_planning, 4), "simulated_motion_s": 0.0,
    }


def _grasps_tried(offered: list, chosen_rank: int | None) -> int:
    """How many of the offered grasps (best first) the motion planner worked on: up to and
    including the chosen one, or all when none could be planned."""
    if chosen_rank is None:
        return len(offered)
    return sum(1 for g in offered if g.rank <= chosen_rank)


def _draw_planning(meshcat, points_W, estimate, selection, plan) -> None:
    from usn_drake.app import meshcat_views as views

    views.draw_cloud(meshcat, points_W)
    views.frame_camera(meshcat, np.vstack([points_W, estimate.mean_mesh.vertices]), distance=1.2)
    disagreement = None if estimate.samples is None else \
        views.vertex_disagreement(estimate.mean_mesh.vertices, estimate.samples, estimate.frame)
    views.draw_shapes(meshcat, estimate.mean_mesh, list(estimate.sample_meshes), disagreement=disagreement)
    if selection.grasps:
        X = np.stack([g.X_WP for g in selection.grasps])
        scores = np.array([g.mean_epsilon for g in selection.grasps])
        chosen = next((i for i, g in enumerate(selection.grasps) if g.rank == plan.chosen_rank), None)
        views.draw_grasps(meshcat, X, scores, chosen=chosen)


def _planning_results(trial, context):
    """The completion's and the selector's stored results (what their ports read)."""
    estimate = trial.completion.GetOutputPort("shape_estimate").Eval(trial.completion.GetMyContextFromRoot(context))
    selection = trial.selector.GetOutputPort("grasps").Eval(trial.selector.GetMyContextFromRoot(context))
    return estimate, selection


def _trial_files(out_dir: Path, trial, context, scenario: Scenario, result: dict, executed: bool = True) -> dict:
    from usn_drake.app.trial_plots import save_trial_figure

    files = {"result": "result.json"}
    estimate, selection = _planning_results(trial, context)
    if estimate is None or selection is None:   # a plan too late (hardware): nothing more was made
        return files
    write_atomically(out_dir / "mean.obj", estimate.mean_mesh.export(file_type="obj"))
    files["mean_mesh"] = "mean.obj"
    write_json(out_dir / "grasps.json", {
        "grasps": [g.to_json() for g in selection.grasps], "frame": "world", "method": estimate.method,
        "samples": estimate.num_samples, "metric": scenario.grasping.metric, "mu": scenario.grasping.mu,
        "approach_points": scenario.grasping.approach_points,
        "candidates": selection.candidates, "reached": selection.reached,
        "timings": {k: round(v, 4) for k, v in selection.timings.items()}})
    files["grasps"] = "grasps.json"
    # Hardware: no ground truth to plot; --until planning: no motion, so nothing in the palm to plot.
    if trial.palm_logger is None or not executed:
        files["result"] = "result.json"
        return files
    log = trial.palm_logger.FindLog(context)
    save_trial_figure(out_dir / "trial.png", log.sample_times(), log.data(), result["stages"],
                      scenario.trial.slip_tolerance, scenario.trial.drop_distance,
                      f"{result['object']}: {result['method']} — {result['status']}"
                      + (f" ({result['reason']})" if result["reason"] else ""))
    files["trial_figure"] = "trial.png"
    files["result"] = "result.json"
    return files
