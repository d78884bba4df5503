"""The ``usn-drake`` command: the top-level parser over the subcommands' modules
(``usn_drake.commands``), and ``main``, which turns each kind of error into one line and an exit status."""

from __future__ import annotations

import argparse
import os
import sys

from usn_drake.commands import bench, data, evaluate, loopback, objects, run, shapes, train
from usn_drake.commands.common import (
    EXIT_ERROR,
    EXIT_HARDWARE_FAULT,
    EXIT_OK,
    EXIT_STATUSES,
    EXIT_TRIAL_FAILED,
    EXIT_USER_ERROR,
    UserError,
)
from usn_drake.commands.run_report import HELD_SCORE, trial_report_lines
from usn_drake.commands.shapes import friction_coefficient
from usn_drake.errors import HardwareFault, UsnDrakeError
from usn_drake.process_settings import apply_process_settings

__all__ = ["EXIT_ERROR", "EXIT_HARDWARE_FAULT", "EXIT_OK", "EXIT_STATUSES", "EXIT_TRIAL_FAILED", "EXIT_USER_ERROR",
           "HELD_SCORE", "UserError", "build_parser", "friction_coefficient", "main", "trial_report_lines"]

# in the order `usn-drake --help` lists them; `experiment` follows, from usn_drake.experiments
COMMANDS = (run, loopback, objects, data, shapes, train, evaluate, bench)


def build_parser() -> argparse.ArgumentParser:
    """The whole command line: each command module adds its own subcommands."""
    parser = argparse.ArgumentParser(prog="usn-drake", description=(
        "Grasping unknown objects under shape uncertainty on Drake: depth view -> MC-dropout shape "
        "completion -> robust Barrett grasp -> Panda execution."))
    sub = parser.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(sub)

    from usn_drake.experiments.command import add_experiment_parser

    add_experiment_parser(sub)
    return parser


def _caused_by_interrupt(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt is somewhere in ``exc``'s chain of causes and contexts."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    """Run one command line (default: ``sys.argv``); every outcome is an exit status, see ``EXIT_STATUSES``."""
    apply_process_settings()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except HardwareFault as exc:
        print(f"usn-drake: the robot faulted: {exc}", file=sys.stderr)
        return EXIT_HARDWARE_FAULT
    except UsnDrakeError as exc:
        print(f"usn-drake: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("usn-drake: interrupted", file=sys.stderr)
        return 130
    except SystemError as exc:   # Ctrl+C inside a compiled (numba) kernel arrives wrapped in a SystemError
        if not _caused_by_interrupt(exc):
            raise
        print("usn-drake: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `usn-drake objects | head`: the reader has gone, nothing to report
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:   # the disk or the file system refused (full, read-only, gone): no traceback
        if os.environ.get("USN_DRAKE_TRACEBACK"):
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"usn-drake: error: {where}{exc.strerror or exc} ({type(exc).__name__}; USN_DRAKE_TRACEBACK=1 "
              "shows where)", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
