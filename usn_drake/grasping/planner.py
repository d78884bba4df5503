"""Robust grasp planning over sampled shapes: the paper's Algorithm 1, without GraspIt.

Candidates are generated around the mean shape and closed on it (that gives
each grasp's palm pose, joints and contacts); every candidate that reaches it
is then closed on every sampled shape from the same start (one that misses the
mean is no grasp, whatever the samples say). Grasps are ranked by the mean of
epsilon (or volume) over the samples; the per-sample values are kept. Ties
break by candidate index, so the ranking is deterministic. Ranking by epsilon
for the best ``top``, a candidate's epsilon is computed only when an upper bound
says it could be among them (``plan_grasps``): the same grasps, ranks and scores.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from usn_drake.grasping import wrench_space
from usn_drake.grasping.candidates import (
    DEFAULT_APPROACH_POINTS,
    DEFAULT_CANDIDATES,
    Candidates,
    candidates_from_params,
    merged,
    pinch_candidates,
    top_down_candidates,
    uniform_candidates,
)
from usn_drake.grasping.closure import CONTACT_LINK, LINKS, ClosureResult, close_hand
from usn_drake.grasping.grasp import UNIT_TOL, Contact, Grasp
from usn_drake.grasping.quality import CONE_EDGES, Quality, contact_wrenches, hull_quality
from usn_drake.grasping.sdf import SignedDistanceBatch

log = logging.getLogger(__name__)

METRICS = ("epsilon", "volume")
DEFAULT_TOP = 20  # grasps kept (and given volumes) by default


@dataclass
class Scores:
    epsilon: np.ndarray   # C x S
    volume: np.ndarray    # C x S (NaN where not computed)
    epsilon_status: dict = field(default_factory=dict)   # pairs per way epsilon was found (see ``_measure``)


def _pair_arrays(result: ClosureResult, sdf: SignedDistanceBatch, pairs: np.ndarray):
    c, s = pairs[:, 0], pairs[:, 1]
    centroids = np.array([st.centroid for st in sdf.stats], float)[s]
    radii = np.array([st.max_radius for st in sdf.stats], float)[s]
    return result.contact_points[c, s], result.contact_normals[c, s], result.in_contact[c, s], centroids, radii


def qhull_fallback(points: np.ndarray, normals: np.ndarray, in_contact: np.ndarray, centroid: np.ndarray,
                   radius: float, mu: float) -> Quality | None:
    """qhull's answer for a pair the kernel hands back (None with fewer than two contacts): the
    hull of the kernel's own joggled wrenches, so no larger joggle of qhull's can move the answer
    past the margin of the bounds (``wrench_space.support_bounds``) made from the same wrenches."""
    mask = np.asarray(in_contact, bool)
    if mask.sum() < 2:
        return None
    points, normals = np.nan_to_num(points), np.nan_to_num(normals, nan=1.0)
    return hull_quality(contact_wrenches(points[mask], normals[mask], centroid, radius, mu, CONE_EDGES),
                        perturbed=wrench_space.joggled_wrenches(points, normals, mask, centroid, radius, mu,
                                                                CONE_EDGES),
                        n_contacts=int(mask.sum()))


def _measure(quantity: str, result: ClosureResult, sdf: SignedDistanceBatch, pairs: np.ndarray,
             mu: float) -> tuple[np.ndarray, dict[str, int]]:
    """epsilon or volume of the (candidate, shape) ``pairs``: the compiled kernel for all, qhull for
    every pair it does not answer itself (DEGENERATE: e.g. too many wrenches for its tables, or no
    first simplex; FAILED: numerically awkward). Wrenches spanning < 6 dimensions have both 0.

    Also returns how many pairs went each way: the kernel's own answers (``kernel_ok``,
    ``kernel_no_closure``), those handed to qhull (``degenerate_to_qhull``, ``failed_to_qhull``)
    and what qhull made of them (``qhull_positive``, ``qhull_zero``, ``qhull_failed``: logged)."""
    if not np.isfinite(mu) or mu < 0:
        raise ValueError(f"friction coefficient mu must be finite and >= 0, got {mu}")
    points, normals, in_contact, centroids, radii = _pair_arrays(result, sdf, pairs)
    kernel = wrench_space.epsilon_batch if quantity == "epsilon" else wrench_space.volume_batch
    out, status = kernel(np.nan_to_num(points), np.nan_to_num(normals, nan=1.0), in_contact, centroids, radii,
                         float(mu), CONE_EDGES)
    counts = {"kernel_ok": int((status == wrench_space.OK).sum()),
              "kernel_no_closure": int((status == wrench_space.NO_CLOSURE).sum()),
              "degenerate_to_qhull": int((status == wrench_space.DEGENERATE).sum()),
              "failed_to_qhull": int((status == wrench_space.FAILED).sum()),
              "qhull_positive": 0, "qhull_zero": 0, "qhull_failed": 0}
    for i in np.flatnonzero((status == wrench_space.FAILED) | (status == wrench_space.DEGENERATE)):
        q = qhull_fallback(points[i], normals[i], in_contact[i], centroids[i], radii[i], mu)
        out[i] = getattr(q, quantity) if q is not None else 0.0
        counts["qhull_failed" if q is not None and q.failed else "qhull_positive" if out[i] > 0 else "qhull_zero"] += 1
    if counts["qhull_failed"]:
        log.warning("%s: qhull failed on %d of %d pairs handed back by the kernel (scored 0)", quantity,
                    counts["qhull_failed"], counts["degenerate_to_qhull"] + counts["failed_to_qhull"])
    log.debug("%s of %d pairs: %s", quantity, len(pairs), counts)
    return out, counts


BOUND_DIRECTIONS = 20   # nearest facets of each candidate's wrench space on the mean: the samples' bounds


def _bound_directions(mean_closure: ClosureResult, mean_sdf: SignedDistanceBatch, live: np.ndarray,
                      mu: float) -> np.ndarray:
    """(len(live), D, 6): the normals of each live candidate's D facets nearest the origin on the
    mean shape (zeros where the kernel handed the pair to qhull: no bound from it)."""
    pairs = np.stack([live, np.zeros_like(live)], axis=1)
    points, normals, in_contact, centroids, radii = _pair_arrays(mean_closure, mean_sdf, pairs)
    _, _, directions = wrench_space.epsilon_batch(np.nan_to_num(points), np.nan_to_num(normals, nan=1.0),
                                                  in_contact, centroids, radii, float(mu), CONE_EDGES,
                                                  directions=BOUND_DIRECTIONS)
    return directions


def epsilon_bounds(result: ClosureResult, sdf: SignedDistanceBatch, directions: np.ndarray,
                   mu: float = 1.0) -> np.ndarray:
    """C x S upper bounds on every pair's epsilon (``wrench_space.support_bounds``), each candidate's
    ``directions`` (C x D x 6) used on all its shapes."""
    C, S = result.touched.shape
    pairs = np.argwhere(np.ones((C, S), bool))
    points, normals, in_contact, centroids, radii = _pair_arrays(result, sdf, pairs)
    return wrench_space.support_bounds(np.nan_to_num(points), np.nan_to_num(normals, nan=1.0), in_contact,
                                       centroids, radii, float(mu), CONE_EDGES,
                                       directions[pairs[:, 0]]).reshape(C, S)


def _exact_prefix(bound: np.ndarray, held_back: np.ndarray, accepted: np.ndarray, top: int,
                  measure) -> tuple[np.ndarray, np.ndarray, int]:
    """The ranking (held-back candidates last, then best mean epsilon first, ties by index) exact as
    far as its ``top``-th accepted candidate, measuring as few candidates' epsilon as that needs.

    ``bound`` (C,) bounds each candidate's mean epsilon from above; ``measure(indices)`` returns
    their exact means. Order by the exact mean where it is known and by the bound elsewhere; while
    an unmeasured candidate is in the prefix up to the ``top``-th accepted one, measure every
    such one and order again. Once the prefix is all measured, an unmeasured candidate's true
    place is no earlier than its bound's, which is after the prefix. Returns the order (past
    the prefix by bound), which candidates were measured, and the prefix's length."""
    C = len(bound)
    value = bound.astype(float).copy()
    measured = np.zeros(C, bool)
    index = np.arange(C)
    while True:
        order = np.lexsort((index, -value, held_back))
        ok = np.cumsum(accepted[order])
        ends = np.flatnonzero(ok >= top) if top > 0 else np.array([-1])
        length = int(ends[0]) + 1 if len(ends) else (int(np.flatnonzero(accepted[order])[-1]) + 1
                                                     if accepted.any() else 0)
        need = order[:length][~measured[order[:length]]]
        if len(need) == 0:
            return order, measured, length
        value[need] = measure(need)
        measured[need] = True


