"""``usn-drake bench fidelity``: planner vs Drake closure over objects and poses, into one JSON."""

from __future__ import annotations

import time

import numpy as np

from usn_drake.benchmarks.fidelity.comparison import compare_object
from usn_drake.benchmarks.fidelity.report import reason_counts, row_json, summary
from usn_drake.benchmarks.fidelity.settings import (
    CONTACT_FORCE_MIN,
    DEFAULT_OBJECTS,
    DEFAULT_POSES,
    HOLD_DIRECTIONS,
    HOLD_DURATION,
    HOLD_LOADS,
    HOLD_TOLERANCE,
    OBJECT_MOTIONS,
    TARGET_CLOSURE_AGREEMENT,
    TARGET_JOINT_ERROR_DEG,
    TARGET_LINK_AGREEMENT,
    check_hold_loads,
    check_object_modulus,
)


def _compare_named(name: str, poses: int, mu: float, object_motion: str, object_modulus: float | None,
                   hold_loads: tuple[float, ...]) -> dict:
    """``compare_object`` of a catalogue object by name: what a worker process is sent."""
    from usn_drake.data import catalog

    return compare_object(name, catalog.load_object(name), poses, mu, object_motion=object_motion,
                          object_modulus=object_modulus, hold_loads=hold_loads)


def bench_fidelity(objects: tuple[str, ...] = DEFAULT_OBJECTS, poses: int = DEFAULT_POSES, mu: float = 1.0,
                   worst: int = 15, workers: int = 1, progress=None, object_motion: str = "free",
                   object_modulus: float | None = None, hold_loads: tuple[float, ...] = HOLD_LOADS) -> dict:
    """Planner vs Drake closure on ``objects`` x ``poses``: the JSON of ``usn-drake bench fidelity``.

    ``workers`` > 1 closes the objects in that many processes (one object each at a time);
    ``object_motion`` is the judge's (``DrakeHandJudge``): ``free`` or ``still`` while closing;
    ``object_modulus`` the objects' hydroelastic modulus in Pa (default: the station's);
    ``hold_loads`` the hold test's loads in g (``hold_ladder`` in the summary when more than one)."""
    if object_motion not in OBJECT_MOTIONS[:2]:
        raise ValueError(f"object_motion must be free or still, not {object_motion!r}")
    from usn_drake.app.machine import machine_info
    from usn_drake.data import catalog
    from usn_drake.data.object_model import OBJECT_HYDROELASTIC_MODULUS

    object_modulus = float(OBJECT_HYDROELASTIC_MODULUS if object_modulus is None else object_modulus)
    check_object_modulus(object_modulus)
    hold_loads = check_hold_loads(hold_loads)

    t0 = time.perf_counter()
    per_object, rows, timings = {}, [], {}
    if workers > 1 and len(objects) > 1:
        results = _compare_in_processes(objects, poses, mu, workers, progress, object_motion, object_modulus,
                                        hold_loads, t0)
    else:
        results = (compare_object(name, catalog.load_object(name), poses, mu, progress, object_motion, object_modulus,
                                  hold_loads) for name in objects)
    for name, result in zip(objects, results):
        p = result["planned"]
        per_object[name] = {**summary(result["rows"], hold_loads), "candidates": p.candidates, "reached": p.reached,
                            "reached_with_closure_fraction": round(p.closure_fraction, 3)}
        timings[name] = {"planner_s": round(result["planner_s"], 2), "drake_s": round(result["drake_s"], 2),
                         "simulated_s": round(result["sim_s"], 2)}
        rows += result["rows"]
    overall = summary(rows, hold_loads)
    met = {"joint_error": overall.get("median_joint_error_deg", np.inf) <= TARGET_JOINT_ERROR_DEG,
           "link_agreement": overall.get("link_agreement", 0) >= TARGET_LINK_AGREEMENT,
           "closure_agreement": overall.get("closure_agreement", 0) >= TARGET_CLOSURE_AGREEMENT}
    worst_rows = sorted(rows, key=lambda r: -r.badness)[:worst]
    total = time.perf_counter() - t0
    return {"benchmark": "fidelity", "objects": list(objects), "poses_per_object": poses, "mu": mu,
            "workers": workers, "object_motion": object_motion, "object_hydroelastic_modulus_pa": object_modulus,
            "setup": _setup(hold_loads, object_motion),
            "overall": overall,
            "targets": {"median_joint_error_deg": TARGET_JOINT_ERROR_DEG, "link_agreement": TARGET_LINK_AGREEMENT,
                        "closure_agreement": TARGET_CLOSURE_AGREEMENT},
            "targets_met": met, "per_object": per_object, "reasons": reason_counts(rows),
            "biggest_disagreements": [row_json(r) for r in worst_rows],
            "poses": [row_json(r) for r in rows],
            "timings": {**timings, "total_s": round(total, 1),
                        "drake_s_per_pose": round(sum(r.drake.wall_time for r in rows) / max(len(rows), 1), 2)},
            "machine": machine_info()}


def _compare_in_processes(objects: tuple[str, ...], poses: int, mu: float, workers: int, progress,
                          object_motion: str, object_modulus: float, hold_loads: tuple[float, ...],
                          t0: float) -> list[dict]:
    """``compare_object`` of each object in a pool of ``workers`` processes, in ``objects``' order."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from usn_drake.data import catalog
    from usn_drake.data.object_model import ObjectModelOptions, build_object_model
    from usn_drake.data.ycb_masses import published_mass

    # Build each object model once up front (CoACD), so workers never race to write the cache.
    for name in objects:
        build_object_model(name, catalog.load_object(name), ObjectModelOptions(
            mass=published_mass(name), hydroelastic_modulus=object_modulus))
    with ProcessPoolExecutor(min(workers, len(objects)), mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(_compare_named, name, poses, mu, object_motion, object_modulus, hold_loads)
                   for name in objects]
        results = []
        for name, future in zip(objects, futures):
            results.append(future.result())
            if progress:
                progress(f"{name}: {len(results[-1]['rows'])} poses closed in Drake "
                         f"({results[-1]['drake_s']:.0f} s), {time.perf_counter() - t0:.0f} s so far")
    return results


def _setup(hold_loads: tuple[float, ...], object_motion: str) -> dict:
    """The JSON's ``setup``: how each pose was closed and held."""
    return {"hold_directions": list(HOLD_DIRECTIONS), "hold_duration_s": HOLD_DURATION,
            "hold_loads_g": list(hold_loads),
            "hold_tolerance_m": HOLD_TOLERANCE, "contact_force_min_N": CONTACT_FORCE_MIN,
            "close": "flexion motors ramped to the trial's finger_close_angle over close_duration, "
                     "then settle_duration; gravity off; palm welded at the planner's X_WP; "
                     + ("the object free" if object_motion == "free" else
                        "the object's floating joint locked while closing, unlocked for the hold test")}
