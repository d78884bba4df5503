"""E2, grasps in simulation (the paper's Table II): which method's chosen grasp is best on the true shape?

One work item is one object seen from one view: the view is rendered with the
dataset's own code (``data.dataset.make_example`` with the seed of that split's
job, so ``view k`` of an object is exactly the dataset's ``view k``). Each
method then gets its own shape(s): USN (MC-dropout, the first K samples of one
batched draw for each K asked, 10 and 20 by default), SN (dropout off), VA
(Varley et al.) and ``oracle`` (the true mesh: the ceiling). For each method,
600 uniform candidates around its mean shape are closed on the mean and on every
sample and scored; it picks its best-ε grasp (Algorithm 1: highest mean ε over
its samples) and its best-v grasp (highest mean v). Every pick is then closed on
the true mesh from its planned palm pose (``usn-drake quality``'s convention)
and scored there: those true ε and v are what the table compares, paired by
item, with one-sided Wilcoxon signed-rank tests USN > SN and USN > VA.

Volumes need each pair's whole hull (~1 ms a pair), so for the multi-sample
methods the best-v pick is taken, like the paper's planner-then-Algorithm-1,
from a shortlist: the ``volume_shortlist`` candidates with the largest volume on
the mean shape are scored on every sample (0: every reached candidate). There
is no table in the shapes: the object stands at z = 0 and candidates stay 3 cm
above it, as in the trial's selector.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from usn_drake.data import catalog
from usn_drake.grasping.candidates import DEFAULT_APPROACH_POINTS, DEFAULT_CANDIDATES

METHOD_ORDER = ("oracle", "usn", "sn", "va")
CANDIDATE_FLOOR = 0.03     # m above the object's base (the table top), as the trial's selector keeps them


@dataclass(frozen=True)
class GraspSimConfig:
    """Args:
        split: the dataset split whose views are used (holdout_model, holdout_view or train).
        objects: object names (default: the 12 holdout YCB objects).
        views: views per object (the split's first ``views`` views).
        candidates: uniform candidates per method and item (the paper: 600).
        samples: the USN sample counts compared (each a method ``usn<K>``).
        seed: the dataset seed the views come from (``data make --seed``).
        dropout_seed: base seed of the MC-dropout draws (each item derives its own).
        dropout_rate: USN's dropout probability at test time (None: the trained 0.2).
        mu: friction coefficient.
        volume_shortlist: candidates scored by volume on every sample (0: all reached).
        usn_checkpoint, va_checkpoint: network files ("" = the shipped ones).
        methods: which of oracle, usn, sn, va to run.
    """

    split: str = "holdout_model"
    objects: tuple[str, ...] = catalog.YCB_HOLDOUT
    views: int = 5
    candidates: int = DEFAULT_CANDIDATES
    samples: tuple[int, ...] = (10, 20)
    seed: int = 0
    dropout_seed: int = 0
    dropout_rate: float | None = None
    mu: float = 1.0
    volume_shortlist: int = 60
    approach_points: str = DEFAULT_APPROACH_POINTS   # see grasping.candidates
    usn_checkpoint: str = ""
    va_checkpoint: str = ""
    methods: tuple[str, ...] = METHOD_ORDER

    def method_names(self) -> list[str]:
        names = []
        for m in self.methods:
            names += [f"usn{k}" for k in sorted(self.samples)] if m == "usn" else [m]
        return names

    def as_json(self) -> dict[str, Any]:
        d = asdict(self)
        if d["approach_points"] == DEFAULT_APPROACH_POINTS:   # as in every folder made before the option
            del d["approach_points"]
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def check_config(config: GraspSimConfig) -> None:
    from usn_drake.data.dataset import SPLITS, DatasetSpec
    from usn_drake.experiments.store import ExperimentError

    if config.split not in SPLITS:
        raise ExperimentError(f"--split: unknown split {config.split!r} (splits: {', '.join(SPLITS)})")
    spec = DatasetSpec(seed=config.seed)
    models = set(spec.models(config.split))
    bad = [o for o in config.objects if o not in models]
    if bad:
        raise ExperimentError(f"--objects: {', '.join(bad)} not in split {config.split!r} of the default dataset")
    if not 1 <= config.views <= spec.views(config.split):
        raise ExperimentError(f"--views {config.views}: split {config.split!r} has {spec.views(config.split)} "
                              "views per object")
    unknown = [m for m in config.methods if m not in METHOD_ORDER]
    if unknown:
        raise ExperimentError(f"--methods: unknown {', '.join(unknown)} (methods: {', '.join(METHOD_ORDER)})")
    if "usn" in config.methods and (not config.samples or min(config.samples) < 1):
        raise ExperimentError(f"--samples: need sample counts >= 1, got {list(config.samples)}")
    if not np.isfinite(config.mu) or config.mu < 0:
        raise ExperimentError(f"--mu must be a finite number >= 0, got {config.mu}")
    if config.dropout_rate is not None and not 0.0 <= config.dropout_rate < 1.0:
        raise ExperimentError(f"--dropout-rate must be in [0, 1), got {config.dropout_rate}")


def items(config: GraspSimConfig) -> list[tuple[str, dict[str, Any]]]:
    """(key, params) per object and view, object-major; each carries its seeds."""
    from usn_drake.data.dataset import DatasetSpec, jobs_for

    check_config(config)
    wanted = set(config.objects)
    out = []
    for job in jobs_for(DatasetSpec(seed=config.seed), config.split):
        if job.object_name in wanted and job.view < config.views:
            dropout_seed = int(np.random.SeedSequence([config.dropout_seed, *job.seed]).generate_state(1)[0])
            out.append((f"{job.object_name}/view{job.view}",
                        {"object": job.object_name, "view": job.view, "view_seed": list(job.seed),
                         "dropout_seed": dropout_seed, "config": config.as_json()}))
    order = {o: i for i, o in enumerate(config.objects)}
    out.sort(key=lambda kv: (order[kv[1]["object"]], kv[1]["view"]))
    return out


_COMPLETERS: dict[tuple, Any] = {}


def completer(method: str, checkpoint: str = "", dropout_rate: float | None = None):
    """The network for ``method``, loaded once per process."""
    key = (method, checkpoint, dropout_rate)
    if key not in _COMPLETERS:
        import torch

        from usn_drake.completion.sampler import ShapeCompleter

        c = ShapeCompleter.from_checkpoint(method, checkpoint or None)
        if dropout_rate is not None:
            for m in c.model.modules():
                if isinstance(m, torch.nn.Dropout):
                    m.p = float(dropout_rate)
        _COMPLETERS[key] = c
    return _COMPLETERS[key]


@dataclass
class Picks:
    """A method's two picks, as planned on its own shape(s)."""

    X_WP: np.ndarray          # 2 x 4 x 4: best-ε, best-v (contact pose on the mean shape)
    spread: np.ndarray        # 2
    planned: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)   # s: closure + ε of every pair; volumes


