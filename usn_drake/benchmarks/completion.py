"""``bench completion``: the shipped network's samples and meshes for one view, the paper
configuration's forward pass, and training throughput."""

from __future__ import annotations

import time
from pathlib import Path

from usn_drake.app.machine import machine_info
from usn_drake.benchmarks.common import mustard_view


def bench_completion(samples: int = 20, repeats: int = 3, checkpoint: Path | None = None) -> dict:
    """The shipped USN: N samples plus N + 1 meshes for a real station cloud (target 1 s on 2 cores);
    the paper configuration's N-sample forward pass; training throughput of the shipped width."""
    import torch

    from usn_drake.completion.sampler import ShapeCompleter

    view, X_WC = mustard_view()
    completer = ShapeCompleter.from_checkpoint("usn", checkpoint)
    runs = _completion_runs(completer, view.points_W, X_WC, samples, repeats)
    best = min(r["total_s"] for r in runs)
    paper_forward = _paper_forward_s(samples)
    training_step = _training_step_s(completer.model)
    return {"benchmark": "completion", "samples": samples, "meshes": samples + 1,
            "best_total_s": best, "target_s": 1.0, "meets_target": best <= 1.0, "runs": runs,
            "paper_config_forward_s": round(paper_forward, 3),
            "training_examples_per_s": round(32 / training_step, 1), "torch_threads": torch.get_num_threads(),
            "machine": machine_info()}


def _completion_runs(completer, points_W, X_WC, samples: int, repeats: int) -> list[dict]:
    """``repeats`` timed completions with their meshes, after one untimed warm-up."""
    from usn_drake.completion.sampler import completion_meshes

    runs = []
    for i in range(repeats + 1):
        t = time.perf_counter()
        completion = completer.complete(points_W, X_WC[:3, :3], n_samples=samples, seed=i)
        completion_meshes(completion, points_W)
        total = time.perf_counter() - t
        if i:  # the first call warms up oneDNN kernels
            runs.append({"total_s": round(total, 3), **{k: round(v, 3) for k, v in completion.timings.items()}})
    return runs


def _paper_forward_s(samples: int) -> float:
    """Seconds of one ``samples``-sample forward pass of the paper's configuration, after a warm-up."""
    import torch

    from usn_drake.completion.networks import PAPER_USN, USN, set_mc_dropout

    paper = set_mc_dropout(USN(PAPER_USN), True)
    x = torch.zeros(samples, 1, 40, 40, 40)
    with torch.no_grad():
        paper(x)
        t = time.perf_counter()
        paper(x)
        return time.perf_counter() - t


def _training_step_s(model) -> float:
    """The fastest of three training steps of ``model`` on a batch of 32 random grids (s)."""
    import torch

    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    xb = (torch.rand(32, 1, 40, 40, 40) > 0.9).float()
    times = []
    for _ in range(3):
        t = time.perf_counter()
        loss = torch.nn.functional.binary_cross_entropy(model(xb).clamp(1e-6, 1 - 1e-6), xb)
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t)
    return min(times)
