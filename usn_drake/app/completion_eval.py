"""The completion quality table: Jaccard of VA, SN and USN on the three splits."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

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
    table, groups, t0 = {}, {}, time.perf_counter()
    for split in SPLIT_ORDER:
        data_split = load_split(data, split)
        for name, (model, n) in methods.items():
            table.setdefault(name, {})[split] = evaluate_split(model, data_split, device, limit=limit, samples=n)
        if split == "holdout_model":
            for group, idx in holdout_groups(data_split.object_names).items():
                for name, (model, n) in methods.items():
                    groups.setdefault(name, {})[group] = evaluate_split(model, data_split, device, limit=None,
                                                                        samples=n, indices=idx)
    return {"data": str(data), "usn_checkpoint": str(usn_checkpoint),
            "va_checkpoint": str(va_checkpoint) if va_checkpoint else None, "usn_samples": samples,
            "examples_per_split": limit, "metric": "grid Jaccard, 40^3 camera-aligned, threshold 0.5",
            "table": table, "holdout_model_groups": groups, "wall_s": round(time.perf_counter() - t0, 1)}


def holdout_groups(names: list[str]) -> dict[str, np.ndarray]:
    """Holdout-model examples by kind: YCB objects, new seeds of training families, unseen families."""
    from usn_drake.data.procedural import HOLDOUT_FAMILIES, parse_procedural_name

    def group(name: str) -> str:
        if not name.startswith("proc_"):
            return "ycb"
        return "unseen_family" if parse_procedural_name(name).family in HOLDOUT_FAMILIES else "seen_family"

    labels = np.array([group(n) for n in names])
    return {g: np.flatnonzero(labels == g) for g in ("ycb", "seen_family", "unseen_family") if (labels == g).any()}


def table_markdown(result: dict) -> str:
    groups = ("ycb", "seen_family", "unseen_family")
    head = list(SPLIT_ORDER) + [f"holdout_model: {g}" for g in groups]
    rows = ["| method | " + " | ".join(head) + " |", "|---|" + "---|" * len(head)]
    for name, splits in result["table"].items():
        label = {"va": "VA (Varley)", "sn": "SN (dropout off)", "usn": f"USN (mean of {result['usn_samples']})"}[name]
        g = result.get("holdout_model_groups", {}).get(name, {})
        cells = [f"{splits[s]['jaccard']:.3f}" for s in SPLIT_ORDER]
        cells += [f"{g[k]['jaccard']:.3f} (n={g[k]['examples']})" if k in g else "-" for k in groups]
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(rows)
