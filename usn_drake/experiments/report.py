"""Experiment outputs: CSV (one line per row), markdown tables, PNG figures; all written atomically."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any, Sequence

from usn_drake.fileio import write_atomically, write_with


def write_csv(path: str | Path, rows: Sequence[dict[str, Any]], columns: Sequence[str] | None = None) -> Path:
    """Rows as CSV; the columns default to every key in order of first appearance (lists are JSON)."""
    import json

    if columns is None:
        columns = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(columns)
    for r in rows:
        w.writerow([json.dumps(v) if isinstance(v, (list, dict)) else "" if v is None else v
                    for v in (r.get(c) for c in columns)])
    return write_atomically(path, buf.getvalue())


def fmt(value: Any, digits: int = 4) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        if math.isnan(value):
            return "–"
        if value != 0 and (abs(value) < 10 ** -digits or abs(value) >= 1e6):
            return f"{value:.{max(digits - 2, 1)}e}"
        return f"{value:.{digits}f}"
    return str(value)


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]], digits: int = 4) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(fmt(v, digits) for v in r) + " |" for r in rows]
    return "\n".join(lines)


def save_figure(path: str | Path, fig) -> Path:
    """Save a matplotlib figure as PNG through a temporary file."""
    import matplotlib.pyplot as plt

    out = write_with(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)
    return out


def grouped_bars(path: str | Path, groups: Sequence[str], series: dict[str, Sequence[float]], ylabel: str,
                 title: str, errors: dict[str, Sequence[tuple[float, float]]] | None = None) -> Path:
    """One bar per series within each group (e.g. methods per object), optional (low, high) error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(max(6.0, 0.6 * len(groups) * max(1, len(series)) / 2 + 2), 4.0))
    width = 0.8 / max(1, len(series))
    x = np.arange(len(groups))
    for i, (name, values) in enumerate(series.items()):
        values = np.asarray(values, float)
        yerr = None
        if errors and name in errors:
            lo_hi = np.asarray(errors[name], float)
            yerr = np.abs(np.stack([values - lo_hi[:, 0], lo_hi[:, 1] - values]))
        ax.bar(x + (i - (len(series) - 1) / 2) * width, values, width, label=name, yerr=yerr, capsize=2)
    ax.set_xticks(x, groups, rotation=35 if len(groups) > 4 else 0, ha="right" if len(groups) > 4 else "center")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return save_figure(path, fig)
