"""The fidelity benchmark's figures: the summaries over poses, the hold ladder, one pose's JSON
row, and how often each kind of disagreement appears."""

from __future__ import annotations

import numpy as np

from usn_drake.benchmarks.fidelity.comparison import PoseComparison
from usn_drake.benchmarks.fidelity.settings import (
    HAND_PARTS,
    HOLD_LOADS,
    JOINT_NAMES,
    PUSHED_AWAY,
    SINK_REPORTED,
    TORSION_RADII,
)
from usn_drake.grasping.closure import LINKS
from usn_drake.grasping.hand_model import FINGERS


def summary(rows: list[PoseComparison], hold_loads: tuple[float, ...] = HOLD_LOADS) -> dict:
    if not rows:
        return {"poses": 0}
    err = np.concatenate([r.joint_error_deg for r in rows])
    both = [r.joint_error_deg[2 * i:2 * i + 2] for r in rows for i, f in enumerate(FINGERS)
            if (r.planner_touching[f"f{f}_proximal"] or r.planner_touching[f"f{f}_distal"])
            and (r.drake.touching[f"f{f}_proximal"] or r.drake.touching[f"f{f}_distal"])]
    first = np.concatenate([r.first_touch_error_deg for r in rows])
    first = first[np.isfinite(first)]
    links = np.stack([r.links_agree for r in rows])
    settled = np.stack([r.links_agree_settled for r in rows])
    planner_c = np.array([r.planner_closure for r in rows])
    held = np.array([bool(r.drake.held) for r in rows])
    return {
        "poses": len(rows),
        "median_joint_error_deg": round(float(np.median(err)), 2),
        "mean_joint_error_deg": round(float(err.mean()), 2),
        "median_joint_error_deg_fingers_touching_in_both": round(float(np.median(np.concatenate(both))), 2)
        if both else None,
        # Drake's fingers squeeze on after they touch: the angles when each finger first touched
        # separate where the planner puts the contact from how far the driver then pushes.
        "median_joint_error_deg_at_drake_first_touch": round(float(np.median(first)), 2) if len(first) else None,
        "link_agreement": round(float(links.mean()), 3),
        "link_agreement_per_link": {l: round(float(links[:, i].mean()), 3) for i, l in enumerate(LINKS)},
        "link_agreement_settled": round(float(settled.mean()), 3),
        "link_agreement_settled_per_link": {l: round(float(settled[:, i].mean()), 3) for i, l in enumerate(LINKS)},
        # Of the poses the planner calls force closure, the share Drake holds (what ranking relies on).
        "drake_holds_when_planner_closes": round(float(held[planner_c].mean()), 3) if planner_c.any() else None,
        "closure_agreement": round(float((planner_c == held).mean()), 3),
        # The same verdict from the hold test's own six loads, the planner's contacts as point
        # contacts (0 mm: no twist resisted) and as soft fingers of each radius.
        "hold_agreement_by_torsion_radius_mm": {
            f"{1000 * radius:g}": round(float(np.mean([r.planner_holds_with_torsion[radius] == bool(r.drake.held)
                                                       for r in rows])), 3)
            for radius in (0.0,) + TORSION_RADII if all(radius in r.planner_holds_with_torsion for r in rows)},
        # Force closure itself with soft-finger contacts (epsilon > 0 of the soft wrench space).
        "closure_agreement_by_torsion_radius_mm": {
            f"{1000 * radius:g}": round(float(np.mean([r.planner_closes_with_torsion[radius] == bool(r.drake.held)
                                                       for r in rows])), 3)
            for radius in (0.0,) + TORSION_RADII if all(radius in r.planner_closes_with_torsion for r in rows)},
        "closure_confusion": {"planner_yes_drake_held": int((planner_c & held).sum()),
                              "planner_yes_drake_dropped": int((planner_c & ~held).sum()),
                              "planner_no_drake_held": int((~planner_c & held).sum()),
                              "planner_no_drake_dropped": int((~planner_c & ~held).sum())},
        **({"hold_ladder": hold_ladder(rows, hold_loads)} if len(hold_loads) > 1 else {}),
        "pushed_away_fraction": round(float(np.mean([r.drake.pushed > PUSHED_AWAY for r in rows])), 3),
        "median_released_shift_mm": round(1000 * float(np.median([r.drake.released_shift for r in rows])), 2),
        "palm_sinks_fraction": round(float(np.mean([r.sink_open.get("palm", 0) > SINK_REPORTED for r in rows])), 3),
        "knuckle_touch_fraction": round(float(np.mean([r.drake.touching["f1_knuckle"] or r.drake.touching["f2_knuckle"]
                                                       for r in rows])), 3),
    }


