"""Grasp quality from contacts: friction cones -> wrenches -> L1 grasp wrench space -> epsilon, volume.

GraspIt's conventions, as the paper used them: point contacts with Coulomb
friction (mu = 1.0 by default) linearised as an 8-edge cone, unit normal
force; torques divided by the object's largest centroid-to-surface distance;
the L1 grasp wrench space is the convex hull (qhull) of all cone-edge
wrenches. epsilon is the radius of the largest origin-centred ball inside it
(0 when the origin is not strictly inside: no force closure); v is its volume.

This is the reference, one qhull per grasp (~5 ms): ``quality --mesh`` on a few
grasps and the fallback for the compiled kernels in ``wrench_space``, which
score thousands of grasps with the same wrenches and agree with it to ~1e-6.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

CONE_EDGES = 8


log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Quality:
    epsilon: float
    volume: float
    failed: bool = False   # qhull could not build the hull (logged); epsilon and volume are then 0


def friction_cone(normal_out: np.ndarray, mu: float, edges: int = CONE_EDGES,
                  reference: np.ndarray | tuple | None = None) -> np.ndarray:
    """Unit-normal-force cone edges (edges x 3) pushing into the object (against its outward normal).

    The first edge leans towards ``reference`` (projected on the tangent plane);
    passing a vector that moves with the object (the lever arm) keeps the
    discretised cone, and so epsilon and volume, invariant to rigid motions."""
    n = -np.asarray(normal_out, dtype=float)
    n /= np.linalg.norm(n)
    t1 = None
    references = [] if reference is None else (reference if isinstance(reference, tuple) else (reference,))
    for ref in references:  # the first one not parallel to the normal
        ref = np.asarray(ref, float)
        tangent = ref - (ref @ n) * n
        if np.linalg.norm(tangent) > 1e-6 * max(np.linalg.norm(ref), 1e-12):
            t1 = tangent / np.linalg.norm(tangent)
            break
    if t1 is None:
        helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        t1 = np.cross(n, helper)
        t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    angles = 2 * np.pi * np.arange(edges) / edges
    return n + mu * (np.cos(angles)[:, None] * t1 + np.sin(angles)[:, None] * t2)


def contact_wrenches(points: np.ndarray, normals_out: np.ndarray, centroid: np.ndarray, max_radius: float,
                     mu: float = 1.0, edges: int = CONE_EDGES, torsion_radius: float = 0.0) -> np.ndarray:
    """All cone-edge wrenches (K*edges x 6): force and torque / max_radius.

    With ``torsion_radius`` > 0 each contact is a soft finger (``soft_finger_twists``) and adds
    two wrenches: its unit normal force with the largest twist either way about the normal."""
    rows = []
    points = np.asarray(points, float)
    for i, (p, n) in enumerate(zip(points, np.asarray(normals_out, float))):
        # References that move with the object: the lever arm, else the way to the next contact.
        f = friction_cone(n, mu, edges, reference=(p - centroid, points[(i + 1) % len(points)] - p))
        tau = np.cross(p - centroid, f) / max_radius
        rows.append(np.hstack([f, tau]))
        rows += [w[None] for w in soft_finger_twists(p, n, centroid, mu, torsion_radius, max_radius)]
    return np.vstack(rows) if rows else np.zeros((0, 6))


def soft_finger_twists(point: np.ndarray, normal_out: np.ndarray, centroid: np.ndarray, mu: float,
                       torsion_radius: float, max_radius: float = 1.0) -> list[np.ndarray]:
    """A soft finger's two extra wrenches: unit normal force with a twist of +-``mu *
    torsion_radius`` about the normal (none for a point contact, ``torsion_radius`` 0).

    With the cone edges they span the linear soft-finger model: tangential force over mu plus
    twist over (mu * torsion_radius) at most the normal force, a diamond inside the elliptic limit
    surface (conservative). ``torsion_radius`` is an effective lever: a uniform-pressure disc of
    radius a gives 2/3 a."""
    if not np.isfinite(torsion_radius) or torsion_radius < 0:
        raise ValueError(f"torsion_radius must be finite and >= 0, got {torsion_radius}")
    if torsion_radius == 0:
        return []
    inward = -np.asarray(normal_out, float) / np.linalg.norm(normal_out)
    tau = np.cross(np.asarray(point, float) - centroid, inward)
    return [np.hstack([inward, (tau + s * mu * torsion_radius * inward) / max_radius]) for s in (1.0, -1.0)]


def grasp_quality(points: np.ndarray, normals_out: np.ndarray, centroid: np.ndarray, max_radius: float,
                  mu: float = 1.0, torsion_radius: float = 0.0) -> Quality:
    """epsilon and volume of the L1 grasp wrench space of the given contacts (soft fingers with
    ``torsion_radius`` > 0, see ``soft_finger_twists``; the planner ranks with point contacts)."""
    return hull_quality(contact_wrenches(points, normals_out, centroid, max_radius, mu, torsion_radius=torsion_radius),
                        n_contacts=len(points))


def hull_quality(wrenches: np.ndarray, perturbed: np.ndarray | None = None, n_contacts: int = 0) -> Quality:
    """epsilon and volume of the convex hull of ``wrenches`` (0 if they span < 6 dimensions).

    qhull joggles the wrenches itself ("QJ"), and joggles more after a precision error. Given
    ``perturbed`` (the same wrenches already joggled, as the compiled kernel does), the hull is
    theirs with no further joggle: the planner's fallback then answers for exactly the wrenches
    its epsilon bounds were computed from."""
    w = np.asarray(wrenches, float)
    if len(w) < 7 or np.linalg.matrix_rank(w - w.mean(axis=0), tol=1e-9) < 6:
        return Quality(0.0, 0.0)  # the wrenches span fewer than 6 dimensions: no volume, no closure
    try:
        if perturbed is None:
            # Joggled input: the eight edges of one cone are coplanar, and qhull is
            # about 40 % faster on that degenerate input when it may perturb it
            # (by ~1e-11, far below what changes epsilon or v).
            hull = ConvexHull(w, qhull_options="QJ")
        else:   # already in general position: qhull's exact pre-merge, no joggle of its own
            hull = ConvexHull(np.asarray(perturbed, float), qhull_options="Qx")
    except QhullError as exc:
        log.warning("qhull failed on %d wrenches of %d contacts (scored 0): %s", len(w), n_contacts,
                    str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__)
        return Quality(0.0, 0.0, failed=True)
    # Facets: normal . x + offset <= 0 inside; the origin's distance to a facet is -offset.
    distances = -hull.equations[:, -1]
    epsilon = float(distances.min()) if np.all(distances > 1e-12) else 0.0
    return Quality(epsilon, float(hull.volume))


def resists_loads(points: np.ndarray, normals_out: np.ndarray, centroid: np.ndarray, loads: np.ndarray,
                  mu: float = 1.0, torsion_radius: float = 0.0, edges: int = CONE_EDGES) -> bool:
    """Can the contacts balance each of ``loads`` (K x 6: force, torque about ``centroid``) with
    forces inside their friction cones, however hard the hand squeezes? Unlike epsilon, which asks
    this of every wrench, it asks only of the given ones, e.g. the object's weight in six directions
    (``bench fidelity``'s hold test). ``torsion_radius`` > 0 makes each contact a soft finger
    (``soft_finger_twists``, the same model epsilon uses). Contacts with a zero or non-finite normal
    are left out. Linear programs, scipy's HiGHS."""
    from scipy.optimize import linprog

    points, normals_out = np.asarray(points, float), np.asarray(normals_out, float)
    centroid = np.asarray(centroid, float)
    if not np.isfinite(mu) or mu < 0:
        raise ValueError(f"friction coefficient mu must be finite and >= 0, got {mu}")
    if not np.isfinite(torsion_radius) or torsion_radius < 0:
        raise ValueError(f"torsion_radius must be finite and >= 0, got {torsion_radius}")
    keep = np.all(np.isfinite(points), axis=1) & np.all(np.isfinite(normals_out), axis=1)
    keep[keep] = np.linalg.norm(normals_out[keep], axis=1) > 1e-12
    points, normals_out = points[keep], normals_out[keep]
    if len(points) == 0:
        return False
    columns = []
    for p, n in zip(points, normals_out):
        for f in friction_cone(n, mu, edges, reference=(p - centroid,)):
            columns.append(np.hstack([f, np.cross(p - centroid, f)]))
        columns += soft_finger_twists(p, n, centroid, mu, torsion_radius)
    G = np.array(columns).T
    for load in np.atleast_2d(np.asarray(loads, float)):
        result = linprog(np.zeros(G.shape[1]), A_eq=G, b_eq=-load, bounds=(0, None), method="highs")
        if result.status == 2:      # infeasible: these contacts cannot balance this load
            return False
        if result.status != 0:
            raise RuntimeError(f"the load-balance linear program did not finish: {result.message}")
    return True
