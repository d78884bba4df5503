"""One scenario run: the camera looks, the network completes, Algorithm 1 ranks, the arm tries.

``run_scenario`` (or ``run_with_options``, with the run's ``RunOptions``) goes through five
stages, one function each: check the outputs, build the trial diagram (``app.trial``) and
initialise its simulator, take the picture, play the trial (let the completion, grasp-selection
and motion-planning events run, then the motion; ``app.trial_record`` says what happened), and
write the result folder:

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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from usn_drake.app.run_files import path_inside, run_summary, write_files
from usn_drake.app.trial_record import (
    draw_planning,
    late_plan_record,
    planning_results,
    trial_outcome,
    trial_record,
)
from usn_drake.errors import PerceptionError
from usn_drake.fileio import (
    OutputError,
    ResultFolder,
    check_output_file,
    check_output_folder,
    write_json,
)
from usn_drake.station.scenario import Scenario

STAGES = ("perception", "completion", "grasp_selection", "motion_planning", "execution")
PLAN_WAIT = 1.0          # s of simulated time allowed for the three planning events to run


@dataclass(frozen=True)
class RunOptions:
    """How one run goes, apart from its scenario: where it writes, how far it goes, what drives
    the robot and who watches.

    The result folder keeps the scenario as run, every overlay applied (``scenario.yaml``: give it
    to ``usn-drake run`` to run the same trial again), and ``summary.json`` names the files it
    came from (``scenario_files``: the scenario's path, then ``overlays``) and ``changes`` made to
    it in code after loading them (``scenario_changes``, e.g. an experiment's own object and method).

    With ``hardware`` the same trial diagram drives the real robot through the LCM hardware
    interface (on the bus ``lcm``), in real time; nothing there knows the object's true pose, so
    the outcome is left to the operator (``status`` "executed"). ``first_message_timeout``: how
    long (wall clock) each of its subscribers waits for a first message (default 10 s).

    ``arm_source`` / ``hand_source``: another controller in place of the plan players
    (``trial.build_trial``); ``summary.json`` names the classes used (``command_sources``).
    ``fixed_grasps``: offered to the motion planner in place of the ranking (``run --grasps``)."""

    out_dir: Path
    until: str | None = None               # "perception", "planning" or None (the whole trial)
    html: Path | None = None               # a Meshcat recording of the run, as a self-contained page
    meshcat: object = None                 # a live viewer (one is made for ``html`` if not given)
    progress: Callable[[str], None] | None = None   # told each stage as it starts
    completer: object = None               # the loaded network (None: loaded from the scenario)
    hardware: bool = False
    lcm: object = None
    overlays: tuple[Path, ...] = ()
    changes: str = ""
    arm_source: Callable | None = None
    hand_source: Callable | None = None
    first_message_timeout: float | None = None
    fixed_grasps: tuple | None = None

    @property
    def full(self) -> bool:
        """Whether the run goes past the picture (completion, ranking, motion planning)."""
        return self.until != "perception"

    @property
    def execute(self) -> bool:
        """Whether the planned motion is played (not with ``until`` "planning")."""
        return self.until != "planning"

    @property
    def recording(self) -> bool:
        """Recorded for ``html`` (then simulated as fast as it goes, and written at the end)."""
        return self.html is not None

    @property
    def live(self) -> bool:
        """Watched live: then the simulation runs at wall-clock speed."""
        return self.meshcat is not None and self.html is None

    @property
    def stages_run(self) -> list[str]:
        """summary.json's ``stages_run``: the run's stages (``STAGES``) up to ``until``."""
        if not self.full:
            return ["perception"]
        return list(STAGES) if self.execute else list(STAGES[:-1])

    def say(self, message: str) -> None:
        if self.progress is not None:
            self.progress(message)


@dataclass
class RunResult:
    out_dir: Path
    object_cloud_W: np.ndarray
    summary: dict
    timings: dict[str, float] = field(default_factory=dict)
    result: dict | None = None


@dataclass
class BuiltRun:
    """The diagram a run plays, and its initialised simulator."""

    trial: object                  # app.trial.TrialDiagram; None when the run stops after the picture
    station: object                # station.builder.Station or station.hardware.HardwareInterface
    diagram: object
    simulator: object
    command_sources: dict          # summary.json's record (``command_sources``)

    @property
    def context(self):
        return self.simulator.get_mutable_context()


@dataclass
class Picture:
    """What the run saw at ``perception.settle_time``."""

    points_W: np.ndarray           # the object's points, world frame
    color: np.ndarray | None       # the camera's images (no colour from a depth-only camera)
    depth: np.ndarray
    X_WO: np.ndarray | None        # the object's true pose then (simulation only)


def run_scenario(scenario: Scenario, scenario_path: Path | None, out_dir: Path, until: str | None = None,
                 **options) -> RunResult:
    """Run ``scenario`` up to the stage ``until`` (default: the whole trial) and write its result
    folder at ``out_dir``; ``options``: the other fields of ``RunOptions``, by name."""
    return run_with_options(scenario, scenario_path, RunOptions(out_dir=out_dir, until=until, **options))


def run_with_options(scenario: Scenario, scenario_path: Path | None, options: RunOptions) -> RunResult:
    """The run's stages in turn: check where it writes, build the diagram, take the picture, play
    the trial (or hold still), write the result folder."""
    options = _check_outputs(options)
    t_start = time.perf_counter()
    if options.html is not None and options.meshcat is None:   # the recording needs a viewer to record
        from pydrake.geometry import Meshcat

        options = replace(options, meshcat=Meshcat())
    timings: dict[str, float] = {}
    built = _build(scenario, scenario_path, options, timings)
    picture = _perceive(built, scenario, options, timings)
    result = _play(built, scenario, options, picture, timings)
    return _write_results(built, scenario, scenario_path, options, picture, result, timings, t_start)


def _check_outputs(options: RunOptions) -> RunOptions:
    """Refuse, before any work, options that do not go together and outputs that cannot be
    written; returns the options with the output paths as they will be written."""
    if options.first_message_timeout is not None and not options.hardware:
        raise ValueError("first_message_timeout applies to the hardware interface only (hardware=True)")
    out_dir = check_output_folder(options.out_dir, "run")
    html = options.html
    if html is not None:
        html = Path(html)
        if path_inside(html, out_dir) is None:   # elsewhere: never into another result folder, never over a folder
            check_output_file(html, ".html", "--html")
        elif html.exists() and html.is_dir():
            raise OutputError(f"--html {html}: is a folder, not a file")
        elif html.suffix.lower() != ".html":
            raise OutputError(f"--html {html}: must end in .html")
    return replace(options, out_dir=out_dir, html=html)


def _build(scenario: Scenario, scenario_path: Path | None, options: RunOptions, timings: dict) -> BuiltRun:
    """The diagram the run plays, its simulator initialised: the whole trial, or (``until
    perception``) the station alone with its drivers holding still."""
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

    t = time.perf_counter()
    if options.full:
        from usn_drake.app.trial import build_trial

        options.say("building the trial diagram (station, completion, grasp selection, motion planning, monitor)")
        trial = build_trial(scenario, scenario_path, meshcat=options.meshcat, completer=options.completer,
                            hardware=options.hardware, lcm=options.lcm, arm_source=options.arm_source,
                            hand_source=options.hand_source, first_message_timeout=options.first_message_timeout,
                            fixed_grasps=options.fixed_grasps)
        station, diagram, command_sources = trial.station, trial.diagram, trial.command_sources
    else:
        from usn_drake.app.trial import build_hold_still
        from usn_drake.station.hardware import make_station

        trial = None
        station = make_station(scenario, scenario_path, meshcat=options.meshcat, hardware=options.hardware,
                               **({"lcm": options.lcm, "first_message_timeout": options.first_message_timeout}
                                  if options.hardware else {}))
        hold = build_hold_still(station, scenario, options.arm_source, options.hand_source)
        diagram, command_sources = hold.diagram, hold.command_sources
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    simulator.Initialize()
    timings["build"] = time.perf_counter() - t
    if not station.simulated or options.live:
        simulator.set_target_realtime_rate(1.0)  # the real robot, or live viewing: wall-clock speed
        # Pace from now: Initialize may have waited seconds for the first LCM messages, and Drake
        # would otherwise catch up on that time by racing through the settle and the hold.
        simulator.ResetStatistics()
    if options.recording:
        options.meshcat.StartRecording(set_visualizations_while_recording=True)
    return BuiltRun(trial, station, diagram, simulator, command_sources)


def _perceive(built: BuiltRun, scenario: Scenario, options: RunOptions, timings: dict) -> Picture:
    """Simulate to ``perception.settle_time`` and read what the camera saw; too few object
    points stop the run (``PerceptionError``) before anything is written."""
    from pydrake.geometry import Rgba

    options.say("taking the picture")
    t = time.perf_counter()
    p = scenario.perception
    built.simulator.AdvanceTo(p.settle_time)
    context = built.context
    cloud = built.diagram.GetOutputPort("object_cloud").Eval(context)
    points_W = np.asarray(cloud.xyzs().T, dtype=float)
    station = built.station
    color, depth = _perception_images(station.diagram, station.diagram.GetMyContextFromRoot(context), scenario)
    timings["perception"] = time.perf_counter() - t
    X_WO = _object_pose(station, context)
    _check_points(points_W, scenario)
    if options.meshcat is not None:
        options.meshcat.SetObject("perception/object_cloud", cloud, point_size=0.004, rgba=Rgba(0.1, 0.8, 0.2, 1.0))
    return Picture(points_W, color, depth, X_WO)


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


def _object_pose(station, context) -> np.ndarray | None:
    """The object's pose in the world now (4 x 4); None on hardware, which has no ground truth."""
    if not station.simulated:
        return None
    plant = station.plant
    return plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context), plant.GetBodyByName("object")).GetAsMatrix4()


