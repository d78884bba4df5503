"""`usn-drake objects`: the YCB object names a scenario can give."""

from __future__ import annotations

import argparse


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add `objects` (no arguments)."""
    objects = subparsers.add_parser("objects", help="list the YCB objects a scenario can name")
    objects.set_defaults(func=_cmd_objects)


def _cmd_objects(args: argparse.Namespace) -> int:
    from usn_drake.data.ycb import ycb_names

    for name in ycb_names():
        print(name)
    return 0
