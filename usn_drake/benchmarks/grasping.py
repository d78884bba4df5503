"""``bench grasping``: Algorithm 1's closure and quality on USN samples of one view, checked
against qhull, and Algorithm 1 end to end from the cloud."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from usn_drake.app.machine import machine_info
from usn_drake.benchmarks.common import mustard_view
from usn_drake.grasping.candidates import DEFAULT_CANDIDATES


def bench_grasping(candidates: int = DEFAULT_CANDIDATES, samples: int = 20, checkpoint: Path | None = None,
                   reference_pairs: int = 300, repeats: int = 5) -> dict:
    """Closure and epsilon of ``candidates`` x ``samples`` (target 2 s on 2 cores): Algorithm 1
    on USN samples of the station's mustard-bottle view.

    Also measured in the same run: the volumes of the 20 kept grasps and of every
    pair (what ranking by volume costs), qhull on a random subset of the pairs
    (the reference for both errors, and the cost of the old all-qhull path), and
    Algorithm 1 end to end from the cloud (``algorithm1_end_to_end``, target 2 s: the median
    of ``repeats`` runs)."""
    from usn_drake.completion.sampler import ShapeCompleter
    from usn_drake.grasping.planner import DEFAULT_TOP, default_candidates
    from usn_drake.grasping.sdf import occupied_bounds, sdf_from_probability_grids

    view, X_WC = mustard_view()
    completer = ShapeCompleter.from_checkpoint("usn", checkpoint)
    completion = completer.complete(view.points_W, X_WC[:3, :3], samples)
    t = time.perf_counter()  # the first call in the process also loads the compiled transforms
    sdf = sdf_from_probability_grids(completion.samples, completion.frame, observed_points_W=view.points_W)
    t_sdf = time.perf_counter() - t
    t = time.perf_counter()
    sdf_from_probability_grids(completion.samples, completion.frame, observed_points_W=view.points_W)
    t_sdf_again = time.perf_counter() - t
    cands = default_candidates(occupied_bounds(sdf), candidates, min_height=0.03)
    closure, scores, all_volumes, times = _closure_and_quality(cands, sdf)
    pairs = len(cands) * samples
    reference = _qhull_reference(closure, scores, all_volumes, sdf, (len(cands), samples), reference_pairs, times)
    end_to_end = _algorithm1_end_to_end(completer, view.points_W, X_WC, samples, candidates, repeats)
    total = times["closure"] + times["epsilon"]
    return {"benchmark": "grasping", "candidates": len(cands), "samples": samples, "pairs": pairs,
            "signed_distance_s": round(t_sdf, 3), "signed_distance_again_s": round(t_sdf_again, 3),
            "first_call_s": round(times["first_call"], 3),
            "closure_s": round(times["closure"], 3), "epsilon_s": round(times["epsilon"], 3),
            "closure_and_quality_s": round(total, 3), "pairs_per_s": round(pairs / total, 1), "target_s": 2.0,
            "meets_target": total <= 2.0, "reached_fraction": float(closure.touched.mean()),
            f"volumes_of_top_{DEFAULT_TOP}_s": round(times["volumes_of_top"], 3),
            "volumes_of_all_pairs_s": round(times["volumes_of_all"], 2),
            "qhull_reference": reference, "algorithm1_end_to_end": end_to_end,
            "machine": machine_info()}


def _closure_and_quality(cands, sdf) -> tuple[object, object, np.ndarray, dict[str, float]]:
    """Close every candidate on every sample, score epsilon, and take the volumes of the kept
    grasps and of every pair. Returns the closure, the scores, every pair's volume and the
    seconds of each step (the first a two-candidate call that compiles or loads the kernels)."""
    from usn_drake.grasping.closure import close_hand
    from usn_drake.grasping.planner import DEFAULT_TOP, rank_candidates, score_closures, wrench_volumes

    times = {}
    t = time.perf_counter()  # the first call compiles (or loads from numba's cache)
    score_closures(close_hand(cands.X_WP[:2], cands.spread[:2], sdf), sdf, volume=False)
    times["first_call"] = time.perf_counter() - t
    t = time.perf_counter()
    closure = close_hand(cands.X_WP, cands.spread, sdf)
    times["closure"] = time.perf_counter() - t
    t = time.perf_counter()
    scores = score_closures(closure, sdf, volume=False)
    times["epsilon"] = time.perf_counter() - t
    kept = np.zeros(len(cands), bool)
    kept[rank_candidates(scores, "epsilon")[:DEFAULT_TOP]] = True
    t = time.perf_counter()
    wrench_volumes(closure, sdf, kept)
    times["volumes_of_top"] = time.perf_counter() - t
    t = time.perf_counter()  # what ranking by volume costs: every pair's whole hull
    all_volumes = wrench_volumes(closure, sdf, np.ones(len(cands), bool))
    times["volumes_of_all"] = time.perf_counter() - t
    return closure, scores, all_volumes, times


def _qhull_reference(closure, scores, all_volumes: np.ndarray, sdf, shape: tuple[int, int], reference_pairs: int,
                     times: dict[str, float]) -> dict:
    """qhull's epsilon and volume on ``reference_pairs`` random (candidate, sample) pairs of
    ``shape``: the compiled kernels' largest errors against it, and what qhull on every pair
    would cost against the kernels' ``times``."""
    from usn_drake.grasping.quality import grasp_quality

    n_cands, samples = shape
    rng = np.random.default_rng(0)
    pick = rng.choice(n_cands * samples, size=min(reference_pairs, n_cands * samples), replace=False)
    errors, volume_errors, t = [], [], time.perf_counter()
    for c, s in zip(*np.unravel_index(pick, (n_cands, samples))):
        mask = closure.in_contact[c, s]
        ref = grasp_quality(closure.contact_points[c, s][mask], closure.contact_normals[c, s][mask],
                            sdf.stats[s].centroid, sdf.stats[s].max_radius)
        errors.append(abs(ref.epsilon - scores.epsilon[c, s]))
        volume_errors.append(abs(ref.volume - all_volumes[c, s]) / max(ref.volume, 1e-12))
    qhull_per_pair = (time.perf_counter() - t) / len(pick)
    pairs = n_cands * samples
    return {"pairs": len(pick), "epsilon_max_abs_error": float(max(errors)),
            "volume_max_rel_error": float(max(volume_errors)),
            "s_per_pair_one_core": round(qhull_per_pair, 5),
            "all_pairs_on_2_cores_s": round(qhull_per_pair * pairs / 2, 2),
            "epsilon_speedup": round(qhull_per_pair * pairs / 2 / times["epsilon"], 1),
            "volume_speedup": round(qhull_per_pair * pairs / 2 / times["volumes_of_all"], 1)}


