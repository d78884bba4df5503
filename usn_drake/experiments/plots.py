"""Figures a person would rather look at than read."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from usn_drake.fileio import write_atomically


def _figure_bytes(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, bbox_inches="tight")
    return buf.getvalue()


def save_perception_figure(path: Path, color: np.ndarray | None, depth: np.ndarray,
                           points_W: np.ndarray, title: str) -> Path:
    """Camera image, depth image and the segmented object cloud, side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = 3 if color is not None else 2
    fig = plt.figure(figsize=(5 * panels, 4))
    i = 1
    if color is not None:
        ax = fig.add_subplot(1, panels, i)
        ax.imshow(color[:, :, :3])
        ax.set_title("colour")
        ax.axis("off")
        i += 1
    ax = fig.add_subplot(1, panels, i)
    d = np.where(np.isfinite(depth), depth, np.nan)
    im = ax.imshow(d, cmap="viridis")
    fig.colorbar(im, ax=ax, label="depth (m)")
    ax.set_title("depth")
    ax.axis("off")
    ax = fig.add_subplot(1, panels, i + 1, projection="3d")
    if len(points_W):
        sub = points_W[:: max(1, len(points_W) // 4000)]
        ax.scatter(sub[:, 0], sub[:, 1], sub[:, 2], s=1, c=sub[:, 2], cmap="autumn")
        span = np.ptp(sub, axis=0).max() / 2
        mid = (sub.max(0) + sub.min(0)) / 2
        ax.set_xlim(mid[0] - span, mid[0] + span)
        ax.set_ylim(mid[1] - span, mid[1] + span)
        ax.set_zlim(mid[2] - span, mid[2] + span)
    ax.set_title(f"object cloud, world frame ({len(points_W)} points)")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    fig.suptitle(title)
    data = _figure_bytes(fig)
    plt.close(fig)
    return write_atomically(path, data)