def score_closures(result: ClosureResult, sdf: SignedDistanceBatch, mu: float = 1.0,
                   volume: bool | np.ndarray = True, epsilon: np.ndarray | None = None) -> Scores:
    """epsilon for every (candidate, shape) pair of a closure result (or only for the candidates
    in the boolean mask ``epsilon``; 0 for the rest), and volume for the candidates asked (all,
    none, or a boolean mask over candidates).

    epsilon comes from the compiled expanding-polytope kernel (``wrench_space``,
    ~0.1 ms a pair), with qhull for the rare pairs it hands back; volume needs each
    pair's whole hull, about 15x dearer (see ``wrench_volumes``)."""
    C, S = result.touched.shape
    asked = np.ones(C, bool) if epsilon is None else np.asarray(epsilon, bool)
    eps = np.zeros((C, S))
    pairs = np.argwhere(asked[:, None] & np.ones((1, S), bool))
    counts = {}
    if len(pairs):
        eps[pairs[:, 0], pairs[:, 1]], counts = _measure("epsilon", result, sdf, pairs, mu)
    wanted = np.ones(C, bool) if volume is True else np.zeros(C, bool) if volume is False else np.asarray(volume)
    return Scores(eps, wrench_volumes(result, sdf, wanted, mu), counts)


def wrench_volumes(result: ClosureResult, sdf: SignedDistanceBatch, candidates: np.ndarray,
                   mu: float = 1.0) -> np.ndarray:
    """Volume of the grasp wrench space for every shape of the candidates in the boolean
    mask ``candidates``; NaN for the others. C x S.

    The compiled whole-hull kernel (``wrench_space``, ~1.5 ms a pair, all cores)
    with qhull for the pairs it hands back."""
    C, S = result.touched.shape
    vol = np.full((C, S), np.nan)
    pairs = np.argwhere(np.asarray(candidates, bool)[:, None] & np.ones((1, S), bool))
    if len(pairs) == 0:
        return vol
    vol[pairs[:, 0], pairs[:, 1]] = _measure("volume", result, sdf, pairs, mu)[0]
    return vol


