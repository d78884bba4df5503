"""argparse types shared by the ``usn-drake`` command and its experiment subcommands: argparse then
names the option at fault."""

from __future__ import annotations

import argparse
import math


def positive_int(text: str) -> int:
    """argparse type: an integer of at least 1 (argparse then names the option at fault)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def non_negative_int(text: str) -> int:
    value = int(text) if text.lstrip("-").isdigit() else None
    if value is None or value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}")
    return value


MAX_SEED = 2 ** 32 - 1


def seed_value(text: str) -> int:
    """argparse type: a seed in [0, 2^32 - 1], the range numpy's and torch's generators all take."""
    value = int(text) if text.lstrip("-").isdigit() else None
    if value is None or not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected a whole number in [0, {MAX_SEED}], got {text!r}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number above 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number above 0, got {text!r}")
    return value


MAX_TORSION_RADIUS = 0.05   # m: larger than any finger pad


def torsion_radius(text: str) -> float:
    """argparse type: a soft-finger torsion radius in metres, finite, 0 to 0.05."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number (metres), got {text!r}") from None
    if not math.isfinite(value) or not 0 <= value <= MAX_TORSION_RADIUS:
        raise argparse.ArgumentTypeError(f"must be between 0 and {MAX_TORSION_RADIUS} m, got {text!r}")
    return value


def positive_int_list(text: str) -> tuple[int, ...]:
    """argparse type: comma-separated integers of at least 1, e.g. layer widths ``1000,128``."""
    parts = [p.strip() for p in text.split(",")]
    if not all(p.isdecimal() and int(p) >= 1 for p in parts):
        raise argparse.ArgumentTypeError(f"expected comma-separated whole numbers >= 1, e.g. 1000,128; got {text!r}")
    return tuple(int(p) for p in parts)


def increasing_positive_floats(text: str) -> tuple[float, ...]:
    """argparse type: comma-separated finite numbers above 0 in increasing order, e.g. ``1,2,4``."""
    try:
        values = tuple(float(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, e.g. 1,2,4; got {text!r}") from None
    if not all(math.isfinite(v) and v > 0 for v in values) or any(b <= a for a, b in zip(values, values[1:])):
        raise argparse.ArgumentTypeError(f"expected finite numbers above 0 in increasing order, e.g. 1,2,4; "
                                         f"got {text!r}")
    return values
