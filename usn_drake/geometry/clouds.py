"""Point-cloud helpers shared by perception and the CLI (plain numpy)."""

from __future__ import annotations

import numpy as np


def finite_points(points: np.ndarray) -> np.ndarray:
    """Rows of an Nx3 array that are finite (a depth camera marks misses as inf/NaN)."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    return points[np.all(np.isfinite(points), axis=1)]


def crop_to_object(points_W: np.ndarray, box_min, box_max, table_z: float, table_margin: float) -> np.ndarray:
    """Keep the points inside the workspace box and above the table top.

    ``table_margin`` drops the table surface itself (depth noise and the object's
    contact patch), so the remaining points belong to what stands on the table.
    """
    pts = finite_points(points_W)
    lo = np.asarray(box_min, dtype=float)
    hi = np.asarray(box_max, dtype=float)
    inside = np.all((pts >= lo) & (pts <= hi), axis=1) & (pts[:, 2] > table_z + table_margin)
    return pts[inside]


def transform_points(X_AB: np.ndarray, points_B: np.ndarray) -> np.ndarray:
    """Apply a 4x4 pose to Nx3 points."""
    X_AB = np.asarray(X_AB, dtype=float)
    return np.asarray(points_B, dtype=float) @ X_AB[:3, :3].T + X_AB[:3, 3]