def _play(built: BuiltRun, scenario: Scenario, options: RunOptions, picture: Picture, timings: dict) -> dict | None:
    """After the picture: the trial (returns result.json's contents), or, stopped after the
    picture, the robot held still until the scenario's ``simulation_duration`` so that a live
    viewer or the recording shows the scene (returns None)."""
    if options.full:
        return _play_trial(built, scenario, options, picture.points_W, timings)
    if scenario.simulation_duration > built.simulator.get_context().get_time():
        t = time.perf_counter()
        built.simulator.AdvanceTo(scenario.simulation_duration)
        timings["held_still_to_simulation_duration"] = time.perf_counter() - t
    return None


def _play_trial(built: BuiltRun, scenario: Scenario, options: RunOptions, points_W: np.ndarray,
                timings: dict) -> dict:
    """Let the planning events run, then play the motion (unless ``until`` "planning"); returns
    result.json's contents."""
    trial, simulator, meshcat, execute = built.trial, built.simulator, options.meshcat, options.execute
    options.say(f"completing the shape ({scenario.completion.method}), ranking grasps, planning the motion")
    plan, wall_planning = _wait_for_plan(trial, simulator, scenario)
    context = simulator.get_mutable_context()
    estimate, selection = planning_results(trial, context)
    background = trial.worker is not None
    if plan is None and background:   # the watchdog: the arm was held all along; nothing moves now
        return late_plan_record(trial, scenario, estimate, selection, wall_planning)
    if plan is None:
        raise RuntimeError("the planning events did not produce a plan (see the log above)")
    timings.update(_planning_timings(estimate, selection, plan))
    # On hardware the drawing waits until after the motion: meanwhile no command would go out,
    # and the driver takes a command older than ~50 ms as expired.
    if meshcat is not None and not background:
        draw_planning(meshcat, points_W, estimate, selection, plan)
    sim_seconds, simulation_error = 0.0, None
    if plan.ok and execute:
        sim_seconds, simulation_error = _execute(plan, simulator, options.say, timings)
    if meshcat is not None and background:
        draw_planning(meshcat, points_W, estimate, selection, plan)
    outcome = trial_outcome(trial, plan, context, execute, simulation_error)
    return trial_record(trial, scenario, estimate, selection, plan, outcome, simulation_error, wall_planning,
                        sim_seconds)


