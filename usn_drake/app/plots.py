"""Figures a person would rather look at than read."""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from usn_drake.fileio import write_atomically

if TYPE_CHECKING:
    from usn_drake.grasping.grasp import Grasp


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


def _voxel_scatter(ax, grid: np.ndarray, colour: str, alpha: float, size: float, label: str) -> None:
    idx = np.argwhere(grid) + 0.5
    if len(idx):
        ax.scatter(idx[:, 0], idx[:, 2], -idx[:, 1], s=size, c=colour, alpha=alpha, label=label, depthshade=False)


def save_grid_pair_figure(path: Path, inputs: np.ndarray, targets: np.ndarray, title: str,
                          extra: dict[str, np.ndarray] | None = None) -> Path:
    """Partial input, ground truth and their overlay, in grid coordinates.

    Axes are the camera's: x right, z away from the camera, y down (drawn up)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("partial input", [(inputs, "crimson", 0.9, 4)]),
              ("ground truth", [(targets, "steelblue", 0.25, 3)]),
              ("overlay", [(targets, "steelblue", 0.15, 3), (inputs, "crimson", 0.9, 4)])]
    for name, grid in (extra or {}).items():
        panels.append((name, [(grid, "seagreen", 0.25, 3)]))
    fig = plt.figure(figsize=(4.5 * len(panels), 4.5))
    n = inputs.shape[0]
    for i, (name, layers) in enumerate(panels, 1):
        ax = fig.add_subplot(1, len(panels), i, projection="3d")
        for grid, colour, alpha, size in layers:
            _voxel_scatter(ax, grid, colour, alpha, size, name)
        ax.set_xlim(0, n)
        ax.set_ylim(0, n)
        ax.set_zlim(-n, 0)
        ax.set_xlabel("x (right)")
        ax.set_ylabel("z (depth)")
        ax.set_zlabel("-y (up)")
        ax.view_init(elev=20, azim=-70)
        ax.set_title(f"{name} ({int(sum(g.sum() for g, *_ in layers[-1:]))} voxels)")
    fig.suptitle(title)
    data = _figure_bytes(fig)
    plt.close(fig)
    return write_atomically(path, data)


def save_uncertainty_figure(path: Path, input_grid: np.ndarray, mean: np.ndarray, variance: np.ndarray,
                            title: str) -> Path:
    """Input, mean shape and per-voxel variance, as projections along the camera's view axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4.4), layout="constrained")   # colour bars clear of the next panel
    panels = [(input_grid.max(axis=2), "observed voxels (max over depth)", "Greys", None),
              (mean.max(axis=2), "mean occupancy (max over depth)", "viridis", (0, 1)),
              (variance.max(axis=2), "variance across samples (max over depth)", "magma", None)]
    for ax, (img, name, cmap, lim) in zip(axes, panels):
        im = ax.imshow(img.T, cmap=cmap, origin="upper", vmin=None if lim is None else lim[0],
                       vmax=None if lim is None else lim[1])
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("x (right)")
        ax.set_ylabel("y (down)")
        fig.colorbar(im, ax=ax, fraction=0.046)
    fig.suptitle(title)
    data = _figure_bytes(fig)
    plt.close(fig)
    return write_atomically(path, data)


def save_grasp_figure(path: Path, grasps: list[Grasp], points_W: np.ndarray, metric: str, title: str,
                      shown: int = 5) -> Path:
    """The kept grasps' per-sample epsilon and volume (the spread is the shape uncertainty the
    ranking averages over), and the best few palm poses over the observed cloud."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(16, 4.6))
    ranks = [g.rank for g in grasps]
    for i, key in enumerate(("epsilon", "volume")):
        ax = fig.add_subplot(1, 3, i + 1)
        if grasps:
            ax.boxplot([getattr(g, key) for g in grasps], positions=ranks, widths=0.6, showfliers=True)
            ax.plot(ranks, [getattr(g, f"mean_{key}") for g in grasps], "o", color="tab:red", ms=4,
                    label="mean over samples")
            ax.legend(loc="upper right", fontsize=8)
        ax.set_xlabel("rank")
        ax.set_ylabel(key + (" (ranked by this)" if key == metric else ""))
        ax.set_title(f"{key} on each sampled shape", fontsize=10)
        ax.tick_params(axis="x", labelsize=7)
    ax = fig.add_subplot(1, 3, 3, projection="3d")
    if len(points_W):
        sub = points_W[:: max(1, len(points_W) // 3000)]
        ax.scatter(sub[:, 0], sub[:, 1], sub[:, 2], s=1, c="grey", alpha=0.5)
    colours = plt.cm.viridis(np.linspace(0, 0.9, max(1, min(shown, len(grasps)))))
    for g, colour in zip(grasps[:shown], colours):
        p, a = g.X_WP[:3, 3], g.X_WP[:3, 2]
        ax.quiver(*(p - 0.08 * a), *(0.08 * a), color=colour, linewidth=2)
        ax.scatter(*p, color=colour, s=20, label=f"#{g.rank}: mean {metric} {getattr(g, 'mean_' + metric):.3f}")
    # The limits hold the cloud, the palms and the arrows' tails (an arrow from above was cut off).
    ends = [np.stack([g.X_WP[:3, 3], g.X_WP[:3, 3] - 0.08 * g.X_WP[:3, 2]]) for g in grasps[:shown]]
    everything = np.vstack([points_W.reshape(-1, 3)] + ends) if len(points_W) or ends else np.zeros((1, 3))
    span = max(np.ptp(everything, axis=0).max() / 2, 0.05)
    mid = (everything.max(0) + everything.min(0)) / 2
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(mid[2] - span, mid[2] + span)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.set_title("best palm poses (arrow: approach) over the cloud", fontsize=10)
    if grasps:     # below the axes, where it hides no arrow
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=2, fontsize=7)
    fig.suptitle(title)
    data = _figure_bytes(fig)
    plt.close(fig)
    return write_atomically(path, data)
