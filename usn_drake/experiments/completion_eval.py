"""The completion quality table: Jaccard of VA, SN and USN on the three splits."""

from __future__ import annotations

import time
from pathlib import Path

import torch

from usn_drake.completion.checkpoints import load_checkpoint
from usn_drake.completion.training import evaluate_split
from usn_drake.data.dataset import load_split

SPLIT_ORDER = ("train", "holdout_view", "holdout_model")


def evaluate_completion(data: Path, usn_checkpoint: Path, va_checkpoint: Path | None, samples: int = 10,
                        limit: int | None = 512, threads: int | None = None) -> dict:
    """Grid Jaccard (40^3, threshold 0.5, in the camera-aligned frame) per method and split.

    USN is the mean of ``samples`` MC-dropout samples; SN the same weights with
    dropout off; VA deterministic. ``limit`` examples per split, evenly spaced."""
    if threads:
        torch.set_num_threads(threads)
    device = torch.device("cpu")
    usn, _ = load_checkpoint(usn_checkpoint, expect_kind="usn")
    methods = {"sn": (usn, 0), "usn": (usn, samples)}
    if va_checkpoint is not None:
        va, _ = load_checkpoint(va_checkpoint, expect_kind="va")
        methods = {"va": (va, 0), **methods}
    table, t0 = {}, time.perf_counter()
    for split in SPLIT_ORDER:
        data_split = load_split(data, split)
        for name, (model, n) in methods.items():
            table.setdefault(name, {})[split] = evaluate_split(model, data_split, device, limit=limit, samples=n)
    return {"data": str(data), "usn_checkpoint": str(usn_checkpoint),
            "va_checkpoint": str(va_checkpoint) if va_checkpoint else None, "usn_samples": samples,
            "examples_per_split": limit, "metric": "grid Jaccard, 40^3 camera-aligned, threshold 0.5",
            "table": table, "wall_s": round(time.perf_counter() - t0, 1)}


def table_markdown(result: dict) -> str:
    rows = ["| method | " + " | ".join(SPLIT_ORDER) + " |", "|---|" + "---|" * len(SPLIT_ORDER)]
    for name, splits in result["table"].items():
        label = {"va": "VA (Varley)", "sn": "SN (dropout off)", "usn": f"USN (mean of {result['usn_samples']})"}[name]
        rows.append(f"| {label} | " + " | ".join(f"{splits[s]['jaccard']:.3f}" for s in SPLIT_ORDER) + " |")
    return "\n".join(rows)