@dataclass
class PlanResult:
    grasps: list[Grasp]
    timings: dict = field(default_factory=dict)
    candidates: int = 0
    reached: int = 0      # candidates whose approach reached the mean shape
    rejected: list = field(default_factory=list)   # (rank, reason) of ranked grasps `accept` refused
    pairs_closed: int = 0  # (candidate, sample) pairs closed: the candidates that reach the mean
    pairs_scored: int = 0  # of those, the pairs whose epsilon was computed (``plan_grasps``: bounded)
    ranked_exactly: int = 0  # the ranking's first entries in their exact order (past them: by an upper bound)


def _contacts(mean_closure: ClosureResult, c: int) -> list[Contact]:
    """The touching links of candidate ``c`` on the mean shape. The kernel's normals are unit
    (renormalised here only if rounding left them off; a zero gradient gives no direction: dropped)."""
    contacts = []
    for i in np.flatnonzero(mean_closure.in_contact[c, 0]):
        n = mean_closure.contact_normals[c, 0, i]
        length = float(np.linalg.norm(n))
        if length < 1e-12:
            continue
        if abs(length - 1.0) > UNIT_TOL:
            n = n / length
        contacts.append(Contact(LINKS[CONTACT_LINK[i]], mean_closure.contact_points[c, 0, i], n))
    return contacts