def hold_ladder(rows: list[PoseComparison], loads: tuple[float, ...]) -> dict:
    """How the planner's epsilon predicts the load each grasp holds in Drake: per load, the share
    held, the agreement of force closure (epsilon > 0) with "held", and the AUROC of epsilon
    itself for it (0.5: no better than chance; undefined when every grasp or none holds); and the
    Spearman correlation of epsilon with the largest load held."""
    from scipy.stats import mannwhitneyu, spearmanr

    eps = np.array([r.planner_epsilon for r in rows])
    best = np.array([r.drake.max_load_held for r in rows])
    per_load = {}
    for g in loads:
        held = best >= g   # a pose stopped below g did not hold g
        auroc = None
        if 0 < held.sum() < len(held):
            u = mannwhitneyu(eps[held], eps[~held], alternative="two-sided").statistic
            auroc = round(float(u / (held.sum() * (~held).sum())), 3)
        per_load[f"{g:g}"] = {"held_fraction": round(float(held.mean()), 3),
                              "closure_agreement": round(float(((eps > 0) == held).mean()), 3),
                              "epsilon_auroc": auroc}
    rho = spearmanr(eps, best).statistic if np.ptp(best) > 0 and np.ptp(eps) > 0 else float("nan")
    return {"per_load_g": per_load,
            "epsilon_vs_max_load_spearman": None if not np.isfinite(rho) else round(float(rho), 3),
            "median_max_load_g": {"planner_closes": float(np.median(best[eps > 0])) if (eps > 0).any() else None,
                                  "planner_open": float(np.median(best[eps <= 0])) if (eps <= 0).any() else None}}


def row_json(r: PoseComparison) -> dict:
    return {"object": r.object, "candidate": r.candidate, "spread": round(r.spread, 4),
            "joint_error_deg": dict(zip(JOINT_NAMES, np.round(r.joint_error_deg, 1).tolist())),
            "planner_joints_deg": np.round(np.rad2deg(r.planner_joints), 1).tolist(),
            "drake_joints_deg": np.round(np.rad2deg(r.drake_joints), 1).tolist(),
            "drake_first_touch_deg": [None if not np.isfinite(v) else round(float(v), 1)
                                      for v in np.rad2deg(r.drake.first_touch)],
            "planner_links": [l for l in LINKS if r.planner_touching[l]],
            "drake_links": [p for p in HAND_PARTS if r.drake.touching[p]],
            "drake_links_settled": None if r.drake.touching_settled is None else
            [p for p in HAND_PARTS if r.drake.touching_settled[p]],
            "drake_initial_contacts": r.drake.initial_touching,
            "planner_epsilon": round(r.planner_epsilon, 5), "drake_held": r.drake.held,
            "drake_held_by_load_g": {f"{g:g}": v for g, v in r.drake.held_by_load.items()},
            "planner_holds_by_torsion_radius_mm": {f"{1000 * k:g}": v for k, v in r.planner_holds_with_torsion.items()},
            "planner_closes_by_torsion_radius_mm": {f"{1000 * k:g}": v for k, v in r.planner_closes_with_torsion.items()},
            "drake_failed_direction": r.drake.failed_direction,
            "drake_pushed_cm": round(100 * r.drake.pushed, 2),
            "drake_released_shift_mm": round(1000 * r.drake.released_shift, 2),
            "sink_open_mm": {p: round(1000 * d, 1) for p, d in r.sink_open.items() if d > 0},
            "sink_planned_mm": {p: round(1000 * d, 1) for p, d in r.sink_planned.items() if d > 0},
            "diagnosis": r.diagnosis}


def reason_counts(rows: list[PoseComparison]) -> dict[str, int]:
    """On how many poses each kind of reason appears."""
    counts: dict[str, int] = {}
    for r in rows:
        for kind in {d.split(":", 1)[0] if not d.startswith("closure") else d.split("(")[0].strip()
                     for d in r.diagnosis}:
            counts[kind] = counts.get(kind, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: -kv[1]))
