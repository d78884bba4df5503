"""``usn-drake experiment jaccard|grasp-sim|trials|uncertainty --out DIR``: run (or resume) one experiment.

Every experiment goes the same way: list its work items, run those not yet in
``DIR/rows.jsonl`` (``--limit N``: only the first N items this time), then
summarise every stored row into ``summary.json`` (with the machine, the run's
wall time and the command line), ``rows.csv``, ``table.md`` and PNG figures.
Stop it at any point and run the same command again to resume.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Callable

from usn_drake.arg_types import non_negative_int, positive_int, seed_value
from usn_drake.experiments.checkpoint_args import checkpoint_options
from usn_drake.experiments.fanout import LOCAL_RAY, FanOut
from usn_drake.experiments.store import ExperimentError


def _int_list(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated whole numbers, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected whole numbers >= 1, got {text!r}")
    return values


def _names(text: str) -> tuple[str, ...]:
    names = tuple(x.strip() for x in text.split(",") if x.strip())
    if not names:
        raise argparse.ArgumentTypeError("expected comma-separated names")
    return names


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="results folder (run the same command again to resume)")
    p.add_argument("--limit", type=positive_int,
                   help="run only the first N work items this time, counted from the first item, stored ones "
                        "included (so on resume, raise N to go further)")
    p.add_argument("--only", metavar="KEYS", type=_names,
                   help="run only these items (comma-separated, the `key` of rows.jsonl; e.g. to re-run one "
                        "stored row alone into a new --out with the same options)")
    p.add_argument("--workers", type=positive_int, default=1, help="local processes (default 1: this process)")
    p.add_argument("--ray", nargs="?", const=LOCAL_RAY, metavar="ADDRESS",
                   help="fan out on Ray: a running cluster's ADDRESS, or none to start a local head")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _networks(p: argparse.ArgumentParser, va: bool = True) -> None:
    p.add_argument("--usn", metavar="CHECKPOINT", help="USN (and SN) weights, e.g. your fine-tuned best.pt "
                                                       "(default: the shipped models/completion/usn.pt)")
    if va:
        p.add_argument("--va", metavar="CHECKPOINT", help="VA weights (default: the shipped models/completion/va.pt)")


def add_experiment_parser(sub) -> argparse.ArgumentParser:
    """Add ``experiment`` and its four experiments to the ``usn-drake`` sub-command set."""
    ex = sub.add_parser("experiment", help="the paper's experiments: CSV, markdown tables and PNG figures "
                                           "(resumable; local processes or Ray)")
    which = ex.add_subparsers(dest="experiment", required=True)

    gs = which.add_parser("grasp-sim", help="E2 (Table II): each method's best-ε and best-v grasps scored on "
                                            "the true shape, one-sided Wilcoxon tests")
    _common(gs)
    gs.add_argument("--objects", type=_names, help="comma-separated (default: the 12 holdout YCB objects)")
    gs.add_argument("--views", type=positive_int, default=5, help="views per object (default 5)")
    gs.add_argument("--split", default="holdout_model", help="dataset split the views come from")
    gs.add_argument("--candidates", type=positive_int, default=600, help="palm poses per view (default 600)")
    gs.add_argument("--samples", type=_int_list, default=(10, 20), help="USN sample counts (default 10,20)")
    gs.add_argument("--methods", type=_names, default=("oracle", "usn", "sn", "va"),
                    help="comma-separated, of oracle, usn, sn, va (default: all four)")
    gs.add_argument("--seed", type=seed_value, default=0, help="dataset seed of the views (default 0)")
    gs.add_argument("--dropout-seed", type=seed_value, default=0,
                    help="seed of USN's MC-dropout masks: another draw of the samples (default 0)")
    gs.add_argument("--dropout-rate", type=float, help="USN's test-time dropout (default: the trained 0.2)")
    gs.add_argument("--volume-shortlist", type=non_negative_int, default=60,
                    help="candidates (largest volume on the mean shape) scored by volume on every sample; 0: all")
    gs.add_argument("--mu", type=float, default=1.0, help="friction coefficient of the grasp quality (default 1.0)")
    _networks(gs)
    gs.set_defaults(experiment_func=_grasp_sim)

    tr = which.add_parser("trials", help="E3 (Table III): full Drake trials per object, yaw, viewpoint and method")
    _common(tr)
    tr.add_argument("--objects", type=_names, help="comma-separated (default: the 12 holdout YCB objects)")
    tr.add_argument("--meshes", metavar="PATHS",
                    help="your own objects instead of --objects: comma-separated mesh files or folders of them "
                         "(.obj, .stl, .ply, .off, .glb; metres, closed), each named by its file's stem and "
                         "weighed by a <stem>.json {\"mass\": kg} beside it, else the scenario's density x volume "
                         "(models/objects/unseen holds six)")
    tr.add_argument("--methods", type=_names, default=("usn", "sn", "va", "oracle"),
                    help="comma-separated, of usn, sn, va, oracle (default: all four)")
    tr.add_argument("--samples", type=positive_int, default=20, help="USN samples")
    tr.add_argument("--scenario", help="base scenario (default: scenarios/default.yaml)")
    tr.add_argument("--keep-files", action="store_true", help="keep every trial's result folder under --out")
    tr.add_argument("--yaws", type=positive_int, default=5,
                    help="object headings per object and viewpoint, evenly spaced from 0 (default 5, the paper's; "
                         "10 gives 240 paired scenes on the 12 objects)")
    tr.set_defaults(experiment_func=_trials)

    for name, helptext, func in (
            ("jaccard", "E1 (Table I): Jaccard of VA, SN, USN on grids and meshes, and the visible-hull baseline",
             "_jaccard"),
            ("uncertainty", "beyond the paper: does USN's per-voxel variance predict wrong voxels (AUROC, "
                            "reliability)?", "_uncertainty")):
        p = which.add_parser(name, help=helptext)
        _common(p)
        p.add_argument("--data", help="dataset folder (`usn-drake data make`; its inputs are checked); default: "
                                      "the shipped checkpoint's training spec, views rendered on the fly")
        p.add_argument("--per-split", type=positive_int, default=100, help="examples per split (default 100)")
        p.add_argument("--samples", type=positive_int, default=10, help="USN samples (default 10)")
        p.add_argument("--splits", type=_names, default=("train", "holdout_view", "holdout_model"),
                       help="comma-separated dataset splits (default: train, holdout_view, holdout_model)")
        _networks(p, va=name == "jaccard")     # the uncertainty run has no VA
        p.set_defaults(experiment_func=func)
    ex.set_defaults(func=run_experiment_command)
    return ex


def run_experiment_command(args: argparse.Namespace) -> int:
    """The handler ``cli`` calls; experiment errors become one line and exit status 2."""
    try:
        func = args.experiment_func
        if isinstance(func, str):
            func = globals()[func]
        if args.experiment in ("grasp-sim", "trials"):
            from usn_drake.app.kernel_cache import note_kernel_compile

            note_kernel_compile()
        return func(args)
    except ExperimentError as exc:
        print(f"usn-drake: error: {exc}", file=sys.stderr)
        return 2


def _fanout(args: argparse.Namespace, items_per_worker: int | None = None) -> FanOut:
    return FanOut(workers=args.workers, ray_address=args.ray, items_per_worker=items_per_worker)


def network_digests(config: dict[str, Any]) -> dict[str, str]:
    """SHA-256 (first 16 hex digits) of the USN and VA weights the experiment uses: part of its
    settings, so a folder made with one checkpoint never resumes with another (a new ``usn.pt``
    would otherwise mix two networks' rows in one table)."""
    import hashlib

    from usn_drake.completion.sampler import DEFAULT_CHECKPOINTS

    digests = {}
    for kind in ("usn", "va"):
        path = Path(config.get(f"{kind}_checkpoint") or DEFAULT_CHECKPOINTS[kind])
        try:
            digests[kind] = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        except OSError as exc:
            raise ExperimentError(f"{path}: cannot read the {kind} checkpoint ({exc.strerror})") from None
    return digests


def only_items(items: list, keys) -> list:
    """The items named by ``keys`` (in the experiment's order); ExperimentError names a key that
    is not one of this experiment's with these options."""
    known = {key for key, _ in items}
    unknown = [k for k in keys if k not in known]
    if unknown:
        example = ", ".join(key for key, _ in items[:2])
        raise ExperimentError(f"--only: {unknown[0]!r} is not an item of this experiment with these options "
                              f"(keys look like {example}; see rows.jsonl)")
    wanted = set(keys)
    return [item for item in items if item[0] in wanted]


def run_and_report(args: argparse.Namespace, name: str, config: dict[str, Any], items: list, work: Callable,
                   summarize: Callable, write_outputs: Callable, items_per_worker: int | None = None) -> dict[str, Any]:
    """The shared flow: store, run the missing items, summarise all stored rows, write the outputs
    (``items_per_worker``: see ``FanOut``)."""
    from usn_drake.app.machine import machine_info
    from usn_drake.experiments.runner import ordered_rows, run_items
    from usn_drake.experiments.store import ResultStore
    from usn_drake.fileio import write_json

    out = Path(args.out)
    if getattr(args, "only", None):
        items = only_items(items, args.only)
    config = {**config, "networks": network_digests(config)}
    store = ResultStore(out, name, config)
    how = _fanout(args, items_per_worker)
    t0 = time.perf_counter()
    stats = run_items(work, items, store, how, limit=args.limit, desc=name, progress=not args.quiet)
    rows = ordered_rows(store, items)
    summary = summarize(rows)
    files = write_outputs(out, rows, summary)
    doc = {"command": "experiment " + name, "argv": shlex.join(["usn-drake", *sys.argv[1:]]),
           "experiment": name, "config": config, "items_total": len(items), "items_stored": len(rows),
           "complete": len(rows) == len(items),
           "this_run": {**vars(stats), "fan_out": how.describe()},
           "errors": [{k: e[k] for k in ("key", "error")} for e in store.errors()],
           "summary": summary, "files": files, "machine": machine_info(),
           "wall_s": round(time.perf_counter() - t0, 2)}
    write_json(out / "summary.json", doc)
    print(f"{name}: {len(rows)} of {len(items)} items stored in {out}/ (this run: {stats.ran} ran, "
          f"{stats.skipped} already there, {stats.failed} failed; {stats.wall_s:.1f} s on {how.describe()})")
    if (out / "table.md").exists():
        print((out / "table.md").read_text())
    return doc


def _grasp_sim(args: argparse.Namespace) -> int:
    from usn_drake.data.catalog import YCB_HOLDOUT
    from usn_drake.experiments import grasp_sim

    config = grasp_sim.GraspSimConfig(
        split=args.split, objects=args.objects or YCB_HOLDOUT, views=args.views, candidates=args.candidates,
        samples=tuple(sorted(set(args.samples))), seed=args.seed, dropout_seed=args.dropout_seed,
        dropout_rate=args.dropout_rate, mu=args.mu, volume_shortlist=args.volume_shortlist,
        methods=tuple(args.methods), **checkpoint_options(args))
    items = grasp_sim.items(config)
    run_and_report(args, "grasp-sim", config.as_json(), items, grasp_sim.grasp_sim_item,
                   lambda rows: grasp_sim.summarize(rows, config), grasp_sim.write_outputs)
    return 0


def _trials(args: argparse.Namespace) -> int:
    from usn_drake.experiments import trials

    config = trials.TrialsConfig.from_args(args)
    items = trials.items(config)
    if config.keep_files:
        for key, params in items:
            params["files_dir"] = str(Path(args.out) / "trials" / key.replace("/", "__"))
    settings = config.as_json()
    trials.check_meshes_unchanged(Path(args.out), settings)
    run_and_report(args, "trials", settings, items, trials.trial_item, trials.summarize,
                   trials.write_outputs, items_per_worker=trials.TRIALS_PER_WORKER)
    return 0


def _jaccard(args: argparse.Namespace) -> int:
    from usn_drake.experiments import jaccard

    config = jaccard.JaccardConfig.from_args(args)
    items = jaccard.items(config)
    run_and_report(args, "jaccard", config.as_json(), items, jaccard.jaccard_item, jaccard.summarize,
                   jaccard.write_outputs)
    return 0


def _uncertainty(args: argparse.Namespace) -> int:
    from usn_drake.experiments import uncertainty

    config = uncertainty.UncertaintyConfig.from_args(args)
    items = uncertainty.items(config)
    run_and_report(args, "uncertainty", config.as_json(), items, uncertainty.uncertainty_item,
                   uncertainty.summarize, uncertainty.write_outputs)
    return 0
