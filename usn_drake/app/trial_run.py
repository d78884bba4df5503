"""One scenario run: build the station, look at the object, simulate, write results.

Later stages (completion, grasp planning, the grasp trial) hook in after
``perception``; for now the run holds the robot at its initial pose for
``simulation_duration`` after taking the object cloud.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from usn_drake.app.machine import machine_info
from usn_drake.app.plots import save_perception_figure
from usn_drake.fileio import write_atomically, write_json, write_with
from usn_drake.station.scenario import BarrettDriver, PandaDriver, Scenario

STAGES = ("perception", "hold")


@dataclass
class RunResult:
    out_dir: Path
    object_cloud_W: np.ndarray
    summary: dict
    timings: dict[str, float] = field(default_factory=dict)


def _cloud_files(out_dir: Path, points_W: np.ndarray, X_WC: np.ndarray) -> dict[str, str]:
    """The cloud as .npz (points in the world, plus the camera pose) and as .ply."""
    npz = out_dir / "object_cloud.npz"
    write_with(npz, lambda f: np.savez_compressed(f, points=points_W.astype(np.float64), X_WC=X_WC, frame="world"))
    ply = out_dir / "object_cloud.ply"
    write_atomically(ply, trimesh.PointCloud(points_W).export(file_type="ply"))
    return {"npz": npz.name, "ply": ply.name}


def run_scenario(scenario: Scenario, scenario_path: Path | None, out_dir: Path, until: str | None = None,
                 html: Path | None = None, meshcat=None, progress=None) -> RunResult:
    """Run ``scenario`` up to the stage ``until`` (default: every stage)."""
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    from pydrake.geometry import Meshcat, Rgba
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

    from usn_drake.station.builder import build_station

    if html is not None and meshcat is None:
        meshcat = Meshcat()
    t = time.perf_counter()
    station = build_station(scenario, scenario_path, meshcat=meshcat)
    simulator = Simulator(station.diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    context = simulator.get_mutable_context()
    for name, driver in scenario.model_drivers.items():
        port = station.diagram.GetInputPort(f"{name}.position" if isinstance(driver, PandaDriver) else f"{name}.command")
        if isinstance(driver, PandaDriver):
            port.FixValue(context, np.asarray(driver.initial_position))
        elif isinstance(driver, BarrettDriver):
            port.FixValue(context, np.array([driver.initial_spread, 0.0, 0.0, 0.0]))
    simulator.Initialize()
    timings["build"] = time.perf_counter() - t
    if meshcat is not None and html is None:
        simulator.set_target_realtime_rate(1.0)  # live viewing: play at wall-clock speed
    if meshcat is not None and html is not None:
        meshcat.StartRecording(set_visualizations_while_recording=True)

    t = time.perf_counter()
    simulator.AdvanceTo(scenario.perception.settle_time)
    cloud = station.diagram.GetOutputPort("object_cloud").Eval(context)
    points_W = np.asarray(cloud.xyzs().T, dtype=float)
    timings["perception"] = time.perf_counter() - t
    p = scenario.perception
    depth = np.squeeze(station.diagram.GetOutputPort(f"{p.camera}.depth_image").Eval(context).data).copy()
    color = None
    if scenario.cameras[p.camera].rgb:
        color = station.diagram.GetOutputPort(f"{p.camera}.color_image").Eval(context).data.copy()
    if len(points_W) < p.min_points:
        raise RuntimeError(
            f"camera {p.camera!r} sees only {len(points_W)} object points (perception.min_points = "
            f"{p.min_points}); check the camera pose and perception.workspace_min/max")
    if meshcat is not None:
        meshcat.SetObject("perception/object_cloud", cloud, point_size=0.004, rgba=Rgba(0.1, 0.8, 0.2, 1.0))

    if until != "perception" and scenario.simulation_duration > simulator.get_context().get_time():
        t = time.perf_counter()
        simulator.AdvanceTo(scenario.simulation_duration)
        timings["hold"] = time.perf_counter() - t

    out_dir.mkdir(parents=True, exist_ok=True)
    X_WC = station.X_WC[p.camera].GetAsMatrix4()
    files = _cloud_files(out_dir, points_W, X_WC)
    t = time.perf_counter()
    save_perception_figure(out_dir / "perception.png", color, depth, points_W,
                           f"{station.object_model.name} seen by {p.camera}")
    files["figure"] = "perception.png"
    timings["figure"] = time.perf_counter() - t
    if meshcat is not None and html is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        write_atomically(html, meshcat.StaticHtml())
        files["html"] = str(html)
    timings["total"] = time.perf_counter() - t_start
    plant = station.plant
    X_WO_final = plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context),
                                           plant.GetBodyByName("object")).GetAsMatrix4()
    summary = {
        "scenario": str(scenario_path) if scenario_path else None,
        "stages_run": ["perception"] if until == "perception" else list(STAGES),
        "object": {
            "source": scenario.object.source,
            "name": station.object_model.name,
            "mass": station.object_model.mass,
            "collision_pieces": len(station.object_model.collision_paths),
            "X_WO_initial": station.X_WO.GetAsMatrix4().tolist(),
            "X_WO_final": X_WO_final.tolist(),
            "bounds_object_frame": station.object_model.bounds.tolist(),
        },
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
    write_json(out_dir / "summary.json", summary)
    return RunResult(out_dir=out_dir, object_cloud_W=points_W, summary=summary, timings=timings)
