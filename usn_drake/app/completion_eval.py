"""The completion quality tables: grid and mesh Jaccard of VA, SN and USN, the
visible-hull baseline, per group and family, and the variance–error AUROC.

Two passes. The grid table runs ``evaluate_split`` on each split's first
``limit`` evenly spaced examples. The holdout-model pass goes example by
example over the same ``limit`` subset of the holdout models (the objects
never trained on): it re-renders each example's partial view from the
dataset's job list (the views are a pure function of the spec, and the stored
input grid is checked against it), meshes every completion with the observed
points merged in (on the upsampled grid; the paper merges 40^3 voxels), and scores it against the true mesh. The
baseline is the convex hull of the same visible points. ``compare_usn`` runs a
second USN checkpoint through the very same examples and sampling seeds, so
two checkpoints are compared in one run.
"""

from __future__ import annotations

import json
import time
from dataclasses import fields
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from usn_drake.completion.checkpoints import load_checkpoint
from usn_drake.completion.networks import set_mc_dropout
from usn_drake.completion.training import evaluate_split
from usn_drake.data import catalog
from usn_drake.data.dataset import (
    DatasetError,
    DatasetSpec,
    check_mesh_files_unchanged,
    jobs_for,
    load_split,
    make_example,
    read_manifest,
)
from usn_drake.geometry.shape_metrics import (
    completion_mesh,
    grid_jaccard,
    mesh_jaccard,
    near_shape_mask,
    variance_error_auroc,
    visible_hull_mesh,
)

SPLIT_ORDER = ("train", "holdout_view", "holdout_model")
GROUPS = ("ycb", "seen_family", "unseen_family", "own_mesh")


def object_group(name: str) -> str:
    """'ycb', 'seen_family' (a new seed of a training family), 'unseen_family' (holdout-only
    family) or 'own_mesh' (the user's mesh file)."""
    from usn_drake.data.procedural import HOLDOUT_FAMILIES, parse_procedural_name

    source = catalog.object_source(name)
    if source != "procedural":
        return "own_mesh" if source == "mesh" else "ycb"
    return "unseen_family" if parse_procedural_name(name).family in HOLDOUT_FAMILIES else "seen_family"


def object_family(name: str) -> str:
    """A procedural object's family; 'ycb' for YCB objects, 'own_mesh' for the user's mesh files."""
    from usn_drake.data.procedural import parse_procedural_name

    source = catalog.object_source(name)
    return parse_procedural_name(name).family if source == "procedural" else "own_mesh" if source == "mesh" else "ycb"


def holdout_groups(names: list[str]) -> dict[str, np.ndarray]:
    """Example indices by group (YCB objects, new seeds of training families, unseen families)."""
    labels = np.array([object_group(n) for n in names])
    return {g: np.flatnonzero(labels == g) for g in GROUPS if (labels == g).any()}


def evenly_spaced(n_total: int, limit: int | None) -> np.ndarray:
    """``limit`` evenly spaced indices of ``range(n_total)`` (all of them when ``limit`` is None)."""
    n = n_total if limit is None else min(limit, n_total)
    return np.linspace(0, n_total - 1, n).astype(int) if n < n_total else np.arange(n_total)


