"""`usn-drake bench`: the benchmarks, printed as one JSON with the machine noted."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from usn_drake.app.kernel_cache import note_kernel_compile
from usn_drake.arg_types import increasing_positive_floats, positive_float, positive_int
from usn_drake.benchmarks import BENCHMARKS
from usn_drake.commands.common import UserError, no_first_message
from usn_drake.fileio import check_output_file

DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "default.yaml"   # the checkout's scenarios/


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add `bench`: one benchmark by name, or all of them."""
    bench = subparsers.add_parser("bench", help="benchmarks, printed as JSON with the machine noted")
    bench.add_argument("what", nargs="?", choices=list(BENCHMARKS),
                       help="which benchmark (none: all of them, one JSON); hardware: `run --hardware` against "
                            "the loopback robot in another process, the arm commands' wall-clock gaps")
    bench.add_argument("--scenario", default=str(DEFAULT_SCENARIO),
                       help="station, trial, hardware: the scenario benchmarked (default: scenarios/default.yaml)")
    bench.add_argument("--repeats", type=positive_int, default=5,
                       help="station, meshing, completion: timed repeats, the best reported; grasping: runs of "
                       "Algorithm 1 end to end, the median reported (default 5)")
    bench.add_argument("--out", help="also write the JSON here")
    bench.add_argument("--trials", type=positive_int, default=1,
                       help="hardware: whole trials against the loopback robot, each on a bus of its own (default 1)")
    bench.add_argument("--no-sweep", action="store_true",
                       help="trial: only the default trial (not the 5 yaws x 2 viewpoints x usn/oracle sweep)")
    bench.add_argument("--keep", help="trial: keep every run's files under this folder")
    bench.add_argument("--objects", help="fidelity: comma-separated object names (default: five YCB objects)")
    bench.add_argument("--poses", type=positive_int, help="fidelity: palm poses per object (default 20)")
    bench.add_argument("--workers", type=positive_int, help="fidelity: processes, one object each (default 1)")
    bench.add_argument("--quiet", action="store_true", help="fidelity, hardware: no progress lines on stderr")
    bench.add_argument("--against", choices=("hold", "trials"), default="hold",
                       help="fidelity: judge the planner's grasps by Drake's hold test on the hand alone (default), "
                            "or grade the oracle plan's offered grasps (--poses of them per object, default 20; "
                            "default objects: ten holdout YCB objects) by whole trials, with the AUROC of the "
                            "rollout score and of epsilon")
    bench.add_argument("--object-motion", choices=("free", "still"), default="free",
                       help="fidelity: the object is free while the fingers close (default) or held still, "
                            "as the planner assumes, and freed for the hold test")
    bench.add_argument("--object-modulus", type=positive_float, metavar="PA",
                       help="fidelity: the objects' hydroelastic modulus in Pa, 1e4-1e10 (default: the "
                            "object models' default, as in scenarios' object.hydroelastic_modulus)")
    bench.add_argument("--hold-loads", type=increasing_positive_floats, metavar="G,G,...",
                       help="fidelity: the hold test's loads in multiples of the object's weight, increasing; "
                            "each grasp goes on to the next while it holds, and the JSON's hold_ladder says how "
                            "well epsilon predicts the load held (default: 1, the issue's gravity test)")
    bench.set_defaults(func=_cmd_bench)


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.out:
        check_output_file(args.out, ".json", inputs=[args.scenario])
    if args.what in ("station", "trial", "hardware", None):
        from usn_drake.station.scenario import load_scenario

        load_scenario(Path(args.scenario))    # a bad scenario fails here, naming its file and key
    if args.what in (None, "grasping", "trial", "fidelity", "hardware"):
        note_kernel_compile()
    if args.what is None:   # every benchmark, one JSON
        from usn_drake.benchmarks.suite import bench_all

        result = bench_all(Path(args.scenario), repeats=args.repeats, sweep=not args.no_sweep,
                           fidelity_objects=tuple(o for o in (args.objects or "").split(",") if o) or None,
                           fidelity_poses=args.poses, workers=args.workers or 1,
                           progress=None if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True)))
    elif args.what == "station":
        from usn_drake.benchmarks.station import bench_station

        result = bench_station(Path(args.scenario), repeats=args.repeats)
    elif args.what == "data":
        from usn_drake.benchmarks.data import bench_data

        result = bench_data()
    elif args.what == "meshing":
        from usn_drake.benchmarks.meshing import bench_meshing

        result = bench_meshing(repeats=args.repeats)
    elif args.what == "completion":
        from usn_drake.benchmarks.completion import bench_completion

        result = bench_completion(repeats=args.repeats)
    elif args.what == "grasping":
        from usn_drake.benchmarks.grasping import bench_grasping

        result = bench_grasping(repeats=args.repeats)
    elif args.what == "fidelity":
        result = _bench_fidelity(args)
    elif args.what == "hardware":
        from usn_drake.benchmarks.hardware import bench_hardware_trials

        try:
            result = bench_hardware_trials(Path(args.scenario), trials=args.trials,
                                           progress=None if args.quiet else
                                           (lambda message: print(message, file=sys.stderr, flush=True)))
        except RuntimeError as exc:
            if not no_first_message(exc):
                raise
            raise UserError(f"bench hardware: {no_first_message(exc)}; the loopback robot publishes over UDP "
                            "multicast (LCM udpm, ttl=0): does this machine allow it?") from None
    elif args.what == "trial":
        from usn_drake.benchmarks.trial import bench_trial

        result = bench_trial(Path(args.scenario), sweep=not args.no_sweep,
                             out_dir=Path(args.keep) if args.keep else None)
    else:  # argparse restricts the choices
        raise UserError(f"unknown benchmark {args.what!r}")
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        from usn_drake.fileio import write_atomically

        write_atomically(args.out, text + "\n")
    return 0


