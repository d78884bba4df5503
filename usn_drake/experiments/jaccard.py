"""E1, reconstruction (the paper's Table I): Jaccard of VA, SN and USN on three splits, grids and meshes.

Per example: the 40^3 grid Jaccard in the completion's frame, and the paper's
mesh-level Jaccard (the completion meshed with the observed points merged in,
against the true mesh, voxelized together at 40^3), plus the trivial baseline,
the convex hull of the visible points. USN is the mean of its MC-dropout
samples. The metrics are ``usn_drake.geometry.shape_metrics``'s.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from usn_drake.experiments.completion_items import CompletionItemsConfig, items, network, render  # noqa: F401

JaccardConfig = CompletionItemsConfig
METHODS = ("va", "sn", "usn")


def jaccard_item(params: dict[str, Any]) -> dict[str, Any]:
    from usn_drake.app.completion_eval import network_forward, object_family, object_group
    from usn_drake.geometry.shape_metrics import completion_mesh, grid_jaccard, mesh_jaccard, visible_hull_mesh

    cfg = params["config"]
    truth, ex = render(params)
    row = {k: params[k] for k in ("split", "index", "object", "view", "view_seed", "dropout_seed")}
    row.update(group=object_group(params["object"]), family=object_family(params["object"]),
               points=int(len(ex.points_W)),
               hull_mesh_jaccard=mesh_jaccard(visible_hull_mesh(ex.points_W), truth))
    models = {"va": (network("va", cfg["va_checkpoint"]), 0), "sn": (network("usn", cfg["usn_checkpoint"]), 0),
              "usn": (network("usn", cfg["usn_checkpoint"]), cfg["samples"])}
    for label, (model, n) in models.items():
        mean = network_forward(model, ex.inputs, n, params["dropout_seed"]).mean(axis=0)
        row[f"{label}_grid_jaccard"] = grid_jaccard(mean, ex.targets)
        row[f"{label}_mesh_jaccard"] = mesh_jaccard(completion_mesh(mean, ex.frame, ex.points_W), truth)
    return row


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    from usn_drake.experiments.stats import wilcoxon_greater

    cols = [f"{m}_{k}" for m in METHODS for k in ("grid_jaccard", "mesh_jaccard")] + ["hull_mesh_jaccard"]

    def mean_of(rs):
        return {"examples": len(rs), **{c: float(np.mean([r[c] for r in rs])) for c in cols}} if rs else {}

    splits = list(dict.fromkeys(r["split"] for r in rows))
    table = {s: mean_of([r for r in rows if r["split"] == s]) for s in splits}
    families = {}
    for s in splits:
        for fam in dict.fromkeys(r["family"] for r in rows if r["split"] == s):
            families[f"{s}/{fam}"] = mean_of([r for r in rows if r["split"] == s and r["family"] == fam])
    tests = []
    for s in splits:
        rs = [r for r in rows if r["split"] == s]
        for kind in ("grid_jaccard", "mesh_jaccard"):
            for base in ("sn", "va"):
                tests.append({"split": s, "metric": kind, "a": "usn", "b": base,
                              **wilcoxon_greater(np.array([r[f"usn_{kind}"] for r in rs]),
                                                 np.array([r[f"{base}_{kind}"] for r in rs])).as_dict()})
    return {"examples": len(rows), "table": table, "families": families, "tests": tests}


def write_outputs(out: Path, rows: list[dict[str, Any]], summary: dict[str, Any]) -> list[str]:
    from usn_drake.experiments.report import grouped_bars, markdown_table, write_csv
    from usn_drake.fileio import write_atomically

    write_csv(out / "rows.csv", rows)
    if not rows:
        return ["rows.csv"]
    t = summary["table"]
    splits = list(t)
    head = ["method"] + [f"{s} ({t[s]['examples']})" for s in splits]
    grid = [[m.upper()] + [t[s][f"{m}_grid_jaccard"] for s in splits] for m in METHODS]
    mesh = [[m.upper()] + [t[s][f"{m}_mesh_jaccard"] for s in splits] for m in METHODS]
    mesh.append(["visible hull"] + [t[s]["hull_mesh_jaccard"] for s in splits])
    fam = summary["families"]
    md = ["## E1: Jaccard (Table I)", "", "Grid Jaccard (40³, the completion's frame, threshold 0.5):", "",
          markdown_table(head, grid, digits=3), "",
          "Mesh Jaccard (observed points merged; 40³ common box), with the visible-hull baseline:", "",
          markdown_table(head, mesh, digits=3), "", "Per object family (mesh Jaccard):", "",
          markdown_table(["split/family", "examples", "VA", "SN", "USN", "hull"],
                         [[k, v["examples"], v["va_mesh_jaccard"], v["sn_mesh_jaccard"], v["usn_mesh_jaccard"],
                           v["hull_mesh_jaccard"]] for k, v in fam.items()], digits=3), "",
          "One-sided Wilcoxon signed-rank tests, USN > other:", "",
          markdown_table(["split", "metric", "test", "pairs (nonzero)", "mean difference", "p"],
                         [[x["split"], x["metric"], f"usn > {x['b']}", f"{x['n']} ({x['nonzero']})",
                           x["mean_difference"], x["p"]] for x in summary["tests"]]), ""]
    write_atomically(out / "table.md", "\n".join(md) + "\n")
    grouped_bars(out / "jaccard.png", splits,
                 {**{f"{m.upper()} mesh": [t[s][f"{m}_mesh_jaccard"] for s in splits] for m in METHODS},
                  "visible hull": [t[s]["hull_mesh_jaccard"] for s in splits]},
                 "mean mesh Jaccard", "E1: reconstruction per split")
    return ["rows.csv", "table.md", "jaccard.png"]
