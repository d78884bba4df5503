"""Beyond the paper: does USN's per-voxel variance say where its mean shape is wrong?

Per example (the ``jaccard`` items): the USN samples' per-voxel variance
against the voxels the thresholded mean gets wrong, as an AUROC over all voxels
and over the voxels near the predicted or true shape (``shape_metrics``), and
the counts of a reliability diagram: near-shape voxels binned by variance
(error rate per bin), and by mean probability (true occupancy per bin: the
mean's calibration).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from usn_drake.experiments.completion_items import CompletionItemsConfig, items, network, render  # noqa: F401

UncertaintyConfig = CompletionItemsConfig
VARIANCE_BINS = np.linspace(0.0, 0.25, 11)       # a probability's variance is at most 1/4
PROBABILITY_BINS = np.linspace(0.0, 1.0, 11)


def uncertainty_item(params: dict[str, Any]) -> dict[str, Any]:
    from usn_drake.app.completion_eval import network_forward, object_group
    from usn_drake.geometry.shape_metrics import grid_jaccard, near_shape_mask, variance_error_auroc

    cfg = params["config"]
    _, ex = render(params)
    probs = network_forward(network("usn", cfg["usn_checkpoint"]), ex.inputs, cfg["samples"], params["dropout_seed"])
    mean, var = probs.mean(axis=0), probs.var(axis=0)
    wrong = (mean >= 0.5) != ex.targets
    near = near_shape_mask(mean, ex.targets)
    vb = np.clip(np.digitize(var[near], VARIANCE_BINS) - 1, 0, len(VARIANCE_BINS) - 2)
    pb = np.clip(np.digitize(mean[near], PROBABILITY_BINS) - 1, 0, len(PROBABILITY_BINS) - 2)
    nb = len(VARIANCE_BINS) - 1
    return {**{k: params[k] for k in ("split", "index", "object", "view", "view_seed", "dropout_seed")},
            "group": object_group(params["object"]), "samples": int(len(probs)),
            "usn_grid_jaccard": grid_jaccard(mean, ex.targets),
            "auroc": variance_error_auroc(var, wrong), "auroc_near": variance_error_auroc(var, wrong, near),
            "wrong_voxels": int(wrong.sum()), "mean_variance_near": float(var[near].mean()),
            "mean_variance_wrong": float(var[wrong].mean()) if wrong.any() else None,
            "var_bin_count": np.bincount(vb, minlength=nb).tolist(),
            "var_bin_wrong": np.bincount(vb, weights=wrong[near], minlength=nb).astype(int).tolist(),
            "prob_bin_count": np.bincount(pb, minlength=nb).tolist(),
            "prob_bin_occupied": np.bincount(pb, weights=ex.targets[near], minlength=nb).astype(int).tolist()}


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    splits = list(dict.fromkeys(r["split"] for r in rows))
    out = {}
    for s in splits:
        rs = [r for r in rows if r["split"] == s]
        sums = {k: np.sum([r[k] for r in rs], axis=0) for k in ("var_bin_count", "var_bin_wrong", "prob_bin_count",
                                                                "prob_bin_occupied")}
        with np.errstate(invalid="ignore", divide="ignore"):
            err = sums["var_bin_wrong"] / sums["var_bin_count"]
            occ = sums["prob_bin_occupied"] / sums["prob_bin_count"]
        out[s] = {"examples": len(rs), "auroc": float(np.nanmean([r["auroc"] for r in rs])),
                  "auroc_near": float(np.nanmean([r["auroc_near"] for r in rs])),
                  "usn_grid_jaccard": float(np.mean([r["usn_grid_jaccard"] for r in rs])),
                  "mean_variance_near": float(np.mean([r["mean_variance_near"] for r in rs])),
                  "error_rate_by_variance": [None if not np.isfinite(x) else float(x) for x in err],
                  "voxels_by_variance": sums["var_bin_count"].astype(int).tolist(),
                  "occupancy_by_probability": [None if not np.isfinite(x) else float(x) for x in occ],
                  "voxels_by_probability": sums["prob_bin_count"].astype(int).tolist()}
    return {"examples": len(rows), "splits": out, "variance_bins": VARIANCE_BINS.tolist(),
            "probability_bins": PROBABILITY_BINS.tolist()}


def write_outputs(out: Path, rows: list[dict[str, Any]], summary: dict[str, Any]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from usn_drake.experiments.report import markdown_table, save_figure, write_csv
    from usn_drake.fileio import write_atomically

    write_csv(out / "rows.csv", rows)
    if not rows:
        return ["rows.csv"]
    s = summary["splits"]
    md = ["## Uncertainty: does USN's per-voxel variance flag its wrong voxels?", "",
          markdown_table(["split", "examples", "AUROC (all voxels)", "AUROC (near the shapes)", "USN grid Jaccard",
                          "mean variance (near)"],
                         [[k, v["examples"], v["auroc"], v["auroc_near"], v["usn_grid_jaccard"],
                           v["mean_variance_near"]] for k, v in s.items()], digits=3), "",
          "Error rate of near-shape voxels by variance bin (reliability):", "",
          markdown_table(["variance bin"] + list(s),
                         [[f"{lo:.3f}–{hi:.3f}"] + [f"{s[k]['error_rate_by_variance'][i]:.3f} "
                                                    f"(n={s[k]['voxels_by_variance'][i]})"
                                                    if s[k]["error_rate_by_variance"][i] is not None else "–"
                                                    for k in s]
                          for i, (lo, hi) in enumerate(zip(summary["variance_bins"][:-1],
                                                           summary["variance_bins"][1:]))]), ""]
    write_atomically(out / "table.md", "\n".join(md) + "\n")
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    vc = 0.5 * (np.array(summary["variance_bins"][:-1]) + np.array(summary["variance_bins"][1:]))
    pc = 0.5 * (np.array(summary["probability_bins"][:-1]) + np.array(summary["probability_bins"][1:]))
    for k, v in s.items():
        axes[0].plot(vc, [np.nan if x is None else x for x in v["error_rate_by_variance"]], "o-", label=k)
        axes[1].plot(pc, [np.nan if x is None else x for x in v["occupancy_by_probability"]], "o-", label=k)
    axes[0].set(xlabel="per-voxel variance of the samples", ylabel="fraction of voxels the mean gets wrong",
                title="variance vs error (near-shape voxels)")
    axes[1].plot([0, 1], [0, 1], "k--", lw=0.8)
    axes[1].set(xlabel="mean probability", ylabel="fraction truly occupied", title="reliability of the mean")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    save_figure(out / "reliability.png", fig)
    return ["rows.csv", "table.md", "reliability.png"]
