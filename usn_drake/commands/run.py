"""`usn-drake run`: one scenario's grasp trial, simulated or on the robot, and its result files."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from usn_drake.app.kernel_cache import note_kernel_compile
from usn_drake.arg_types import positive_float
from usn_drake.commands.common import EXIT_OK, EXIT_STATUSES, EXIT_TRIAL_FAILED, UserError, no_first_message
from usn_drake.commands.run_report import trial_report_lines
from usn_drake.errors import CheckpointError, GraspFileError, PerceptionError, RequestError
from usn_drake.fileio import check_output_folder
from usn_drake.grasping.candidates import candidate_budget

if TYPE_CHECKING:
    from usn_drake.station.scenario import Scenario


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add `run`; its help ends with the exit statuses, which tell a trial's outcome."""
    run = subparsers.add_parser("run", help="run a scenario's grasp trial headlessly (see, complete, rank, reach, "
                                            "close, lift, return, rotate) and write its results", epilog=EXIT_STATUSES)
    run.add_argument("scenario", help="scenario YAML, e.g. scenarios/default.yaml")
    run.add_argument("overlays", nargs="*", default=[],
                     help="overlay YAMLs applied in order (each overrides what it names)")
    run.add_argument("--until", choices=["perception", "planning"],
                     help="stop after this stage (perception: the picture; planning: completion, grasp "
                          "ranking and the motion plan, without executing it)")
    run.add_argument("--out", help="output folder (default: runs/<scenario name>, +<overlay name> for each "
                     "overlay, e.g. runs/default+across)")
    run.add_argument("--html", help="save a self-contained Meshcat recording to this .html file")
    run.add_argument("--meshcat", action="store_true", help="serve Meshcat live and print its URL")
    run.add_argument("--quiet", action="store_true", help="no progress lines")
    run.add_argument("--hardware", action="store_true",
                     help="drive the real robot: the same trial diagram over the LCM hardware interface "
                          "(lcm_buses and each driver's lcm_bus), in real time; the operator judges the outcome")
    run.add_argument("--first-message-timeout", type=positive_float, metavar="S",
                     help="--hardware: seconds (wall clock) each LCM subscriber waits for its first message "
                          "at the start before stopping with the channel named (default 10)")
    run.add_argument("--grasps", metavar="FILE",
                     help="execute the first executable grasp of this grasps.json (world frame, as run writes "
                          "it) instead of ranking any: a saved plan replayed, or a hand-written grasp tried")
    run.set_defaults(func=_cmd_run)


def _cmd_run(args: argparse.Namespace) -> int:
    """Check everything the run needs before it starts (a bad input fails in a second, not after
    the simulation), run it, and report its outcome as the exit status."""
    from usn_drake.app.trial_run import RunOptions, run_with_options

    if args.first_message_timeout is not None and not args.hardware:
        raise UserError("--first-message-timeout: only with --hardware (a simulation waits for no message)")
    scenario_path, scenario, out_dir = _load_scenario(args)
    if args.until != "perception":
        _check_request(args, scenario, scenario_path)
    fixed_grasps = _read_fixed_grasps(args)
    completer = _load_completer(args, scenario, scenario_path) if args.until != "perception" else None
    meshcat = _live_viewer() if args.meshcat else None
    progress = None if args.quiet else (lambda message: print(f"[{time.strftime('%H:%M:%S')}] {message}", flush=True))
    if args.until != "perception":
        note_kernel_compile()
    options = RunOptions(out_dir=out_dir, until=args.until, html=Path(args.html) if args.html else None,
                         meshcat=meshcat, progress=progress, completer=completer, hardware=args.hardware,
                         overlays=tuple(map(Path, args.overlays)), first_message_timeout=args.first_message_timeout,
                         fixed_grasps=fixed_grasps)
    try:
        result = run_with_options(scenario, scenario_path, options)
    except (PerceptionError, RuntimeError) as exc:
        error = _user_error(exc, args, scenario_path)
        if error is None:
            raise
        raise error from None
    _report(result, out_dir)
    if meshcat is not None and sys.stdin.isatty():
        _serve_until_interrupted(meshcat)
    failed = result.result is not None and result.result["status"] == "failure"
    return EXIT_TRIAL_FAILED if failed else EXIT_OK


def _load_scenario(args: argparse.Namespace) -> tuple[Path, Scenario, Path]:
    """The scenario with its overlays, and the output folder, checked before any work; a run with
    overlays goes to its own folder by default (runs/default, runs/default+across, ...), so it
    does not replace the plain one."""
    from usn_drake.station.scenario import load_scenario

    scenario_path = Path(args.scenario)
    scenario = load_scenario(scenario_path, *args.overlays)
    out_dir = Path(args.out) if args.out else Path("runs") / "+".join(Path(f).stem for f in [scenario_path, *args.overlays])
    check_output_folder(out_dir, "run", inputs=[scenario_path, *args.overlays, *(
        f for f in (scenario.object.mesh_file, scenario.completion.checkpoint) if f)])
    return scenario_path, scenario, out_dir