def _best(values: np.ndarray, allowed: np.ndarray) -> int:
    """Index of the largest value among ``allowed`` (ties: lowest index), -1 when none."""
    v = np.where(allowed, np.nan_to_num(values, nan=-np.inf), -np.inf)
    if not allowed.any():
        return -1
    return int(np.lexsort((np.arange(len(v)), -v))[0])


def pick_grasps(mean_sdf, sample_sdf, n_candidates: int, mu: float, shortlist: int, floor_z: float,
                approach_points: str = DEFAULT_APPROACH_POINTS) -> Picks:
    """Algorithm 1 for one method: candidates around its mean, closed on the mean and every sample,
    best mean ε and best mean v (over its samples) among the candidates that reach the mean."""
    from usn_drake.grasping.closure import close_hand
    from usn_drake.grasping.planner import default_candidates, score_closures, wrench_volumes
    from usn_drake.grasping.sdf import occupied_bounds

    t = time.perf_counter()
    cands = default_candidates(occupied_bounds(mean_sdf), n_candidates, min_height=floor_z, up=(0.0, 0.0, 1.0),
                               approach_points=approach_points)
    mean_cl = close_hand(cands.X_WP, cands.spread, mean_sdf)
    single = sample_sdf is mean_sdf
    samp_cl = mean_cl if single else close_hand(cands.X_WP, cands.spread, sample_sdf)
    eps = score_closures(samp_cl, sample_sdf, mu, volume=False).epsilon.mean(axis=1)
    reached = mean_cl.touched[:, 0]
    t_eps = time.perf_counter() - t
    t = time.perf_counter()
    wanted = reached.copy()
    if not single and shortlist and reached.sum() > shortlist:
        v_on_mean = wrench_volumes(mean_cl, mean_sdf, reached, mu)[:, 0]
        top = np.argsort(-np.where(reached, v_on_mean, -np.inf), kind="stable")[:shortlist]
        wanted = np.zeros_like(reached)
        wanted[top] = True
    vol = np.full(len(cands), np.nan)
    if wanted.any():
        vol[wanted] = wrench_volumes(samp_cl, sample_sdf, wanted, mu)[wanted].mean(axis=1)
    t_vol = time.perf_counter() - t
    ie, iv = _best(eps, reached), _best(vol, wanted)
    X, spread = [], []
    for i in (ie, iv):
        X.append(mean_cl.X_WP[max(i, 0), 0])
        spread.append(mean_cl.joints[max(i, 0), 0, 0])
    return Picks(np.stack(X), np.asarray(spread), {
        "reached": int(reached.sum()), "eps_planned": float(eps[ie]) if ie >= 0 else None,
        "vol_planned": float(vol[iv]) if iv >= 0 else None, "eps_candidate": ie, "vol_candidate": iv,
        "samples": len(sample_sdf)}, {"eps_s": t_eps, "vol_s": t_vol})


