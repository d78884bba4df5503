"""The files of a run's result folder, and summary.json's record of the run.

``app.trial_run`` runs the stages and swaps the folder in; this module writes what goes in it:
the cloud (``object_cloud.npz`` / ``.ply``), the scenario as run (``scenario.yaml``), the
figures (``perception.png``, ``trial.png``), the mean shape and the offered grasps (``mean.obj``,
``grasps.json``), the true mesh (simulation only), the Meshcat page, and summary.json's contents.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import trimesh

from usn_drake.app.machine import machine_info
from usn_drake.app.plots import save_perception_figure
from usn_drake.app.trial_record import object_name, planning_results
from usn_drake.fileio import write_atomically, write_json, write_with
from usn_drake.geometry.cloud_io import ply_with_frame
from usn_drake.station.scenario import Scenario

if TYPE_CHECKING:
    from usn_drake.app.trial_run import BuiltRun, Picture, RunOptions


def cloud_files(out_dir: Path, points_W: np.ndarray, X_WC: np.ndarray) -> dict[str, str]:
    """The cloud as .npz (points in the world, plus the camera pose) and as .ply."""
    npz = out_dir / "object_cloud.npz"
    write_with(npz, lambda f: np.savez_compressed(f, points=points_W.astype(np.float64), X_WC=X_WC, frame="world"))
    ply = out_dir / "object_cloud.ply"
    write_atomically(ply, ply_with_frame(trimesh.PointCloud(points_W).export(file_type="ply"), "world", X_WC))
    return {"npz": npz.name, "ply": ply.name}


def write_files(work: Path, built: BuiltRun, scenario: Scenario, scenario_path: Path | None, options: RunOptions,
                picture: Picture, result: dict | None, timings: dict) -> dict[str, str]:
    """Every file but result.json and summary.json, into ``work``; returns summary.json's
    ``files`` record (what each file is, by name)."""
    p = scenario.perception
    files = cloud_files(work, picture.points_W, built.station.X_WC[p.camera].GetAsMatrix4())
    write_atomically(work / "scenario.yaml", scenario_as_run(scenario, scenario_path, options.overlays,
                                                             options.changes))
    files["scenario"] = "scenario.yaml"
    t = time.perf_counter()
    name = object_name(built.station, scenario)
    save_perception_figure(work / "perception.png", picture.color, picture.depth, picture.points_W,
                           f"{name} seen by {p.camera}")
    files["figure"] = "perception.png"
    if options.full:
        files.update(trial_files(work, built.trial, built.context, scenario, result, executed=options.execute))
    if picture.X_WO is not None:   # simulation: the truth, for `quality --mesh`
        files["true_mesh"] = write_true_mesh(work / "true_mesh.obj", built.station, picture.X_WO)
    timings["figures"] = time.perf_counter() - t
    if options.recording:
        meshcat = options.meshcat
        meshcat.StopRecording()
        meshcat.PublishRecording()
        relative = path_inside(options.html, options.out_dir)   # inside: written with the folder
        write_atomically(work / relative if relative else options.html, meshcat.StaticHtml())
        files["html"] = str(options.html)
    return files


def run_summary(built: BuiltRun, scenario: Scenario, scenario_path: Path | None, options: RunOptions,
                picture: Picture, files: dict, timings: dict) -> dict:
    """summary.json's contents (its ``outcome`` is added from result.json when there is one)."""
    p, points_W, context = scenario.perception, picture.points_W, built.context
    return {
        "scenario": str(scenario_path) if scenario_path else None,
        "scenario_files": scenario_files(scenario_path, options.overlays),
        **({"scenario_changes": options.changes} if options.changes else {}),
        "stages_run": options.stages_run,
        "hardware": not built.station.simulated,
        "command_sources": built.command_sources,
        "object": {**object_summary(built.station, scenario, context),
                   **({"X_WO_at_picture": picture.X_WO.tolist()} if picture.X_WO is not None else {})},
        "perception": {
            "camera": p.camera,
            "X_WC": built.station.X_WC[p.camera].GetAsMatrix4().tolist(),
            "point_count": int(len(points_W)),
            "cloud_bounds_world": [points_W.min(0).tolist(), points_W.max(0).tolist()],
        },
        "files": files,
        "sim_time": built.simulator.get_context().get_time(),
        "random_seed": scenario.random_seed,
        "machine": machine_info(),
        "timings": {k: round(v, 4) for k, v in timings.items()},
    }


def scenario_files(scenario_path: Path | None, overlays: tuple[Path, ...]) -> list[str]:
    """The files the scenario was loaded from, in order: the scenario, then each overlay."""
    return [str(f) for f in ([scenario_path] if scenario_path else []) + list(overlays)]


def write_true_mesh(path: Path, station, X_WO: np.ndarray) -> str:
    """The object's own mesh at ``X_WO``, where it stood for the picture (world frame, metres): what
    the completion is judged against, and what ``usn-drake quality --mesh`` scores the grasps on."""
    mesh = trimesh.load(station.object_model.visual_path, force="mesh", process=False)
    mesh.apply_transform(X_WO)
    write_atomically(path, mesh.export(file_type="obj"))
    return path.name


def scenario_as_run(scenario: Scenario, scenario_path: Path | None, overlays: tuple[Path, ...],
                     changes: str = "") -> str:
    """The scenario with every overlay applied, as YAML that ``load_scenario`` reads back to the same
    scenario (paths are absolute, as loading made them)."""
    from pydrake.common.yaml import yaml_dump_typed

    sources = scenario_files(scenario_path, overlays)
    header = "# The scenario as run" + (f", from {' + '.join(sources)}" if sources else "") + \
        (f", then {changes}" if changes else "") + ": `usn-drake run` this file to run the same trial again.\n"
    return header + yaml_dump_typed(scenario)


def path_inside(path: Path, folder: Path) -> Path | None:
    """``path`` relative to ``folder`` when it lies inside it (then it is written with the folder)."""
    try:
        return Path(path).resolve().relative_to(Path(folder).resolve())
    except ValueError:
        return None


def object_summary(station, scenario: Scenario, context) -> dict:
    """What the run knows of the object: everything in simulation, only the name on hardware."""
    if not station.simulated:
        return {"source": scenario.object.source, "name": object_name(station, scenario)}
    plant = station.plant
    X_WO_final = plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context),
                                           plant.GetBodyByName("object")).GetAsMatrix4()
    m = station.object_model
    from usn_drake.station.builder import mass_source

    return {"source": scenario.object.source, "name": m.name, "mass": m.mass,
            "mass_source": mass_source(scenario, m.name),
            "collision_pieces": len(m.collision_paths), "X_WO_initial": station.X_WO.GetAsMatrix4().tolist(),
            "X_WO_final": X_WO_final.tolist(), "bounds_object_frame": m.bounds.tolist()}


def trial_files(out_dir: Path, trial, context, scenario: Scenario, result: dict, executed: bool = True) -> dict:
    """The planning's files (``mean.obj``, ``grasps.json``) and, after a simulated motion, the
    object in the palm through the stages (``trial.png``); returns their ``files`` records."""
    from usn_drake.app.trial_plots import save_trial_figure

    files = {"result": "result.json"}
    estimate, selection = planning_results(trial, context)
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
