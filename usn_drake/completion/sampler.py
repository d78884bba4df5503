"""MC-dropout shape sampling: N plausible completions of one partial view.

All N samples come from ONE batched forward pass: the input is repeated N
times along the batch, every dropout layer draws its own mask per batch
element, and BatchNorm stays in eval mode. The same seed gives the same
samples. ``sn`` (dropout off) and ``va`` are deterministic: one sample.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import trimesh

from usn_drake.completion.checkpoints import load_checkpoint
from usn_drake.completion.networks import set_mc_dropout
from usn_drake.geometry.grids import GridFrame, occupancy_from_points, varley_fit
from usn_drake.geometry.meshing import grid_to_mesh

MODELS_DIR = Path(__file__).resolve().parents[2] / "models" / "completion"
DEFAULT_CHECKPOINTS = {"usn": MODELS_DIR / "usn.pt", "sn": MODELS_DIR / "usn.pt", "va": MODELS_DIR / "va.pt"}
METHODS = tuple(DEFAULT_CHECKPOINTS)


@dataclass
class Completion:
    frame: GridFrame
    input_grid: np.ndarray        # bool n^3
    samples: np.ndarray           # float32 N x n^3 probabilities
    method: str
    seed: int
    points_outside: int = 0       # observed points that fell outside the grid
    timings: dict = field(default_factory=dict)

    @property
    def mean(self) -> np.ndarray:
        return self.samples.mean(axis=0)

    @property
    def variance(self) -> np.ndarray:
        """Per-voxel variance of the sampled probabilities: the shape uncertainty map."""
        return self.samples.var(axis=0)


class ShapeCompleter:
    def __init__(self, model: torch.nn.Module, method: str, checkpoint: Path | None = None):
        if method not in METHODS:
            raise ValueError(f"unknown completion method {method!r} (methods: {', '.join(METHODS)})")
        self.model = model
        self.method = method
        self.checkpoint = checkpoint
        self.mc = method == "usn"
        # channels-last 3D lets oneDNN use its fast CPU convolution kernels.
        self.model = model.to(memory_format=torch.channels_last_3d)
        set_mc_dropout(self.model, self.mc)

    @classmethod
    def from_checkpoint(cls, method: str = "usn", path: str | Path | None = None) -> "ShapeCompleter":
        if method not in METHODS:
            raise ValueError(f"unknown completion method {method!r} (methods: {', '.join(METHODS)})")
        path = Path(path) if path else DEFAULT_CHECKPOINTS[method]
        model, _ = load_checkpoint(path, expect_kind="va" if method == "va" else "usn")
        return cls(model, method, path)

    @torch.no_grad()
    def sample_grid(self, input_grid: np.ndarray, n_samples: int, seed: int = 0) -> np.ndarray:
        """N x n^3 probabilities for one bool input grid (N = 1 for deterministic methods)."""
        n = n_samples if self.mc else 1
        if n < 1:
            raise ValueError(f"need at least one sample, got {n_samples}")
        x = torch.from_numpy(np.asarray(input_grid, dtype=np.float32))[None, None]
        set_mc_dropout(self.model, self.mc)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            out = self.model(x.expand(n, *x.shape[1:]).contiguous(memory_format=torch.channels_last_3d))
        return out[:, 0].numpy()

    def complete(self, points_W: np.ndarray, R_WC: np.ndarray, n_samples: int = 20, seed: int = 0) -> Completion:
        """Fit the grid to the cloud (Varley), sample completions."""
        t = time.perf_counter()
        frame = varley_fit(points_W, R_WC)
        grid, outside = occupancy_from_points(points_W, frame)
        t_grid = time.perf_counter() - t
        t = time.perf_counter()
        samples = self.sample_grid(grid, n_samples, seed)
        return Completion(frame, grid, samples, self.method, seed, outside,
                          {"voxelize": t_grid, "forward": time.perf_counter() - t})


def completion_meshes(completion: Completion, observed_points_W: np.ndarray | None = None,
                      per_sample: bool = True) -> tuple[trimesh.Trimesh, list[trimesh.Trimesh]]:
    """The mean shape's mesh and (optionally) one mesh per sample, in the world frame.

    Observed points are merged in and trusted (``grid_to_mesh``: on the upsampled grid)."""
    t = time.perf_counter()
    grids = [completion.mean]
    if per_sample and len(completion.samples) > 1:
        grids += list(completion.samples)
    # Marching cubes and the sparse smoothing release the GIL for part of their
    # work: two threads mesh 21 grids about a quarter faster than one.
    with ThreadPoolExecutor(max_workers=min(len(grids), len(os.sched_getaffinity(0)))) as pool:
        meshes = list(pool.map(lambda g: grid_to_mesh(g, completion.frame, observed_points_W), grids))
    completion.timings["meshing"] = time.perf_counter() - t
    return meshes[0], meshes[1:]
