"""E3, trials in Drake (the paper's Table III): does the robot keep the object through the whole test?

One work item is one full ``run_scenario`` trial: a holdout YCB object at one
of the five yaws, seen from one of the two viewpoints, planned by one method
(``usn`` with 20 samples, ``sn``, ``va``, ``oracle``). The scenario is the base
file plus the shipped viewpoint and yaw overlays plus a small per-trial overlay
(object name, method, samples) written to a temporary file, so it goes through
the same loader and checks as ``usn-drake run``. Rows keep the outcome, the
failure's stage and reason, and the Table III timings (completion, grasp
evaluation) with the rest of the stage times.

The summary gives each method's success rate with a Wilson 95 % interval,
failures by stage and reason, mean times, a per-object chart, and exact
McNemar tests on the paired trials (same object, yaw and viewpoint) of USN
against each other method.

``--meshes`` runs the same protocol on the user's own mesh files instead
(``data.trial_meshes``): each file is the trial's ``object.source: mesh``,
named by its stem, weighed by its sidecar or by density; the folder's settings
keep each file's digest and mass, and the report gives them a per-object table
of their own.
"""

from __future__ import annotations

import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from usn_drake.data import catalog
from usn_drake.data.trial_meshes import MeshObject

YAWS = ("yaw_000", "yaw_072", "yaw_144", "yaw_216", "yaw_288")   # the shipped overlays: the protocol's five