def score_on_truth(truth_sdf, picks: Picks, mu: float) -> tuple[float, float, float, float]:
    """True ε of the best-ε pick, true v of the best-v pick (and the other two crossings)."""
    from usn_drake.grasping.closure import close_hand
    from usn_drake.grasping.planner import score_closures

    cl = close_hand(picks.X_WP, picks.spread, truth_sdf)
    s = score_closures(cl, truth_sdf, mu, volume=True)
    ok = cl.touched[:, 0]
    eps, vol = np.where(ok, s.epsilon[:, 0], 0.0), np.where(ok, s.volume[:, 0], 0.0)
    return float(eps[0]), float(vol[1]), float(vol[0]), float(eps[1])


def grasp_sim_item(params: dict[str, Any]) -> dict[str, Any]:
    """One object and view through every method (the work function fanned out)."""
    from usn_drake.data.dataset import DatasetSpec, make_example
    from usn_drake.grasping.sdf import sdf_from_mesh, sdf_from_probability_grids

    cfg = params["config"]
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    mesh = catalog.load_object(params["object"])
    ex = make_example(mesh, np.random.default_rng(params["view_seed"]), DatasetSpec(seed=cfg["seed"]))
    floor_z = float(mesh.bounds[0, 2]) + CANDIDATE_FLOOR
    R_WC, pts = ex.X_WC[:3, :3], ex.points_W
    t = time.perf_counter()
    truth = sdf_from_mesh(mesh)
    timings["truth_sdf"] = time.perf_counter() - t
    row: dict[str, Any] = {"object": params["object"], "view": params["view"], "view_seed": params["view_seed"],
                           "dropout_seed": params["dropout_seed"], "points": int(len(pts))}
    shapes: dict[str, tuple] = {}
    for method in cfg["methods"]:
        t = time.perf_counter()
        if method == "oracle":
            shapes["oracle"] = (truth, truth)
        elif method == "usn":
            c = completer("usn", cfg["usn_checkpoint"], cfg["dropout_rate"])
            comp = c.complete(pts, R_WC, n_samples=max(cfg["samples"]), seed=params["dropout_seed"])
            timings["usn_completion"] = time.perf_counter() - t
            t = time.perf_counter()
            all_samples = sdf_from_probability_grids(comp.samples, comp.frame, observed_points_W=pts)
            for k in sorted(cfg["samples"]):
                mean = sdf_from_probability_grids(comp.samples[:k].mean(axis=0), comp.frame, observed_points_W=pts)
                shapes[f"usn{k}"] = (mean, all_samples.select(np.arange(k)))
            timings["usn_sdf"] = time.perf_counter() - t
            continue
        else:
            c = completer(method, cfg["va_checkpoint"] if method == "va" else cfg["usn_checkpoint"])
            comp = c.complete(pts, R_WC, n_samples=1, seed=params["dropout_seed"])
            sdf = sdf_from_probability_grids(comp.samples[:1], comp.frame, observed_points_W=pts)
            shapes[method] = (sdf, sdf)
        timings[f"{method}_completion_and_sdf"] = time.perf_counter() - t
    for name, (mean_sdf, sample_sdf) in shapes.items():
        t = time.perf_counter()
        picks = pick_grasps(mean_sdf, sample_sdf, cfg["candidates"], cfg["mu"], cfg["volume_shortlist"], floor_z,
                            cfg.get("approach_points", DEFAULT_APPROACH_POINTS))
        eps, vol, vol_of_eps_pick, eps_of_vol_pick = score_on_truth(truth, picks, cfg["mu"])
        row.update({f"{name}_eps": eps, f"{name}_vol": vol, f"{name}_vol_of_eps_pick": vol_of_eps_pick,
                    f"{name}_eps_of_vol_pick": eps_of_vol_pick,
                    **{f"{name}_{k}": v for k, v in picks.planned.items()}})
        timings[f"{name}_grasp_evaluation"] = time.perf_counter() - t
        timings.update({f"{name}_{k}": v for k, v in picks.timings.items()})
    timings["total"] = time.perf_counter() - t0
    row["timings"] = {k: round(v, 3) for k, v in timings.items()}
    return row