def _wait_for_plan(trial, simulator, scenario: Scenario) -> tuple[object, float]:
    """Step the diagram until the motion planner's plan is out, or its time is up; returns the plan
    (None if it never came) and the wall-clock seconds it took.

    In simulation the three planning events run within ``PLAN_WAIT`` of simulated time. On hardware
    they run in the worker while the diagram runs in real time (its clock is the wall clock), for
    up to ``trial.plan_timeout``; the worker is closed either way, its part done or failed."""
    context = simulator.get_mutable_context()
    t = time.perf_counter()
    background = trial.worker is not None
    deadline = context.get_time() + (scenario.trial.plan_timeout if background else PLAN_WAIT)
    plan = None
    try:
        while plan is None and context.get_time() < deadline:
            simulator.AdvanceTo(context.get_time() + 0.01)
            plan = trial.diagram.GetOutputPort("plan").Eval(context)
    finally:
        if background:
            trial.worker.close()
    return plan, time.perf_counter() - t


def _planning_timings(estimate, selection, plan) -> dict[str, float]:
    """The planning's part of Table III's timings, as each planning system measured it."""
    timings = {"completion": estimate.timings["completion"],
               "grasp_evaluation": selection.timings["grasp_evaluation"],
               "motion_planning": plan.timings["motion_planning"]}
    if "rollouts" in plan.timings:   # grasping.metric rollout: part of the motion planning's time
        timings["rollouts"] = plan.timings["rollouts"]
    return timings