def _grasp_record(rank: int, c: int, mean_closure: ClosureResult, scores: Scores, row: int) -> Grasp:
    """Candidate ``c``'s grasp; its per-sample scores are row ``row`` of ``scores``."""
    return Grasp(rank=rank, candidate=int(c), X_WP=mean_closure.X_WP[c, 0],
                 spread=float(mean_closure.joints[c, 0, 0]), joints=mean_closure.joints[c, 0],
                 contacts=_contacts(mean_closure, c), epsilon=scores.epsilon[row], volume=scores.volume[row])


def rank_candidates(scores: Scores, metric: str) -> np.ndarray:
    """Candidate indices, best mean first; ties by index."""
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r} (metrics: {', '.join(METRICS)})")
    mean = getattr(scores, metric).mean(axis=1)
    return np.lexsort((np.arange(len(mean)), -mean))


def plan_grasps(mean_sdf: SignedDistanceBatch, sample_sdf: SignedDistanceBatch, candidates: Candidates,
                metric: str = "epsilon", mu: float = 1.0, top: int | None = DEFAULT_TOP,
                accept=None, bounded: bool = True) -> PlanResult:
    """Algorithm 1: close every candidate on the mean, and those that reach it on each sample; rank
    by the mean over samples.

    Ranking by epsilon scores pairs with the expanding-polytope kernel and computes
    volumes only for the ``top`` grasps kept; ranking by volume needs every pair's
    whole hull and is several times slower. ``top=None`` keeps every grasp.

    ``bounded`` (epsilon, with a ``top``): a candidate's epsilon on the samples is only computed
    when it could rank among the kept grasps. Its support in the directions of its nearest
    facets on the mean shape bounds every sample's epsilon from above (``epsilon_bounds``), and
    a candidate whose bounded mean falls below the ``top``-th accepted grasp's exact mean cannot
    be kept (``_exact_prefix``). The kept grasps, their ranks and scores are those of scoring
    every pair; past the last kept grasp the ranking follows the bounds (``ranked_exactly``).

    ``accept(X_WP (K,4,4), joints (K,7), spread (K,), held_back (K,) bool) -> (ok (K,) bool,
    reasons)`` judges each grasp on its own (``held_back``: a stand-off grasp, closed from short
    of the shape; it is called once, on every candidate that reaches the mean, in candidate order)
    and filters the ranking before the ``top`` are kept (e.g. the table check), so refused grasps never
    crowd out executable ones; a grasp's ``rank`` stays its place in the whole ranking. Candidates
    with a stand-off (``Candidates.stop_travel``) rank after all the others."""
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r} (metrics: {', '.join(METRICS)})")
    if top is not None and top < 0:
        raise ValueError(f"top must be >= 0 (or None: every grasp), got {top}")
    timings = {}
    t = time.perf_counter()
    mean_closure = close_hand(candidates.X_WP, candidates.spread, mean_sdf, stop_travel=candidates.stop_travel)
    # A grasp that does not reach the mean shape is no grasp at all: its palm never gets there,
    # or (from a stand-off) its fingers close on air. Only the others are closed on the samples.
    live = np.flatnonzero(mean_closure.touched[:, 0] & mean_closure.in_contact[:, 0].any(axis=-1))
    sample_closure = close_hand(candidates.X_WP, candidates.spread, sample_sdf, stop_travel=candidates.stop_travel,
                                only=live)
    timings["closure"] = time.perf_counter() - t
    # Stand-off grasps (fingertips only, closed from short of the shape) come after every grasp
    # that reaches it: measured in Drake, they lift estimated shapes less often (E3).
    held_back = (np.isfinite(candidates.stop_travel[live]) if candidates.stop_travel is not None
                 else np.zeros(len(live), bool))
    ok, reasons = np.ones(len(live), bool), [None] * len(live)
    if accept is not None and len(live):
        ok, reasons = accept(mean_closure.X_WP[live, 0], mean_closure.joints[live, 0], mean_closure.joints[live, 0, 0],
                             held_back)
        ok = np.asarray(ok, bool)
    t = time.perf_counter()
    S = len(sample_sdf)
    if bounded and metric == "epsilon" and top is not None:
        live_scores, order, ranked_exactly = _bounded_scores(mean_closure, mean_sdf, sample_closure, sample_sdf, live,
                                                             held_back, ok, top, mu, timings)
    else:
        live_scores = score_closures(sample_closure, sample_sdf, mu, volume=metric == "volume")
        mean = getattr(live_scores, metric).mean(axis=1)
        order, ranked_exactly = np.lexsort((np.arange(len(live)), -mean, held_back)), len(live)
    # ``quality``: epsilon itself; the bounds that spared most of it are ``epsilon_bounds``, apart.
    timings["quality"] = time.perf_counter() - t - timings.get("epsilon_bounds", 0.0)
    # Positions in ``order`` are rows of ``live``; since ``live`` is increasing, ties by row are
    # ties by candidate index.
    reached = len(order)
    rejected = [(r, reasons[order[r]]) for r in range(reached) if not ok[order[r]]]
    ranks = [r for r in range(reached) if ok[order[r]]]
    rows = [int(order[r]) for r in ranks]
    if top is not None:
        rows, ranks = rows[:top], ranks[:top]
    if metric != "volume":
        t = time.perf_counter()
        kept = np.zeros(len(live), bool)
        kept[rows] = True
        live_scores.volume = wrench_volumes(sample_closure, sample_sdf, kept, mu)
        timings["volume_of_kept"] = time.perf_counter() - t
    grasps = [_grasp_record(r, int(live[row]), mean_closure, live_scores, row) for r, row in zip(ranks, rows)]
    scored = int(np.isfinite(live_scores.epsilon).all(axis=1).sum()) * S
    return PlanResult(grasps, timings, len(candidates), reached, rejected, pairs_closed=int(live.size * S),
                      pairs_scored=scored, ranked_exactly=ranked_exactly)


