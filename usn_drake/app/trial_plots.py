"""trial.png: where the object was in the hand through the trial's stages."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from usn_drake.fileio import write_atomically

STAGE_COLOURS = {"reach": "#dddddd", "approach": "#c6dbef", "close": "#fdd0a2", "lift": "#c7e9c0",
                 "return": "#dadaeb", "rotate": "#fcbba1"}


def save_trial_figure(path: Path, times: np.ndarray, in_palm: np.ndarray, stages: list[dict],
                      slip_tolerance: float, drop_distance: float, title: str) -> Path:
    """The object's shift from its grasped place in the palm frame over time, stages shaded,
    with the slip and drop thresholds. ``in_palm``: 4 x T (centre in the palm frame, shift)."""
    import matplotlib

    matplotlib.use("Agg")
    import io

    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 3.6), dpi=110)
    for st in stages:
        ax.axvspan(st["start"], st["end"], color=STAGE_COLOURS.get(st["name"], "#eeeeee"), alpha=0.8, lw=0)
        ax.text((st["start"] + st["end"]) / 2, 0.98, st["name"], transform=ax.get_xaxis_transform(),
                ha="center", va="top", fontsize=8)
    data = np.asarray(in_palm, float)
    if data.size:
        held = np.any(data != 0, axis=0)
        ax.plot(np.asarray(times)[held], 100 * data[3, held], color="k", lw=1.5, label="shift in the palm")
    ax.axhline(100 * slip_tolerance, color="tab:orange", ls="--", lw=1, label="slip tolerance")
    ax.axhline(100 * drop_distance, color="tab:red", ls="--", lw=1, label="left the hand")
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("object shift since the grasp (cm)")
    ax.set_ylim(0, max(100 * drop_distance * 1.3, float(100 * data[3].max() * 1.05) if data.size else 0))
    ax.set_title(title, fontsize=10)
    ax.legend(loc="center left", fontsize=8)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    return write_atomically(path, buffer.getvalue())
