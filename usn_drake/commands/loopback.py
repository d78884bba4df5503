"""`usn-drake loopback-robot`: a stand-in robot on the LCM bus, to rehearse `run --hardware` without one."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from usn_drake.arg_types import positive_float
from usn_drake.commands.common import UserError
from usn_drake.fileio import check_output_file


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add `loopback-robot`, with the faults it can rehearse as a group of their own."""
    loop = subparsers.add_parser("loopback-robot",
                                 help="a stand-in robot on the LCM bus for rehearsing `run --hardware`: an ideal arm "
                                      "and hand that follow their commands, cameras showing the simulated scene")
    loop.add_argument("scenario", help="the scenario `run --hardware` will use (its drivers, cameras and buses)")
    loop.add_argument("overlays", nargs="*", default=[], help="overlay YAMLs, as for run")
    loop.add_argument("--bus", metavar="URL", help="one LCM URL for everything, instead of the scenario's lcm_buses")
    loop.add_argument("--duration", type=positive_float, metavar="S",
                      help="stop after S seconds (default: at Ctrl+C or SIGTERM)")
    loop.add_argument("--report", help="write the arm commands' arrival gaps (wall clock) as JSON here at the end")
    loop.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    faults = loop.add_argument_group("faults", "rehearse a robot that misbehaves (times from its first arm command)")
    faults.add_argument("--drop-status", type=float, default=0.0, metavar="F",
                        help="never send this fraction of status messages, at random (e.g. 0.05)")
    faults.add_argument("--status-delay", type=float, default=0.0, metavar="S",
                        help="send each status message S seconds late (e.g. 0.03)")
    faults.add_argument("--silent-after", type=float, metavar="S", help="send no status at all after S seconds")
    faults.add_argument("--nan-after", type=float, metavar="S", help="report the joints as NaN after S seconds")
    loop.set_defaults(func=_cmd_loopback_robot)


def _cmd_loopback_robot(args: argparse.Namespace) -> int:
    from usn_drake.station.loopback_robot import LoopbackFaults, LoopbackRobot, rendered_images, write_report
    from usn_drake.station.scenario import load_scenario

    try:
        faults = LoopbackFaults(drop_status=args.drop_status, status_delay=args.status_delay,
                                silent_after=args.silent_after, nan_after=args.nan_after)
    except ValueError as exc:
        raise UserError(f"loopback-robot: --{exc.args[0].replace('_', '-', 1)}") from None

    if args.bus and args.bus.startswith("memq:"):
        raise UserError(f"--bus {args.bus}: a memq:// bus lives inside one process and cannot reach the "
                        "interface in another; give a udpm:// URL")
    scenario_path = Path(args.scenario)
    scenario = load_scenario(scenario_path, *args.overlays)
    if args.report:
        check_output_file(args.report, ".json", "--report", inputs=[scenario_path, *args.overlays])
    say = (lambda message: None) if args.quiet else (lambda message: print(message, file=sys.stderr, flush=True))
    say("rendering the cameras' images from the simulated station ...")
    robot = LoopbackRobot(scenario, rendered_images(scenario, scenario_path), lcm_url=args.bus, faults=faults)
    # stdout's one line tells a parent process (``bench hardware``) that the robot is on the bus
    robot.run(args.duration or float("inf"), ready=lambda: print("ready", flush=True))
    report = robot.report()
    if args.report:
        write_report(Path(args.report), report)
    arm = report["arm"]
    say(f"arm commands: {arm['commands']}, longest gap {arm['max_gap_s']} s, over {arm['expiry_s']} s: "
        f"{arm['gaps_over_expiry']}; hand commands: {report['hand_commands']}")
    return 0