def _bounded_scores(mean_closure: ClosureResult, mean_sdf: SignedDistanceBatch, sample_closure: ClosureResult,
                    sample_sdf: SignedDistanceBatch, live: np.ndarray, held_back: np.ndarray, ok: np.ndarray,
                    top: int, mu: float, timings: dict) -> tuple[Scores, np.ndarray, int]:
    """``plan_grasps``' scores when only the candidates that could be kept are measured: epsilon
    of every sample for those (NaN for the rest), the ranking, and how far it is exact."""
    t = time.perf_counter()
    directions = _bound_directions(mean_closure, mean_sdf, live, mu)
    bound = epsilon_bounds(sample_closure, sample_sdf, directions, mu).mean(axis=1)
    timings["epsilon_bounds"] = time.perf_counter() - t
    S = len(sample_sdf)
    eps = np.full((len(live), S), np.nan)
    status: dict[str, int] = {}

    def measure(rows: np.ndarray) -> np.ndarray:
        pairs = np.stack([np.repeat(rows, S), np.tile(np.arange(S), len(rows))], axis=1)
        values, counts = _measure("epsilon", sample_closure, sample_sdf, pairs, mu)
        eps[rows] = values.reshape(len(rows), S)
        for k, v in counts.items():
            status[k] = status.get(k, 0) + v
        return eps[rows].mean(axis=1)

    order, _, length = _exact_prefix(bound, held_back, ok, top, measure)
    return Scores(eps, np.full((len(live), S), np.nan), status), order, length


