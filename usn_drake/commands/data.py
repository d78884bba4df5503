"""`usn-drake data make` and `data show`: build a shape-completion dataset, and look at one example."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from usn_drake.arg_types import non_negative_int, positive_int, seed_value
from usn_drake.commands.common import UserError
from usn_drake.fileio import check_output_file, check_output_folder


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add `data` and its two subcommands, make and show."""
    data = subparsers.add_parser("data", help="shape-completion datasets").add_subparsers(dest="data_command",
                                                                                          required=True)
    make = data.add_parser("make", help="render partial views and voxel grids into compressed shards (resumable)")
    make.add_argument("--out", required=True, help="dataset folder (rerun the same command to resume)")
    make.add_argument("--procedural", type=non_negative_int, default=40,
                      help="training models per procedural family (default: %(default)s)")
    make.add_argument("--procedural-holdout", type=non_negative_int, default=4, help="holdout models per procedural family")
    make.add_argument("--no-ycb", action="store_true", help="no YCB objects")
    make.add_argument("--meshes", metavar="PATHS",
                      help="your own objects to train on: comma-separated mesh files or folders of them "
                           "(.obj, .stl, .ply, .off, .glb; metres, closed), in the train and holdout_view splits")
    make.add_argument("--views-meshes", type=positive_int, default=None, metavar="N",
                      help="training views per --meshes object (default: --views); more weighs your objects up "
                           "against the procedural and YCB ones")
    make.add_argument("--views-ycb", type=positive_int, default=None, metavar="N",
                      help="training views per YCB training object (default: --views); more weighs the 66 real "
                           "scanned objects up against the procedural ones")
    make.add_argument("--meshes-holdout", metavar="PATHS",
                      help="your own objects never trained on, in the holdout_model split (same form as --meshes)")
    make.add_argument("--views", type=positive_int, default=16,
                      help="views per training model, train split (default: %(default)s)")
    make.add_argument("--views-holdout-view", type=non_negative_int, default=2, help="new views per training model")
    make.add_argument("--views-holdout-model", type=non_negative_int, default=8, help="views per holdout model")
    make.add_argument("--no-noise", action="store_true", help="perfect depth (no sensor noise model)")
    make.add_argument("--augment", action="store_true",
                      help="randomise training views: noise, dropout, occlusion, viewpoint, scale (ViewAugmentation)")
    make.add_argument("--augment-fraction", type=float, default=None, metavar="F",
                      help="with --augment: randomise only this share of the training views (0-1; default 1), "
                           "the rest as the station's camera sees them")
    make.add_argument("--splits", help="comma-separated subset of train,holdout_view,holdout_model")
    make.add_argument("--seed", type=seed_value, default=0,
                      help="seeds every example's views and augmentation (default 0)")
    make.add_argument("--shard-size", type=positive_int, default=256, help="examples per shard file (default 256)")
    make.add_argument("--workers", type=positive_int, default=None, help="processes (default: all cores)")
    make.set_defaults(func=_cmd_data_make)
    show = data.add_parser("show", help="save a PNG of one example: partial input and ground truth")
    show.add_argument("--data", required=True, help="dataset folder (`usn-drake data make --out`)")
    show.add_argument("--split", default="train",
                      help="train, holdout_view or holdout_model (default: %(default)s)")
    show.add_argument("--index", type=non_negative_int, default=0,
                      help="example number in the split, from 0 (default: %(default)s)")
    show.add_argument("--out", help="PNG path (default: runs/data_show/<dataset folder name>-<split>-<index>.png)")
    show.set_defaults(func=_cmd_data_show)


def _cmd_data_make(args: argparse.Namespace) -> int:
    from usn_drake.data.dataset import SPLITS, DatasetSpec, build_dataset
    from usn_drake.data.user_meshes import find_mesh_files

    if args.augment_fraction is not None and not (args.augment and 0.0 <= args.augment_fraction <= 1.0):
        raise UserError(f"--augment-fraction: must be in [0, 1] and needs --augment, got {args.augment_fraction}"
                        + ("" if args.augment else " without --augment"))
    spec = DatasetSpec(procedural_per_family=args.procedural, procedural_holdout_per_family=args.procedural_holdout,
                       use_ycb=not args.no_ycb, views_train=args.views, views_holdout_view=args.views_holdout_view,
                       views_holdout_model=args.views_holdout_model, noise=not args.no_noise, seed=args.seed,
                       shard_size=args.shard_size, augment=args.augment,
                       augment_fraction=1.0 if args.augment_fraction is None else args.augment_fraction,
                       meshes_train=find_mesh_files(args.meshes, "--meshes") if args.meshes else (),
                       meshes_holdout=(find_mesh_files(args.meshes_holdout, "--meshes-holdout")
                                       if args.meshes_holdout else ()),
                       views_meshes=args.views_meshes or 0, views_ycb=args.views_ycb or 0)
    if args.views_meshes and not args.meshes:
        raise UserError("--views-meshes: needs --meshes (the objects it gives more views)")
    if args.views_ycb and args.no_ycb:
        raise UserError("--views-ycb: not with --no-ycb (there are no YCB objects to give more views)")
    splits = args.splits.split(",") if args.splits else list(SPLITS)
    for s in splits:
        if s not in SPLITS:
            raise UserError(f"--splits: unknown split {s!r} (splits: {', '.join(SPLITS)})")
    if "train" in splits and not spec.models("train"):
        raise UserError("no training objects: --procedural 0 with --no-ycb needs --meshes")
    check_output_folder(args.out, "data make")    # resumable in place: new, empty or a dataset
    t = time.perf_counter()
    manifest = build_dataset(Path(args.out), spec, splits=splits, workers=args.workers)
    total = sum(v["examples"] for v in manifest["splits"].values())
    print(f"{args.out}: {total} examples (" + ", ".join(
        f"{k} {v['examples']}" for k, v in manifest["splits"].items()) + f") in {time.perf_counter() - t:.1f} s")
    return 0


def _cmd_data_show(args: argparse.Namespace) -> int:
    from usn_drake.app.plots import save_grid_pair_figure
    from usn_drake.data.dataset import load_split

    default = Path("runs", "data_show", f"{Path(args.data).resolve().name}-{args.split}-{args.index}.png")
    out = check_output_file(args.out or default, ".png")
    data = load_split(Path(args.data), args.split)
    if not 0 <= args.index < len(data):
        raise UserError(f"--index {args.index}: split {args.split!r} has {len(data)} examples")
    from usn_drake.fileio import write_figure

    write_figure(out, lambda tmp: save_grid_pair_figure(
        tmp, data.unpack("inputs", args.index), data.unpack("targets", args.index),
        f"{args.split} #{args.index}: {data.object_names[args.index]}"))
    print(f"wrote {out}")
    return 0