def yaw_labels(count: int) -> tuple[str, ...]:
    """``count`` object headings evenly spaced from 0 degrees, as ``yaw_DDD`` (whole degrees: 360
    must divide by ``count``). Five are the shipped overlays; ten add the five between them."""
    if count < 1 or 360 % count:
        raise ValueError(f"--yaws {count}: 360 degrees must divide into that many whole-degree headings")
    return tuple(f"yaw_{d:03d}" for d in range(0, 360, 360 // count))


def yaw_degrees(label: str) -> float:
    return float(label.split("_", 1)[1])
VIEWS = ("left", "across")
METHODS = ("usn", "sn", "va", "oracle")
TIMINGS = ("completion", "grasp_evaluation", "motion_planning", "simulation", "real_time_factor", "total")


def _scenario_dir() -> Path:
    from usn_drake.station.scenario import SCENARIO_DIR

    return Path(SCENARIO_DIR)


@dataclass(frozen=True)
class TrialsConfig:
    """Args:
        objects: YCB object names (default: the 12 holdout objects).
        methods: completion methods compared (usn, sn, va, oracle).
        samples: USN's MC-dropout samples (the paper: 20).
        scenario: base scenario file (default: scenarios/default.yaml).
        keep_files: keep every trial's result folder under --out/trials/.
        yaws: object headings per object and viewpoint, evenly spaced (the paper: 5).
        meshes: the user's own objects instead of YCB ones (``objects`` is then their names).
    """

    objects: tuple[str, ...] = catalog.YCB_HOLDOUT
    methods: tuple[str, ...] = METHODS
    samples: int = 20
    scenario: str = ""
    keep_files: bool = False
    yaws: int = len(YAWS)
    meshes: tuple[MeshObject, ...] = ()

    @staticmethod
    def from_args(args) -> "TrialsConfig":
        meshes = load_meshes(args.meshes, args.objects) if getattr(args, "meshes", None) else ()
        objects = tuple(m.name for m in meshes) or tuple(args.objects or catalog.YCB_HOLDOUT)
        return TrialsConfig(objects=objects, methods=tuple(args.methods),
                            samples=args.samples, scenario=str(Path(args.scenario).resolve()) if args.scenario else "",
                            keep_files=args.keep_files, yaws=args.yaws, meshes=meshes)

    def base(self) -> Path:
        return Path(self.scenario) if self.scenario else _scenario_dir() / "default.yaml"

    def as_json(self) -> dict[str, Any]:
        # The station's object masses are part of the settings: rows made at 500 kg/m^3 (before
        # the published masses) must not be resumed into, nor mixed with, rows made at these;
        # nor rows whose candidates started elsewhere (grasping.approach_points other than the
        # authors', which every folder made before the option used).
        from usn_drake.grasping.candidates import DEFAULT_APPROACH_POINTS

        d = {**{k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()
                if k not in ("yaws", "meshes")},
             "object_masses": OBJECT_MASSES}
        if self.yaws != len(YAWS):   # folders made before the option have the five
            d["yaws"] = self.yaws
        # Nor rows ranked another way (grasping.metric, fingertips_on_table, top_down other than
        # the defaults every folder made before these options used).
        scenario = self._scenario()
        if self.meshes:     # the files' digests and masses (and the density the others are weighed at)
            d["meshes"] = [asdict(m) for m in self.meshes]
            if any(m.mass_kg is None for m in self.meshes):
                d["mesh_density"] = scenario.object.density if scenario is not None else "unknown"
        if scenario is None:
            return {**d, "approach_points": "unknown"}
        g = scenario.grasping
        extra = {} if g.approach_points == DEFAULT_APPROACH_POINTS else {"approach_points": g.approach_points}
        if g.metric != "epsilon":
            extra["metric"] = g.metric
            if g.metric == "rollout":
                extra.update(rollout_grasps=g.rollout_grasps, rollout_samples=g.rollout_samples)
        extra.update({k: True for k in ("fingertips_on_table", "top_down", "pinch") if getattr(g, k)})
        # Nor rows closed another way (the finger timing, the grip) than the defaults.
        from usn_drake.station.scenario import BarrettDriver, TrialConfig

        if scenario.trial.finger_timing != TrialConfig().finger_timing:
            extra["finger_timing"] = scenario.trial.finger_timing
        grips = {d.grip_torque for d in scenario.model_drivers.values() if isinstance(d, BarrettDriver)}
        if grips != {BarrettDriver().grip_torque}:
            extra["grip_torque"] = sorted(grips)
        return {**d, **extra}

    def _scenario(self):
        from usn_drake.station.scenario import ScenarioError, load_scenario

        try:
            return load_scenario(self.base())
        except ScenarioError:   # a missing or bad scenario is reported by ``items``, with its name
            return None


def load_meshes(paths: str, objects: tuple[str, ...] | None = None) -> tuple[MeshObject, ...]:
    """``--meshes PATHS`` as trial objects (ExperimentError: with ``--objects`` too, or naming each
    file that cannot be one)."""
    from usn_drake.data.trial_meshes import mesh_objects
    from usn_drake.data.user_meshes import find_mesh_files
    from usn_drake.errors import DatasetError
    from usn_drake.experiments.store import ExperimentError

    if objects:
        raise ExperimentError("--meshes and --objects: give one or the other (--objects names YCB objects, "
                              "--meshes your own mesh files)")
    try:
        return mesh_objects(find_mesh_files(paths, "--meshes"))
    except DatasetError as exc:
        raise ExperimentError(str(exc)) from None


def check_meshes_unchanged(out: Path, config: dict[str, Any]) -> None:
    """ExperimentError naming a mesh file (or its sidecar) that changed since the folder ``out``
    was started with it: its rows are of the old shape or mass."""
    import json

    from usn_drake.data.trial_meshes import sidecar_path
    from usn_drake.experiments.store import CONFIG, ExperimentError

    try:
        old = json.loads((Path(out) / CONFIG).read_text())
    except (OSError, ValueError):
        return      # a new folder (or one the store names as unreadable)
    now = {m["file"]: m for m in config.get("meshes", [])}
    for was in old.get("meshes", []) if isinstance(old, dict) else []:
        m = now.get(was.get("file"))
        if m is None:
            continue
        if m["digest"] != was.get("digest"):
            raise ExperimentError(f"{m['file']}: changed since {out} was started (its digest in {out / CONFIG} "
                                  "differs); use another --out, or put the file back")
        if (m["mass_kg"], m["mass_source"]) != (was.get("mass_kg"), was.get("mass_source")):
            raise ExperimentError(f"{sidecar_path(m['file'])}: the mass changed since {out} was started "
                                  f"(was {was.get('mass_kg') or 'density x volume'}, now "
                                  f"{m['mass_kg'] or 'density x volume'}); use another --out, or put it back")


def items(config: TrialsConfig, out: Path | None = None) -> list[tuple[str, dict[str, Any]]]:
    """Yaw-major, then viewpoint, object, method: a --limit prefix is whole paired sets (every
    method on the same scene) spread over every object, the first yaw of all of them first (a
    full E3 is 480 trials, about 1.5 h on 2 workers; ``--limit 96`` is every object and view at yaw 0)."""
    from usn_drake.data.ycb import ycb_names
    from usn_drake.experiments.store import ExperimentError

    bad = [m for m in config.methods if m not in METHODS]
    if bad:
        raise ExperimentError(f"--methods: unknown {', '.join(bad)} (methods: {', '.join(METHODS)})")
    unknown = [] if config.meshes else [o for o in config.objects if o not in ycb_names()]
    if unknown:
        raise ExperimentError(f"--objects: unknown YCB object(s) {', '.join(unknown)} (see `usn-drake objects`)")
    if not config.base().is_file():
        raise ExperimentError(f"--scenario {config.base()}: scenario file not found")
    from usn_drake.station.scenario import load_scenario

    seed = load_scenario(config.base()).random_seed
    try:
        yaws = yaw_labels(config.yaws)
    except ValueError as exc:
        raise ExperimentError(str(exc)) from None
    objects = {m.name: _mesh_params(m) for m in config.meshes} or {o: {} for o in config.objects}
    out_items = []
    for yaw in yaws:
        for view in VIEWS:
            for obj, own in objects.items():
                for method in config.methods:
                    out_items.append((f"{obj}/{view}/{yaw}/{method}",
                                      {"object": obj, "view": view, "yaw": yaw, "method": method,
                                       "samples": config.samples if method == "usn" else 1,
                                       "scenario": str(config.base()), "random_seed": seed,
                                       "keep_files": config.keep_files, **own}))
    return out_items


def _mesh_params(m: MeshObject) -> dict[str, Any]:
    """What a mesh object's trial overlay needs (mass 0: the scenario's density x the volume)."""
    return {"mesh_file": m.file, "mass": m.mass_kg or 0.0, "mass_source": m.mass_source}


def trial_overlay(params: dict[str, Any]) -> str:
    """The trial's own overlay: its object, method, samples and seed, and its heading when no
    shipped yaw overlay has it."""
    import json

    heading = "" if params["yaw"] in YAWS else f"  yaw_deg: {yaw_degrees(params['yaw'])}\n"
    # A mesh's path and name as JSON strings: YAML reads them as double-quoted scalars, any characters.
    own = (f"  source: mesh\n  mesh_file: {json.dumps(params['mesh_file'])}\n  mass: {float(params['mass'])!r}\n"
           if params.get("mesh_file") else "")
    name = json.dumps(params["object"]) if own else params["object"]
    return (f"# E3 trial overlay (written by usn-drake experiment trials)\nobject:\n  name: {name}\n{own}"
            f"{heading}completion:\n  method: {params['method']}\n  samples: {params['samples']}\n"
            f"random_seed: {params['random_seed']}\n")


def _yaw_overlays(overlays: Path, yaw: str) -> tuple[Path, ...]:
    """The shipped overlay of a protocol heading (none for the others: the trial's overlay has it)."""
    return (overlays / f"{yaw}.yaml",) if yaw in YAWS else ()


# Each trial's Drake diagram outlives it: pydrake 1.51 never frees a diagram that holds a Python
# LeafSystem (even an empty one; measured), and a trial has several. Each kept about 30 MB and,
# until the cameras got Drake's null LCM bus, 12 file descriptors; a worker died at its ~83rd trial
# ("bit out of range 0 - FD_SETSIZE on fd_set"). So workers are replaced after this many trials.
TRIALS_PER_WORKER = 20

# What the station weighs YCB objects at (``station.builder.object_mass``).
OBJECT_MASSES = "published (Calli et al. 2015), else 500 kg/m^3"

_COMPLETERS: dict[str, Any] = {}


def trial_item(params: dict[str, Any]) -> dict[str, Any]:
    """One Drake trial (the work function fanned out); the network is loaded once per process."""
    from usn_drake.app.trial import load_completer
    from usn_drake.app.trial_run import run_scenario
    from usn_drake.station.scenario import load_scenario

    overlays = _scenario_dir() / "overlays"
    with tempfile.TemporaryDirectory(prefix="usn_drake_e3_") as tmp:
        overlay = Path(tmp) / "trial.yaml"
        overlay.write_text(trial_overlay(params))
        shipped = (overlays / f"{params['view']}.yaml", *_yaw_overlays(overlays, params["yaw"]))
        scenario = load_scenario(params["scenario"], *shipped, overlay)
        method = params["method"]
        if method != "oracle" and method not in _COMPLETERS:
            _COMPLETERS[method] = load_completer(scenario)
        out_dir = Path(params["files_dir"]) if params.get("files_dir") else Path(tmp) / "run"
        own = (f" (object.source mesh, mesh_file {params['mesh_file']}, mass {params['mass']})"
               if params.get("mesh_file") else "")
        run = run_scenario(scenario, Path(params["scenario"]), out_dir, completer=_COMPLETERS.get(method),
                           overlays=shipped,
                           changes=f"the trial's own object.name {params['object']}{own}, completion.method "
                                   f"{method}, completion.samples {params['samples']} and random_seed "
                                   f"{params['random_seed']}")
    r = run.result
    t = r["timings"]
    source = {"object_source": "mesh", "mesh_file": params["mesh_file"]} if params.get("mesh_file") else \
        {"object_source": "ycb"}
    return {"object": params["object"], "view": params["view"], "yaw": params["yaw"], "method": method,
            "samples": r["samples"], "random_seed": params["random_seed"], "status": r["status"],
            "success": bool(r["success"]), "reason": r["reason"], "stage": r["stage"],
            "chosen_rank": (r["chosen_grasp"] or {}).get("rank"), "rejected_above": r["rejected"]["count"],
            "plan_failure": r["plan_failure"], "points": run.summary["perception"]["point_count"],
            "object_mass_kg": run.summary["object"].get("mass"),
            "mass_source": params.get("mass_source") or run.summary["object"].get("mass_source"), **source,
            "load_average_1m": r["machine"]["load_average_1m"],
            "chosen_rollout": (r["chosen_grasp"] or {}).get("mean_rollout"), "rollouts_run": r.get("rollouts_run"),
            **{f"t_{k}": t.get(k) for k in TIMINGS + ("rollouts",)}}


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    from collections import Counter

    from usn_drake.experiments.stats import mcnemar_exact, power_analysis, stratified_test, success_rate

    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    table = {}
    for m in methods:
        mine = [r for r in rows if r["method"] == m]
        table[m] = {**success_rate(sum(r["success"] for r in mine), len(mine)).as_dict(),
                    "failures_by_stage": dict(Counter(r["stage"] or "none" for r in mine if not r["success"])),
                    "failures_by_reason": dict(Counter(r["reason"] or "none" for r in mine if not r["success"])),
                    **{f"mean_{k}_s": _mean(r[f"t_{k}"] for r in mine) for k in ("completion", "grasp_evaluation",
                                                                                 "total")}}
    by_trial = {(r["object"], r["view"], r["yaw"]): {} for r in rows}
    for r in rows:
        by_trial[(r["object"], r["view"], r["yaw"])][r["method"]] = r["success"]
    tests = []
    if "usn" in methods:
        for m in methods:
            if m != "usn":
                keys = [k for k, v in by_trial.items() if "usn" in v and m in v]
                a = np.array([by_trial[k]["usn"] for k in keys], bool)
                b = np.array([by_trial[k][m] for k in keys], bool)
                tests.append({"a": "usn", "b": m, **mcnemar_exact(a, b),
                              "stratified_by_object": stratified_test(a, b, [k[0] for k in keys]),
                              "power": power_analysis(a, b)})
    objects = list(dict.fromkeys(r["object"] for r in rows))
    per_object = {o: {m: _mean(float(r["success"]) for r in rows if r["object"] == o and r["method"] == m)
                      for m in methods} for o in objects}
    return {"trials": len(rows), "methods": methods, "table": table, "paired_tests": tests,
            "per_object_success": per_object, "objects": _objects(rows, methods)}


def _objects(rows: list[dict[str, Any]], methods: list[str]) -> dict[str, dict[str, Any]]:
    """Each object's source (rows from before the mesh option are YCB), mass, and successes per method."""
    out = {}
    for o in dict.fromkeys(r["object"] for r in rows):
        mine = [r for r in rows if r["object"] == o]
        first = mine[0]
        out[o] = {"source": first.get("object_source", "ycb"), "mass_kg": first.get("object_mass_kg"),
                  "mass_source": first.get("mass_source"),
                  "methods": {m: [sum(r["success"] for r in mine if r["method"] == m),
                                  sum(r["method"] == m for r in mine)] for m in methods}}
    return out


def _mean(values) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.mean(v)) if v else None


def write_outputs(out: Path, rows: list[dict[str, Any]], summary: dict[str, Any]) -> list[str]:
    from usn_drake.experiments.report import grouped_bars, markdown_table, write_csv
    from usn_drake.fileio import write_atomically

    write_csv(out / "rows.csv", rows)
    files = ["rows.csv"]
    if not rows:
        return files
    t = summary["table"]
    sources = {o["source"] for o in summary["objects"].values()}
    title = "## E3: trials in Drake (Table III)" if sources != {"mesh"} else \
        "## E3's protocol on your own objects (--meshes): trials in Drake"
    md = [title, "",
          f"{summary['trials']} trials (objects × 2 viewpoints × yaws × methods, as far as run).", "",
          markdown_table(["method", "successes", "rate", "95 % CI (Wilson)", "failures by stage",
                          "completion (s)", "grasp evaluation (s)", "trial total (s)"],
                         [[m, f"{t[m]['successes']}/{t[m]['trials']}", f"{t[m]['rate']:.0%}",
                           f"{t[m]['ci_low']:.0%}–{t[m]['ci_high']:.0%}",
                           ", ".join(f"{k} {v}" for k, v in t[m]["failures_by_stage"].items()) or "–",
                           t[m]["mean_completion_s"], t[m]["mean_grasp_evaluation_s"], t[m]["mean_total_s"]]
                          for m in summary["methods"]], digits=2), ""]
    if summary["paired_tests"]:
        def detectable(x):
            d = x["power"]["detectable_difference"]
            return "–" if d is None else f"{d:.0%}"

        md += ["Paired exact McNemar tests (same object, viewpoint, yaw), the Cochran-Mantel-Haenszel test "
               "stratified by object, and the success-rate difference the pairs detect with 80 % power "
               "(two-sided, alpha 0.05, at the observed discordance):", "",
               markdown_table(["test", "pairs", "usn only", "other only", "McNemar p", "CMH p",
                               "pooled odds ratio", "discordant", "detectable", "pairs for 10 points"],
                              [[f"usn vs {x['b']}", x["pairs"], x["a_only"], x["b_only"], x["p"],
                                x["stratified_by_object"]["p"], x["stratified_by_object"]["pooled_odds_ratio"],
                                f"{x['power']['discordant_fraction']:.0%}", detectable(x),
                                x["power"]["pairs_needed_for_difference"] or "–"]
                               for x in summary["paired_tests"]], digits=3), ""]
    md += per_object_tables(summary)
    write_atomically(out / "table.md", "\n".join(md) + "\n")
    files.append("table.md")
    objs = list(summary["per_object_success"])
    grouped_bars(out / "per_object_success.png", [_label(o, summary["objects"][o]["source"]) for o in objs],
                 {m: [summary["per_object_success"][o][m] or 0.0 for o in objs] for m in summary["methods"]},
                 "success rate", "E3: trial success per object")
    files.append("per_object_success.png")
    return files


OBJECT_GROUPS = {"ycb": "YCB objects", "mesh": "your own objects (--meshes)"}


def per_object_tables(summary: dict[str, Any]) -> list[str]:
    """Markdown lines: one table per object source, each object's mass and successes per method."""
    from usn_drake.experiments.report import markdown_table

    lines = []
    for source, title in OBJECT_GROUPS.items():
        objs = {o: v for o, v in summary["objects"].items() if v["source"] == source}
        if not objs:
            continue
        lines += [f"Per object, {title}:", "",
                  markdown_table(["object", "mass (kg)", "mass from", *summary["methods"]],
                                 [[o, v["mass_kg"], v["mass_source"] or "–",
                                   *(f"{k}/{n}" if n else "–" for k, n in (v["methods"][m] for m in summary["methods"]))]
                                  for o, v in objs.items()], digits=3), ""]
    return lines


def _label(name: str, source: str) -> str:
    """A chart's label: a YCB name without its number (``025_mug``: mug), any other name whole."""
    return name.split("_", 1)[-1] if source == "ycb" else name