def _check_request(args: argparse.Namespace, scenario: Scenario, scenario_path: Path) -> None:
    """The completion's samples, seed and the grasp candidates within bounds, named as the
    scenario's keys in the file that set them last."""
    from usn_drake.app.complete_files import check_request

    c = scenario.completion
    try:
        count, name = candidate_budget(scenario.grasping.candidates, scenario.grasping.approach_points,
                                       "grasping.candidates")
        check_request(c.samples if c.method == "usn" else 1, scenario.random_seed, count,
                      names=("completion.samples", "random_seed", name))
    except RequestError as exc:
        raise UserError(f"{args.overlays[-1] if args.overlays else scenario_path}: {exc}") from None


def _read_fixed_grasps(args: argparse.Namespace) -> tuple | None:
    """``--grasps``: the grasps to offer the motion planner instead of a ranking (None without it)."""
    if not args.grasps:
        return None
    if args.until == "perception" or args.hardware:
        raise UserError("--grasps: only for a simulated run that plans (not with --until perception or "
                        "--hardware)")
    from usn_drake.app.grasp_files import read_grasps

    try:
        return tuple(read_grasps(Path(args.grasps)))
    except GraspFileError as exc:
        raise UserError(f"--grasps {exc}") from None


def _load_completer(args: argparse.Namespace, scenario: Scenario, scenario_path: Path):
    """The completion network, loaded before any work (None for the oracle); a bad checkpoint is
    named as the scenario's key, or as the shipped file when the scenario names none."""
    if scenario.completion.method == "oracle":
        return None
    from usn_drake.app.trial import load_completer

    try:
        return load_completer(scenario)
    except CheckpointError as exc:
        if not scenario.completion.checkpoint:    # the shipped network's file is at fault, not a key
            raise UserError(f"the shipped {scenario.completion.method} checkpoint: {exc} (reinstall, or set "
                            "completion.checkpoint)") from None
        files = " + ".join(str(f) for f in [scenario_path, *args.overlays])
        raise UserError(f"{files}: completion.checkpoint ({scenario.completion.method}): {exc}") from None


def _live_viewer():
    """``--meshcat``: a Meshcat server, its URL printed for the user to open."""
    from pydrake.geometry import Meshcat

    meshcat = Meshcat()
    print(f"Meshcat: {meshcat.web_url()}", flush=True)
    return meshcat


def _user_error(exc: Exception, args: argparse.Namespace, scenario_path: Path) -> UserError | None:
    """The run's failure as the user's to fix (``UserError``, exit 2, no traceback) where it is:
    an object the camera misses, images of another size, a robot that sends nothing; None for
    any other error, which goes on as it was."""
    from usn_drake.systems.perception import ImageSizeMismatch

    if isinstance(exc, PerceptionError):     # the scene's files put the object where the camera misses it
        files = " + ".join(str(f) for f in [scenario_path, *args.overlays])
        return UserError(f"{files}: {exc}")
    if isinstance(exc, ImageSizeMismatch):
        return UserError(f"--hardware: {exc}")
    if args.hardware and no_first_message(exc):
        return UserError(f"--hardware: {no_first_message(exc)}; is the robot's LCM driver running and "
                         "publishing on that bus (the scenario's lcm_buses and each driver's lcm_bus)?")
    return None


def _report(result, out_dir: Path) -> None:
    """What was seen, the files written, the trial's outcome and the timings."""
    s = result.summary
    print(f"object {s['object']['name']}: {s['perception']['point_count']} points from "
          f"{s['perception']['camera']}; wrote {out_dir}/summary.json, "
          f"{', '.join(str(out_dir / f) if k != 'html' else f for k, f in s['files'].items())}")
    if result.result is not None:
        print("\n".join(trial_report_lines(result.result)))
    else:
        print(f"STOPPED after the picture (--until perception): no completion, grasp or motion, so no "
              f"result.json; the cloud is in {out_dir / s['files']['npz']}")
    print("timings (s): " + ", ".join(f"{k} {v:.2f}" for k, v in s["timings"].items()))


def _serve_until_interrupted(meshcat) -> None:
    """Keep the live viewer serving until Ctrl+C: the scene stays up for the user to look at."""
    print(f"Meshcat still serving at {meshcat.web_url()}; press Ctrl+C to quit.")
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
