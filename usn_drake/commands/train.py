"""`usn-drake train`: train (or resume, or fine-tune) a completion network, refusing a bad run up front."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from usn_drake.arg_types import positive_int, positive_int_list, seed_value
from usn_drake.commands.common import UserError
from usn_drake.errors import CheckpointError
from usn_drake.fileio import check_output_file, check_output_folder


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add `train`."""
    tr = subparsers.add_parser("train", help="train a completion network (resumes when --out holds a run)")
    tr.add_argument("--data", required=True, help="dataset folder from `usn-drake data make`")
    tr.add_argument("--model", choices=["usn", "va"], default="usn",
                    help="usn: the paper's 3D CNN with dropout (SN is the same network, dropout off); va: Varley "
                         "et al.'s (default: usn)")
    tr.add_argument("--out", help="run folder (default: runs/train_<model>)")
    tr.add_argument("--epochs", type=positive_int, default=5, help="passes over the training split (default 5)")
    tr.add_argument("--batch-size", type=positive_int, default=32, help="examples per step (default 32)")
    tr.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (default 1e-3)")
    tr.add_argument("--lr-schedule", choices=["constant", "cosine"], default="constant",
                    help="cosine: decay from --lr to --lr * --lr-final-fraction over all --epochs (resumable)")
    tr.add_argument("--lr-final-fraction", type=float, default=0.05, help="the cosine schedule's last lr over --lr")
    tr.add_argument("--seed", type=seed_value, default=0, help="seeds the weights and the batch order (default 0)")
    tr.add_argument("--width", type=float, help="USN width multiplier (1.0 = the paper's 35.5 M parameters)")
    tr.add_argument("--va-filters", type=positive_int, help="VA convolution filters")
    tr.add_argument("--va-hidden", type=positive_int_list, metavar="N,N",
                    help="VA dense widths, comma-separated whole numbers >= 1 (default: 1000,128)")
    tr.add_argument("--val-examples", type=positive_int, default=256, help="examples per validation split per epoch")
    tr.add_argument("--max-steps", type=positive_int, help="cap on steps per epoch (quick runs)")
    tr.add_argument("--threads", type=positive_int, help="torch CPU threads")
    tr.add_argument("--device", default="auto", help="auto (CUDA when present), cpu or cuda")
    tr.add_argument("--export", help="after training, write best.pt in half precision to this file")
    tr.add_argument("--init", help="fine-tune: start from this checkpoint's weights and network config "
                                   "(so not with another --width, --va-filters or --va-hidden; --dropout may change)")
    tr.add_argument("--dropout", type=float, help="USN training dropout rate (default: the config's, 0.2)")
    tr.add_argument("--input-dropout", type=float, default=0.0,
                    help="drop up to this fraction of occupied input voxels per example and step (augmentation)")
    tr.set_defaults(func=_cmd_train)


def _cmd_train(args: argparse.Namespace) -> int:
    from usn_drake.completion.training import TrainConfig, train

    network = {}
    if args.lr <= 0:
        raise UserError(f"--lr must be > 0, got {args.lr}")
    if args.width is not None and args.width <= 0:
        raise UserError(f"--width must be > 0, got {args.width}")
    if args.width is not None:
        if args.model != "usn":
            raise UserError("--width applies to --model usn")
        network["width"] = args.width
    if args.va_hidden:
        if args.model != "va":
            raise UserError("--va-hidden applies to --model va")
        network["hidden"] = args.va_hidden
    if args.va_filters:
        if args.model != "va":
            raise UserError("--va-filters applies to --model va")
        network["filters"] = args.va_filters
    if args.dropout is not None:
        if args.model != "usn" or not 0 <= args.dropout < 1:
            raise UserError(f"--dropout applies to --model usn and must be in [0, 1), got {args.dropout}")
        network["dropout"] = args.dropout
    if not 0 < args.lr_final_fraction <= 1:
        raise UserError(f"--lr-final-fraction must be in (0, 1], got {args.lr_final_fraction}")
    if not 0 <= args.input_dropout < 1:
        raise UserError(f"--input-dropout must be in [0, 1), got {args.input_dropout}")
    out = args.out or f"runs/train_{args.model}"
    _check_train(args, out, network or None)
    config = TrainConfig(data=args.data, out=out, model=args.model, network=network or None, epochs=args.epochs,
                         batch_size=args.batch_size, lr=args.lr, seed=args.seed, val_examples=args.val_examples,
                         max_steps_per_epoch=args.max_steps, threads=args.threads, device=args.device,
                         init=args.init, input_dropout=args.input_dropout, lr_schedule=args.lr_schedule,
                         lr_final_fraction=args.lr_final_fraction)
    made = [p for p in (Path(out), *Path(out).parents) if not p.exists()]    # what train() will create
    try:
        result = train(config)
    except BaseException:
        for folder in made:    # deepest first: a run that fails before writing anything leaves no empty folder
            if folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()
        raise
    print(f"{out}: {result['epochs']} epochs, best holdout-model Jaccard {result['best_holdout_model_jaccard']:.3f}"
          f" ({result['parameters']:,} parameters, {result['device']}); log in {out}/log.csv")
    if args.export:
        from usn_drake.completion.checkpoints import load_checkpoint, save_checkpoint

        model, meta = load_checkpoint(Path(out) / "best.pt")
        meta = {**meta, "data": str(args.data), "train_config": str(config)}
        save_checkpoint(args.export, model, meta=meta, half=True)
        print(f"exported half-precision weights to {args.export}")
    return 0


def _check_train(args: argparse.Namespace, out: str, network: dict | None) -> None:
    """Everything `train` can refuse, before it loads data or builds a network."""
    from usn_drake.completion.checkpoints import check_device, check_resume, read_checkpoint
    from usn_drake.data.dataset import read_manifest

    if not math.isfinite(args.lr):
        raise UserError(f"--lr must be a finite number > 0, got {args.lr}")
    read_manifest(Path(args.data))
    check_device(args.device)
    init = getattr(args, "init", None)
    if init:    # --init brings its own architecture: another one given here could not take its weights
        record = read_checkpoint(init)
        if record.get("kind") != args.model:
            raise CheckpointError(f"--init {init}: holds a {record.get('kind')!r} network, not --model {args.model}")
        fixed = record.get("config")
        if not isinstance(fixed, dict) or not fixed:
            raise CheckpointError(f"--init {init}: holds no network config (not written by `usn-drake train`?)")
        for key, option in (("width", "--width"), ("filters", "--va-filters"), ("hidden", "--va-hidden")):
            given, kept = (network or {}).get(key), fixed.get(key)
            if given is not None and kept is not None and given != (tuple(kept) if isinstance(kept, list) else kept):
                raise UserError(f"{option} {given}: conflicts with --init {init}, whose network has {key} {kept} "
                                f"(--init takes its network config from the checkpoint: leave {option} out)")
    check_output_folder(out, "train", inputs=[args.data, *([init] if init else [])])
    check_resume(out, args.model, network)
    if args.export:
        check_output_file(args.export, ".pt", "--export", inputs=[args.data, *([init] if init else [])])
