"""The ``usn-drake`` command."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from usn_drake.station.yaml_check import ScenarioError


class UserError(Exception):
    """A mistake in the command line or an input file: reported without a traceback."""


def _cmd_run(args: argparse.Namespace) -> int:
    from usn_drake.station.run import run_scenario
    from usn_drake.station.scenario import load_scenario

    scenario_path = Path(args.scenario)
    scenario = load_scenario(scenario_path, *args.overlays)
    out_dir = Path(args.out) if args.out else Path("runs") / scenario_path.stem
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
        print(f"Meshcat: {meshcat.web_url()}", flush=True)
    html = Path(args.html) if args.html else None
    try:
        result = run_scenario(scenario, scenario_path, out_dir, until=args.until, html=html, meshcat=meshcat)
    except RuntimeError as exc:
        if "object points" in str(exc):
            raise UserError(f"{scenario_path}: {exc}") from None
        raise
    s = result.summary
    print(f"object {s['object']['name']}: {s['perception']['point_count']} points from "
          f"{s['perception']['camera']}; wrote {out_dir}/summary.json, "
          f"{', '.join(str(out_dir / f) if k != 'html' else f for k, f in s['files'].items())}")
    print("timings (s): " + ", ".join(f"{k} {v:.2f}" for k, v in s["timings"].items()))
    if meshcat is not None and sys.stdin.isatty():
        print(f"Meshcat still serving at {meshcat.web_url()}; press Ctrl+C to quit.")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0


def _cmd_objects(args: argparse.Namespace) -> int:
    from usn_drake.data.ycb import ycb_names

    for name in ycb_names():
        print(name)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from usn_drake.experiments.bench import bench_station

    if args.what == "station":
        result = bench_station(Path(args.scenario), repeats=args.repeats)
    else:  # argparse restricts the choices
        raise UserError(f"unknown benchmark {args.what!r}")
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        from usn_drake.fileio import write_atomically

        write_atomically(args.out, text + "\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="usn-drake", description=(
        "Grasping unknown objects under shape uncertainty on Drake: depth view -> MC-dropout shape "
        "completion -> robust Barrett grasp -> Panda execution."))
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a scenario headlessly and write its results")
    run.add_argument("scenario", help="scenario YAML, e.g. scenarios/default.yaml")
    run.add_argument("overlays", nargs="*", help="overlay YAMLs applied in order (each overrides what it names)")
    run.add_argument("--until", choices=["perception"], help="stop after this stage")
    run.add_argument("--out", help="output folder (default: runs/<scenario name>)")
    run.add_argument("--html", help="save a self-contained Meshcat recording to this .html file")
    run.add_argument("--meshcat", action="store_true", help="serve Meshcat live and print its URL")
    run.set_defaults(func=_cmd_run)

    objects = sub.add_parser("objects", help="list the YCB objects a scenario can name")
    objects.set_defaults(func=_cmd_objects)

    bench = sub.add_parser("bench", help="benchmarks, printed as JSON with the machine noted")
    bench.add_argument("what", choices=["station"])
    bench.add_argument("--scenario", default=str(Path(__file__).resolve().parents[1] / "scenarios" / "default.yaml"))
    bench.add_argument("--repeats", type=int, default=3)
    bench.add_argument("--out", help="also write the JSON here")
    bench.set_defaults(func=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ScenarioError, UserError) as exc:
        print(f"usn-drake: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("usn-drake: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