def anneal_candidates(mean_sdf: SignedDistanceBatch, bounds: np.ndarray, chains: int = 32, steps: int = 25,
                      metric: str = "epsilon", mu: float = 1.0, seed: int = 0, scale: float = 1.5,
                      min_height: float | None = None, temperature: float = 0.05, up=(0.0, 0.0, 1.0),
                      approach_points: str = DEFAULT_APPROACH_POINTS) -> Candidates:
    """Simulated annealing over (azimuth, elevation, roll, spread) on the mean shape.

    ``chains`` parallel chains with Metropolis acceptance and a geometric
    cooling schedule; returns each chain's best state as a candidate (fewer,
    better candidates than the uniform grid, for the robust evaluation)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(bounds, float)
    centre, half = (lo + hi) / 2, (hi - lo) / 2 * scale
    limits = np.array([[0, 2 * np.pi], [0, np.deg2rad(85)], [0, np.pi], [0, np.pi / 2]])
    state = rng.uniform(limits[:, 0], limits[:, 1], size=(chains, 4))

    def energy(params: np.ndarray) -> np.ndarray:
        cands = candidates_from_params(centre, half, params, min_height, up, approach_points)
        closure = close_hand(cands.X_WP, cands.spread, mean_sdf)
        return getattr(score_closures(closure, mean_sdf, mu, volume=metric == "volume"), metric)[:, 0]

    value = energy(state)
    best, best_value = state.copy(), value.copy()
    step_size = np.array([0.6, 0.3, 0.5, 0.4])
    for k in range(steps):
        temp = temperature * (0.85 ** k) * max(float(value.max()), 1e-3)
        proposal = state + rng.normal(0, 1, state.shape) * step_size * (0.9 ** k)
        proposal[:, 0] %= 2 * np.pi
        proposal[:, 1:] = np.clip(proposal[:, 1:], limits[1:, 0], limits[1:, 1])
        new = energy(proposal)
        accept = (new >= value) | (rng.random(chains) < np.exp((new - value) / max(temp, 1e-9)))
        state[accept], value[accept] = proposal[accept], new[accept]
        better = value > best_value
        best[better], best_value[better] = state[better], value[better]
    return candidates_from_params(centre, half, best, min_height, up, approach_points)


def default_candidates(bounds: np.ndarray, count: int = DEFAULT_CANDIDATES, min_height: float | None = None,
                       up=(0.0, 0.0, 1.0), approach_points: str = DEFAULT_APPROACH_POINTS,
                       top_down: bool = False, footprint: np.ndarray | None = None) -> Candidates:
    """About ``count`` candidates, by one rule for every count: the ``uniform_candidates`` grid
    (4 rolls x 3 spreads a direction) whose direction count is nearest ``count / 12``, as
    elevations even from 0 to 80 degrees (one: 30) x azimuths, cut to ``count`` where it comes
    out larger. For 600 that is the paper's grid (5 elevations x 10 azimuths), bit for bit, so
    every other count is the same family.
    ``approach_points``: see ``candidates`` ("both": about ``count`` of each placement);
    ``top_down``: followed by ``candidates.top_down_candidates`` (216 more); ``footprint`` (the
    shape's occupied points): followed by ``candidates.pinch_candidates`` of them (60 more)."""
    if footprint is not None:
        return merged(default_candidates(bounds, count, min_height, up, approach_points, top_down),
                      pinch_candidates(footprint, up=up))
    if top_down:
        return merged(default_candidates(bounds, count, min_height, up, approach_points),
                      top_down_candidates(bounds, up=up))
    if approach_points == "both":
        grid = dict(count=count, min_height=min_height, up=up)
        return merged(default_candidates(bounds, approach_points="ellipsoid", **grid),
                      default_candidates(bounds, approach_points="radial", **grid))
    n_dir = max(1, int(round(count / 12)))
    n_el = max(1, int(round(np.sqrt(n_dir / 2))))
    n_az = max(1, int(round(n_dir / n_el)))
    elevations = np.linspace(0, 80, n_el) if n_el > 1 else [30.0]
    c = uniform_candidates(bounds, n_azimuth=n_az, elevations_deg=elevations, min_height=min_height, up=up,
                           approach_points=approach_points)
    return Candidates(c.X_WP[:count], c.spread[:count])