def dataset_spec(data: Path) -> DatasetSpec:
    """The spec a dataset was made with (from its dataset.json)."""
    path = Path(data) / "dataset.json"
    try:
        spec = json.loads(path.read_text())["spec"]
    except FileNotFoundError:
        raise DatasetError(f"{data}: no dataset.json (make one with `usn-drake data make`)") from None
    except (KeyError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: unreadable dataset spec ({exc})") from None
    known = {f.name for f in fields(DatasetSpec)}
    unknown = set(spec) - known
    if unknown:
        raise DatasetError(f"{path}: spec keys {sorted(unknown)} unknown to this code")
    # Views are re-rendered from the objects: a user's mesh file must still be the one they came from.
    check_mesh_files_unchanged(Path(data), read_manifest(Path(data)))
    return DatasetSpec(**spec)


def set_test_dropout(model: torch.nn.Module, rate: float | None) -> None:
    """Set every dropout layer's rate (None: leave the trained rate)."""
    if rate is None:
        return
    for m in model.modules():
        if isinstance(m, torch.nn.Dropout):
            m.p = float(rate)


@torch.no_grad()
def network_forward(model, grid: np.ndarray, samples: int, seed: int) -> np.ndarray:
    """samples x n^3 probabilities (MC-dropout when samples > 0, else one deterministic pass)."""
    set_mc_dropout(model, samples > 0)
    x = torch.from_numpy(grid.astype(np.float32))[None, None]
    n = max(samples, 1)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        out = model(x.expand(n, *x.shape[1:]).contiguous(memory_format=torch.channels_last_3d))
    return out[:, 0].numpy()


def evaluate_holdout_models(data: Path, models: dict[str, tuple[torch.nn.Module, int]], limit: int | None,
                            seed: int = 0, meshes: bool = True, progress: bool = True) -> dict:
    """Per-example metrics on the holdout-model split, aggregated by group, family and object.

    ``models``: label -> (network, MC samples; 0 = deterministic). For every MC
    model the variance–error AUROC is scored on all voxels and on the voxels
    near the predicted or true shape (``near_shape_mask``)."""
    split = load_split(data, "holdout_model")
    spec = dataset_spec(data)
    jobs = jobs_for(spec, "holdout_model")
    if len(jobs) != len(split):
        raise DatasetError(f"{data}: holdout_model holds {len(split)} examples, its spec makes {len(jobs)}")
    index = evenly_spaced(len(split), limit)
    records = []
    for i in tqdm(index, desc="holdout models", unit="ex", disable=not progress):
        job = jobs[i]
        truth = catalog.load_object(job.object_name)
        ex = make_example(truth, np.random.default_rng(job.seed), spec)
        stored = split.unpack("inputs", int(i))
        if not np.array_equal(ex.inputs, stored):
            raise DatasetError(f"{data}: holdout_model example {i} ({job.object_name}) does not re-render "
                               "to its stored input; the dataset was made by other code")
        target = split.unpack("targets", int(i))
        rec = {"index": int(i), "object": job.object_name, "group": object_group(job.object_name),
               "family": object_family(job.object_name), "points": int(len(ex.points_W))}
        if meshes:
            rec["hull_mesh_jaccard"] = mesh_jaccard(visible_hull_mesh(ex.points_W), truth)
        for label, (model, n) in models.items():
            probs = network_forward(model, stored, n, seed + int(i))
            mean = probs.mean(axis=0)
            rec[f"{label}_grid_jaccard"] = grid_jaccard(mean, target)
            if meshes:
                rec[f"{label}_mesh_jaccard"] = mesh_jaccard(completion_mesh(mean, ex.frame, ex.points_W), truth)
            if n > 1:
                var = probs.var(axis=0)
                wrong = (mean >= 0.5) != target
                rec[f"{label}_auroc"] = variance_error_auroc(var, wrong)
                rec[f"{label}_auroc_near"] = variance_error_auroc(var, wrong, near_shape_mask(mean, target))
                rec[f"{label}_mean_variance"] = float(var.mean())
                rec[f"{label}_wrong_variance"] = float(var[wrong].mean()) if wrong.any() else float("nan")
        records.append(rec)
    metrics = [k for k in records[0] if k.endswith(("_jaccard", "_auroc", "_auroc_near", "_variance"))]

    def summarise(recs: list[dict]) -> dict:
        out = {"examples": len(recs)}
        for k in metrics:
            vals = np.array([r[k] for r in recs], dtype=float)
            out[k] = float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")
        return out

    by = lambda key: {v: summarise([r for r in records if r[key] == v])  # noqa: E731
                      for v in dict.fromkeys(r[key] for r in records)}
    objects = by("object")
    result = {"examples": len(records), "all": summarise(records), "groups": by("group"),
              "families": by("family"), "objects": objects, "records": records}
    if meshes:
        # Share of objects (views averaged) where each method's mesh is at least as good as the hull's.
        result["at_or_above_hull"] = {}
        for label in models:
            key = f"{label}_mesh_jaccard"
            ok = [o[key] >= o["hull_mesh_jaccard"] for o in objects.values()]
            result["at_or_above_hull"][label] = {"objects": len(ok), "fraction": float(np.mean(ok))}
    return result


def evaluate_completion(data: Path, usn_checkpoint: Path, va_checkpoint: Path | None, samples: int = 10,
                        limit: int | None = 512, threads: int | None = None, compare_usn: Path | None = None,
                        meshes: bool = True, test_dropout: float | None = None, seed: int = 0,
                        progress: bool = True, grid_limit: int | None = -1) -> dict:
    """Grid Jaccard (40^3, threshold 0.5, camera-aligned frame) per method and split, and the
    holdout-model pass (mesh Jaccard, hull baseline, groups, families, AUROC) on the same
    ``limit`` examples (evenly spaced; None: all).

    USN is the mean of ``samples`` MC-dropout samples; SN the same weights with
    dropout off; VA deterministic. ``compare_usn``: a second USN checkpoint,
    reported as ``usn_compare`` / ``sn_compare``. ``test_dropout`` overrides the
    checkpoints' dropout rate at test time. ``grid_limit``: examples of the train and
    holdout-view grid table (default: ``limit``; None: all)."""
    grid_limit = limit if grid_limit == -1 else grid_limit
    if threads:
        torch.set_num_threads(threads)
    device = torch.device("cpu")
    usn, _ = load_checkpoint(usn_checkpoint, expect_kind="usn")
    set_test_dropout(usn, test_dropout)
    methods = {"sn": (usn, 0), "usn": (usn, samples)}
    if compare_usn is not None:
        other, _ = load_checkpoint(compare_usn, expect_kind="usn")
        set_test_dropout(other, test_dropout)
        methods.update({"sn_compare": (other, 0), "usn_compare": (other, samples)})
    if va_checkpoint is not None:
        va, _ = load_checkpoint(va_checkpoint, expect_kind="va")
        methods = {"va": (va, 0), **methods}
    table, groups, t0 = {}, {}, time.perf_counter()
    for split in SPLIT_ORDER[:2]:
        data_split = load_split(data, split)
        for name, (model, n) in methods.items():
            table.setdefault(name, {})[split] = evaluate_split(model, data_split, device, limit=grid_limit,
                                                               samples=n, seed=seed)
    holdout = evaluate_holdout_models(data, methods, limit, seed=seed, meshes=meshes, progress=progress)
    for name in methods:
        key = f"{name}_grid_jaccard"
        table[name]["holdout_model"] = {"jaccard": holdout["all"][key], "examples": holdout["examples"]}
        groups[name] = {g: {"jaccard": v[key], "examples": v["examples"]} for g, v in holdout["groups"].items()}
    return {"data": str(data), "usn_checkpoint": str(usn_checkpoint),
            "compare_usn_checkpoint": str(compare_usn) if compare_usn else None,
            "va_checkpoint": str(va_checkpoint) if va_checkpoint else None, "usn_samples": samples,
            "test_dropout": test_dropout, "examples_per_split": limit, "grid_examples_per_split": grid_limit,
            "metric": "grid Jaccard, 40^3 camera-aligned, threshold 0.5; mesh Jaccard: 40^3 world-aligned box "
                      "around both meshes, completions meshed with the observed points merged",
            "table": table, "holdout_model_groups": groups, "holdout_model": holdout,
            "wall_s": round(time.perf_counter() - t0, 1)}


LABELS = {"va": "VA (Varley)", "sn": "SN (dropout off)", "usn": "USN (mean of {n})",
          "sn_compare": "SN, compared checkpoint", "usn_compare": "USN (mean of {n}), compared checkpoint"}


def table_markdown(result: dict) -> str:
    """The grid table, then (when present) the holdout-model mesh table and the AUROC lines."""
    found = result.get("holdout_model_groups", {}).values()
    groups = [k for k in GROUPS if k != "own_mesh" or any(k in g for g in found)]   # own meshes: when there are some
    head = list(SPLIT_ORDER) + [f"holdout_model: {g}" for g in groups]
    rows = ["Grid Jaccard", "", "| method | " + " | ".join(head) + " |", "|---|" + "---|" * len(head)]
    for name, splits in result["table"].items():
        label = LABELS[name].format(n=result["usn_samples"])
        g = result.get("holdout_model_groups", {}).get(name, {})
        cells = [f"{splits[s]['jaccard']:.3f}" for s in SPLIT_ORDER]
        cells += [f"{g[k]['jaccard']:.3f} (n={g[k]['examples']})" if k in g else "-" for k in groups]
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    holdout = result.get("holdout_model")
    if holdout and "hull_mesh_jaccard" in holdout["all"]:
        rows += ["", "Mesh Jaccard on holdout models (observed points merged), by group and family", ""]
        cols = ["all"] + list(holdout["groups"]) + sorted(set(holdout["families"]) - set(holdout["groups"]))
        stats = {"all": holdout["all"], **holdout["groups"], **holdout["families"]}
        rows += ["| method | " + " | ".join(f"{c} (n={stats[c]['examples']})" for c in cols) + " |",
                 "|---|" + "---|" * len(cols)]
        names = ["hull"] + [m for m in result["table"] if f"{m}_mesh_jaccard" in holdout["all"]]
        for name in names:
            key = f"{name}_mesh_jaccard"
            label = "visible hull" if name == "hull" else LABELS[name].format(n=result["usn_samples"])
            rows.append(f"| {label} | " + " | ".join(f"{stats[c][key]:.3f}" for c in cols) + " |")
        rows.append("")
        for name, v in holdout.get("at_or_above_hull", {}).items():
            rows.append(f"- {name}: at or above the visible hull on {v['fraction']:.1%} of {v['objects']} object{'s' if v['objects'] != 1 else ''}")
    if holdout:
        for name in result["table"]:
            if f"{name}_auroc" in holdout["all"]:
                a = holdout["all"]
                rows.append(f"- {name}: variance-error AUROC {a[f'{name}_auroc']:.3f} (all voxels), "
                            f"{a[f'{name}_auroc_near']:.3f} (near the shapes); mean variance "
                            f"{a[f'{name}_mean_variance']:.5f}, on wrong voxels {a[f'{name}_wrong_variance']:.4f}")
    return "\n".join(rows)


def dropout_sweep(data: Path, checkpoint: Path, rates: list[float], limit: int = 48, samples: int = 10,
                  seed: int = 0, progress: bool = True) -> dict:
    """Grid Jaccard of the MC mean and the variance–error AUROC for several test-time dropout
    rates, on ``limit`` evenly spaced holdout-model examples (no meshes: quick)."""
    model, _ = load_checkpoint(checkpoint, expect_kind="usn")
    out = {}
    for rate in rates:
        set_test_dropout(model, rate)
        res = evaluate_holdout_models(data, {"usn": (model, samples)}, limit, seed=seed, meshes=False,
                                      progress=progress)
        out[str(rate)] = {k: v for k, v in res["all"].items()}
    return {"checkpoint": str(checkpoint), "samples": samples, "examples": limit, "rates": out}
