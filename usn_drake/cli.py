"""The ``usn-drake`` command."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from usn_drake.data.dataset import DatasetError
from usn_drake.geometry.grids import CloudError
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


def _cmd_data_make(args: argparse.Namespace) -> int:
    from usn_drake.data.dataset import SPLITS, DatasetSpec, build_dataset

    spec = DatasetSpec(procedural_per_family=args.procedural, procedural_holdout_per_family=args.procedural_holdout,
                       use_ycb=not args.no_ycb, views_train=args.views, views_holdout_view=args.views_holdout_view,
                       views_holdout_model=args.views_holdout_model, noise=not args.no_noise, seed=args.seed,
                       shard_size=args.shard_size)
    splits = args.splits.split(",") if args.splits else list(SPLITS)
    for s in splits:
        if s not in SPLITS:
            raise UserError(f"--splits: unknown split {s!r} (splits: {', '.join(SPLITS)})")
    t = time.perf_counter()
    manifest = build_dataset(Path(args.out), spec, splits=splits, workers=args.workers)
    total = sum(v["examples"] for v in manifest["splits"].values())
    print(f"{args.out}: {total} examples (" + ", ".join(
        f"{k} {v['examples']}" for k, v in manifest["splits"].items()) + f") in {time.perf_counter() - t:.1f} s")
    return 0


def _cmd_data_show(args: argparse.Namespace) -> int:
    from usn_drake.data.dataset import load_split
    from usn_drake.experiments.plots import save_grid_pair_figure

    data = load_split(Path(args.data), args.split)
    if not 0 <= args.index < len(data):
        raise UserError(f"--index {args.index}: split {args.split!r} has {len(data)} examples")
    out = Path(args.out or f"{args.split}-{args.index}.png")
    save_grid_pair_figure(out, data.unpack("inputs", args.index), data.unpack("targets", args.index),
                          f"{args.split} #{args.index}: {data.object_names[args.index]}")
    print(f"wrote {out}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from usn_drake.experiments import bench

    if args.what == "station":
        result = bench.bench_station(Path(args.scenario), repeats=args.repeats)
    elif args.what == "data":
        result = bench.bench_data()
    elif args.what == "meshing":
        result = bench.bench_meshing(repeats=args.repeats)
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

    data = sub.add_parser("data", help="shape-completion datasets").add_subparsers(dest="data_command", required=True)
    make = data.add_parser("make", help="render partial views and voxel grids into compressed shards (resumable)")
    make.add_argument("--out", required=True, help="dataset folder (rerun the same command to resume)")
    make.add_argument("--procedural", type=int, default=40, help="training models per procedural family")
    make.add_argument("--procedural-holdout", type=int, default=4, help="holdout models per procedural family")
    make.add_argument("--no-ycb", action="store_true", help="procedural objects only")
    make.add_argument("--views", type=int, default=16, help="views per training model (train split)")
    make.add_argument("--views-holdout-view", type=int, default=2, help="new views per training model")
    make.add_argument("--views-holdout-model", type=int, default=8, help="views per holdout model")
    make.add_argument("--no-noise", action="store_true", help="perfect depth (no sensor noise model)")
    make.add_argument("--splits", help="comma-separated subset of train,holdout_view,holdout_model")
    make.add_argument("--seed", type=int, default=0)
    make.add_argument("--shard-size", type=int, default=256)
    make.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    make.set_defaults(func=_cmd_data_make)
    show = data.add_parser("show", help="save a PNG of one example: partial input and ground truth")
    show.add_argument("--data", required=True)
    show.add_argument("--split", default="train")
    show.add_argument("--index", type=int, default=0)
    show.add_argument("--out", help="PNG path (default: <split>-<index>.png)")
    show.set_defaults(func=_cmd_data_show)

    bench = sub.add_parser("bench", help="benchmarks, printed as JSON with the machine noted")
    bench.add_argument("what", choices=["station", "data", "meshing"])
    bench.add_argument("--scenario", default=str(Path(__file__).resolve().parents[1] / "scenarios" / "default.yaml"))
    bench.add_argument("--repeats", type=int, default=5)
    bench.add_argument("--out", help="also write the JSON here")
    bench.set_defaults(func=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ScenarioError, UserError, DatasetError, CloudError) as exc:
        print(f"usn-drake: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("usn-drake: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