def _algorithm1_end_to_end(completer, points_W, X_WC, samples: int, candidates: int, repeats: int = 1) -> dict:
    """Algorithm 1 from the cloud ``repeats`` times, with the kernels and the network already
    loaded (what every grasp after the first costs in a process): completion, signed distances of
    the mean and the samples, closure on both, epsilon, volumes of the kept grasps. Target 2 s;
    the first call in a fresh process adds numba's start, about 0.3 s (``usn-drake
    grasp``). Reports the median run (its parts, and whether it meets the target) and every run's
    total: on a shared machine one run says little."""
    runs = sorted((_algorithm1_once(completer, points_W, X_WC, samples, candidates) for _ in range(repeats)),
                  key=lambda run: run["total_s"])
    median = runs[(len(runs) - 1) // 2]
    totals = [run["total_s"] for run in runs]
    return {**median, "runs": len(runs), "run_totals_s": totals,
            "runs_meeting_target": sum(t <= median["target_s"] for t in totals)}


def _algorithm1_once(completer, points_W, X_WC, samples: int, candidates: int) -> dict:
    from usn_drake.grasping.planner import DEFAULT_TOP, default_candidates, plan_grasps
    from usn_drake.grasping.robust import sdfs_from_samples
    from usn_drake.grasping.sdf import occupied_bounds

    t0 = time.perf_counter()
    completion = completer.complete(points_W, X_WC[:3, :3], samples, seed=1)
    t_completion = time.perf_counter() - t0
    t = time.perf_counter()
    mean_sdf, sample_sdf = sdfs_from_samples(completion.samples, completion.frame, points_W)
    t_sdf = time.perf_counter() - t
    cands = default_candidates(occupied_bounds(mean_sdf), candidates, min_height=0.03)
    plan = plan_grasps(mean_sdf, sample_sdf, cands, top=DEFAULT_TOP)
    total = time.perf_counter() - t0
    return {"total_s": round(total, 3), "target_s": 2.0, "meets_target": total <= 2.0,
            "completion_s": round(t_completion, 3), "signed_distance_s": round(t_sdf, 3),
            **{f"{k}_s": round(v, 3) for k, v in plan.timings.items()},
            "pairs_closed": plan.pairs_closed, "pairs_scored": plan.pairs_scored, "grasps": len(plan.grasps)}
