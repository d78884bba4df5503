"""What several benchmarks share: the view they time the networks and the planner on, and the
versions a whole-suite result depends on."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from usn_drake.data.views import PartialView


def mustard_view() -> tuple[PartialView, np.ndarray]:
    """The mustard bottle at the station's object place, seen from above and to the side: its
    ray-cast partial view and the camera pose ``X_WC``."""
    from usn_drake.data import catalog
    from usn_drake.data.views import look_at, render_partial_view

    mesh = catalog.load_object("006_mustard_bottle").copy()
    mesh.apply_translation([0.55, 0.0, 0.0])
    X_WC = look_at([0.55, 0.65, 0.40], [0.55, 0.0, 0.08])
    return render_partial_view(mesh, X_WC), X_WC


def versions() -> dict:
    """Versions of the packages the figures depend on, and the source commit."""
    from importlib import metadata

    out = {}
    for package in ("usn_drake", "drake", "torch", "numpy", "scipy", "numba", "trimesh", "ray"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = None
    try:
        repo = Path(__file__).resolve().parents[2]
        out["git_commit"] = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True,
                                           text=True, check=True).stdout.strip()
        out["git_dirty"] = bool(subprocess.run(["git", "-C", str(repo), "status", "--porcelain"],
                                               capture_output=True, text=True, check=True).stdout.strip())
    except (OSError, subprocess.CalledProcessError):
        out["git_commit"] = None
    return out