def summarize(rows: list[dict[str, Any]], config: GraspSimConfig) -> dict[str, Any]:
    """Mean true ε and v per method, force-closure rate, and the paper's one-sided Wilcoxon tests."""
    from usn_drake.experiments.stats import wilcoxon_greater

    methods = [m for m in config.method_names() if rows and f"{m}_eps" in rows[0]]
    col = {m: {q: np.array([r[f"{m}_{q}"] for r in rows], float) for q in ("eps", "vol")} for m in methods}
    table = {m: {"mean_eps": float(col[m]["eps"].mean()), "mean_vol": float(col[m]["vol"].mean()),
                 "sem_eps": float(col[m]["eps"].std(ddof=1) / np.sqrt(len(rows))) if len(rows) > 1 else None,
                 "sem_vol": float(col[m]["vol"].std(ddof=1) / np.sqrt(len(rows))) if len(rows) > 1 else None,
                 "force_closure_rate": float((col[m]["eps"] > 0).mean()),
                 "mean_grasp_evaluation_s": float(np.mean([r["timings"][f"{m}_grasp_evaluation"] for r in rows]))}
             for m in methods}
    tests = []
    for u in (m for m in methods if m.startswith("usn")):
        for base in ("sn", "va"):
            if base in methods:
                for q in ("eps", "vol"):
                    tests.append({"a": u, "b": base, "quality": q,
                                  **wilcoxon_greater(col[u][q], col[base][q]).as_dict()})
    objects = list(dict.fromkeys(r["object"] for r in rows))
    per_object = {o: {m: {q: float(np.mean([r[f"{m}_{q}"] for r in rows if r["object"] == o]))
                          for q in ("eps", "vol")} for m in methods} for o in objects}
    return {"items": len(rows), "objects": len(objects), "methods": methods, "table": table, "tests": tests,
            "per_object": per_object}


def write_outputs(out: Path, rows: list[dict[str, Any]], summary: dict[str, Any]) -> list[str]:
    from usn_drake.experiments.report import grouped_bars, markdown_table, write_csv

    files = []
    flat = [{k: v for k, v in r.items() if k != "timings"} | {f"t_{k}": v for k, v in r["timings"].items()}
            for r in rows]
    write_csv(out / "rows.csv", flat)
    files.append("rows.csv")
    if not rows:
        return files
    t = summary["table"]
    md = ["## E2: chosen grasps scored on the true shape (Table II)", "",
          f"{summary['items']} items ({summary['objects']} object{'s' if summary['objects'] != 1 else ''} × views); ε of each method's best-ε pick and "
          "v of its best-v pick, closed on the true mesh.", "",
          markdown_table(["method", "mean ε", "± s.e.", "mean v", "± s.e.", "ε > 0 (force closure)",
                          "grasp evaluation (s)"],
                         [[m, t[m]["mean_eps"], t[m]["sem_eps"], t[m]["mean_vol"], t[m]["sem_vol"],
                           f"{t[m]['force_closure_rate']:.0%}", round(t[m]["mean_grasp_evaluation_s"], 2)]
                          for m in summary["methods"]]), "",
          "One-sided Wilcoxon signed-rank tests (scipy.stats.wilcoxon, alternative='greater'):", "",
          markdown_table(["test", "quality", "pairs (nonzero)", "mean difference", "statistic", "p"],
                         [[f"{x['a']} > {x['b']}", x["quality"], f"{x['n']} ({x['nonzero']})",
                           x["mean_difference"], x["statistic"], x["p"]] for x in summary["tests"]]), ""]
    from usn_drake.experiments.report import write_atomically

    write_atomically(out / "table.md", "\n".join(md) + "\n")
    files.append("table.md")
    objs = list(summary["per_object"])
    for q, label in (("eps", "ε"), ("vol", "v")):
        name = f"per_object_{q}.png"
        grouped_bars(out / name, [o.split("_", 1)[-1] for o in objs],
                     {m: [summary["per_object"][o][m][q] for o in objs] for m in summary["methods"]},
                     f"mean {label} on the true shape", f"E2: {label} of each method's best-{label} grasp")
        files.append(name)
    return files
