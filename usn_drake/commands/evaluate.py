"""`usn-drake evaluate`: the completion Jaccard table of VA, SN and USN on a dataset's three splits."""

from __future__ import annotations

import argparse
from pathlib import Path

from usn_drake.arg_types import non_negative_int, positive_int
from usn_drake.commands.common import UserError
from usn_drake.fileio import check_output_file


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add `evaluate`."""
    ev = subparsers.add_parser("evaluate", help="completion Jaccard table (VA, SN, USN) on a dataset's three splits")
    ev.add_argument("--data", required=True, help="dataset folder (`usn-drake data make --out`)")
    ev.add_argument("--usn", help="USN checkpoint (default: shipped)")
    ev.add_argument("--va", help="VA checkpoint (default: shipped)")
    ev.add_argument("--no-va", action="store_true", help="leave VA out of the table")
    ev.add_argument("--samples", type=positive_int, default=10, help="MC-dropout samples for USN's mean")
    ev.add_argument("--limit", type=non_negative_int, default=512, help="examples per split (0: all)")
    ev.add_argument("--compare", help="a second USN checkpoint, scored on the same examples (e.g. the old one)")
    ev.add_argument("--no-meshes", action="store_true", help="skip mesh Jaccard and the visible-hull baseline")
    ev.add_argument("--grid-limit", type=non_negative_int,
                    help="examples of the train and holdout-view grid table (default: --limit; 0: all)")
    ev.add_argument("--test-dropout", type=float, help="USN dropout rate at test time (default: the checkpoint's)")
    ev.add_argument("--out", help="write the result as JSON")
    ev.set_defaults(func=_cmd_evaluate)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from usn_drake.app.completion_eval import evaluate_completion, table_markdown
    from usn_drake.completion.sampler import DEFAULT_CHECKPOINTS
    from usn_drake.data.dataset import read_manifest
    from usn_drake.fileio import write_json

    va = None if args.no_va else Path(args.va or DEFAULT_CHECKPOINTS["va"])
    usn = Path(args.usn or DEFAULT_CHECKPOINTS["usn"])
    if args.out:
        check_output_file(args.out, ".json", inputs=[args.data, usn, *([va] if va else [])])
    read_manifest(Path(args.data))
    if args.test_dropout is not None and not 0 <= args.test_dropout < 1:
        raise UserError(f"--test-dropout must be in [0, 1), got {args.test_dropout}")
    result = evaluate_completion(Path(args.data), Path(args.usn or DEFAULT_CHECKPOINTS["usn"]), va,
                                 samples=args.samples, limit=args.limit or None,
                                 compare_usn=Path(args.compare) if args.compare else None,
                                 meshes=not args.no_meshes, test_dropout=args.test_dropout,
                                 grid_limit=args.limit or None if args.grid_limit is None else args.grid_limit or None)
    print(table_markdown(result))
    if args.out:
        write_json(args.out, result)
    return 0