def _execute(plan, simulator, say, timings: dict) -> tuple[float, str | None]:
    """Play the planned motion to its end (and the monitor's last checks); returns the simulated
    seconds played and, when Drake could not go on with the physics, its error."""
    from usn_drake.systems.outcome_monitor import MONITOR_PERIOD

    say(f"executing grasp #{plan.chosen_rank} ({plan.motion.duration:.1f} s of motion)")
    t = time.perf_counter()
    end = plan.start_time + plan.motion.duration + 2 * MONITOR_PERIOD
    sim_seconds = end - simulator.get_context().get_time()
    simulation_error = None
    try:
        play_in_real_time(simulator, end)
    except (RuntimeError, SystemExit) as exc:
        # The physics may go non-finite; pydrake raises a C++ failure inside a Python system
        # as SystemExit. A failed trial, not a dead run.
        simulation_error = str(exc)
    timings["simulation"] = time.perf_counter() - t
    timings["real_time_factor"] = sim_seconds / max(timings["simulation"], 1e-9)
    return sim_seconds, simulation_error


def play_in_real_time(simulator, end: float) -> None:
    """Advance to ``end``, paced from now if the simulator runs at a target real-time rate.

    Drake paces against the wall clock since the last ``ResetStatistics``. In simulation the
    completion, grasp ranking and motion planning events block it for seconds (on hardware,
    reading and drawing the results still takes a moment); without a reset the simulator
    would then race to catch up, and the robot would be sent the motion faster than planned."""
    if simulator.get_target_realtime_rate() > 0:
        simulator.ResetStatistics()
    simulator.AdvanceTo(end)


def _write_results(built: BuiltRun, scenario: Scenario, scenario_path: Path | None, options: RunOptions,
                   picture: Picture, result: dict | None, timings: dict, t_start: float) -> RunResult:
    """Write the result folder. Everything goes to a sibling folder that replaces ``out_dir`` at the
    end: a killed run leaves the old result whole, or nothing new."""
    options.say("writing results")
    with ResultFolder(options.out_dir, command="run") as work:
        files = write_files(work, built, scenario, scenario_path, options, picture, result, timings)
        timings["total"] = time.perf_counter() - t_start
        summary = run_summary(built, scenario, scenario_path, options, picture, files, timings)
        if result is not None:
            result["timings"] = summary["timings"]
            result["machine"] = summary["machine"]
            write_json(work / "result.json", result)
            summary["outcome"] = {k: result[k] for k in ("status", "reason", "stage")}
        write_json(work / "summary.json", summary)
    return RunResult(out_dir=options.out_dir, object_cloud_W=picture.points_W, summary=summary, timings=timings,
                     result=result)