def _bench_fidelity(args: argparse.Namespace) -> dict:
    """``bench fidelity``: the objects, modulus and loads checked before any work, then the hold
    test on the hand alone or (``--against trials``) the grading by whole trials."""
    from usn_drake.benchmarks.fidelity import (
        DEFAULT_OBJECTS,
        DEFAULT_POSES,
        HOLD_LOADS,
        bench_fidelity,
        check_hold_loads,
        check_object_modulus,
    )
    from usn_drake.data import catalog

    defaults = DEFAULT_OBJECTS
    if args.against == "trials":
        from usn_drake.benchmarks.rollout_grading import DEFAULT_GRADED_OBJECTS as defaults
    objects = tuple(o for o in (args.objects or ",".join(defaults)).split(",") if o)
    for name in objects:
        try:
            catalog.load_object(name)
        except (KeyError, ValueError) as exc:
            raise UserError(f"--objects: {exc}") from None
    if args.object_modulus is not None:
        try:
            check_object_modulus(args.object_modulus)
        except ValueError as exc:
            raise UserError(f"--object-modulus: {exc}") from None
    try:   # the option's type checks each load; the set as a whole is checked here, before any work
        hold_loads = check_hold_loads(args.hold_loads or HOLD_LOADS)
    except ValueError as exc:
        raise UserError(f"--hold-loads: {exc}") from None
    progress = None if args.quiet else (lambda message: print(message, file=sys.stderr, flush=True))
    if args.against == "trials":
        from usn_drake.benchmarks.rollout_grading import DEFAULT_GRADED_GRASPS, bench_against_trials

        return bench_against_trials(objects, grasps=args.poses or DEFAULT_GRADED_GRASPS,
                                    workers=args.workers or 1, progress=progress,
                                    rows_file=Path(args.out).with_suffix(".rows.jsonl") if args.out else None)
    return bench_fidelity(objects, poses=args.poses or DEFAULT_POSES, workers=args.workers or 1,
                          progress=progress, object_motion=args.object_motion,
                          object_modulus=args.object_modulus, hold_loads=hold_loads)
