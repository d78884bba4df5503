"""The planner's side of the fidelity benchmark: its candidates closed on the true mesh, the
poses chosen from them, and its own verdicts on whether each grasp holds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from usn_drake.benchmarks.fidelity.settings import HOLD_DIRECTIONS, TORSION_RADII
from usn_drake.grasping.closure import ClosureResult, close_hand


@dataclass
class PlannerPoses:
    """The chosen candidates closed on the true mesh by the planner."""

    index: np.ndarray          # K candidate indices (into the 600)
    X_WP: np.ndarray           # K x 4 x 4 palm poses at contact
    spread: np.ndarray         # K
    joints: np.ndarray         # K x 7 (spread, prox1, dist1, ...)
    in_contact: np.ndarray     # K x 7: which links touch (LINKS order)
    epsilon: np.ndarray        # K, on the true shape
    candidates: int = 0
    reached: int = 0
    closure_fraction: float = 0.0   # of the reached candidates
    contact_points: np.ndarray | None = None    # K x slots x 3 on the mesh (NaN where none)
    contact_normals: np.ndarray | None = None   # K x slots x 3, outward
    contact_slots: np.ndarray | None = None     # K x slots bool: in contact


def choose_poses(closure: ClosureResult, epsilon: np.ndarray, count: int) -> np.ndarray:
    """``count`` reached candidates, half with epsilon > 0 and half without where both kinds
    exist (the rest from the other kind), each half spread evenly over the candidate list."""
    reached = np.flatnonzero(closure.touched[:, 0])
    good, bad = reached[epsilon[reached] > 0], reached[epsilon[reached] <= 0]
    n_good = min(len(good), max(count // 2, count - len(bad)))
    n_bad = min(len(bad), count - n_good)

    def spaced(items: np.ndarray, n: int) -> np.ndarray:
        if n <= 0:
            return np.zeros(0, int)
        return items[np.unique(np.linspace(0, len(items) - 1, n).round().astype(int))]

    return np.sort(np.concatenate([spaced(good, n_good), spaced(bad, n_bad)]))


def planner_poses(mesh: trimesh.Trimesh, count: int, mu: float = 1.0) -> tuple[PlannerPoses, object]:
    """The planner's 600 candidates around ``mesh`` closed on its signed distances; ``count`` of
    those that reach it (see ``choose_poses``). Returns the poses and the signed-distance grid."""
    from usn_drake.grasping.mesh_contacts import contacts_on_mesh
    from usn_drake.grasping.planner import default_candidates, score_closures
    from usn_drake.grasping.sdf import sdf_from_mesh

    sdf = sdf_from_mesh(mesh)
    cands = default_candidates(np.asarray(mesh.bounds))
    closure = contacts_on_mesh(close_hand(cands.X_WP, cands.spread, sdf), mesh)
    eps = score_closures(closure, sdf, mu, volume=False).epsilon[:, 0]
    pick = choose_poses(closure, eps, count)
    reached = closure.touched[:, 0]
    return PlannerPoses(pick, closure.X_WP[pick, 0], cands.spread[pick], closure.joints[pick, 0],
                        closure.link_touching[pick, 0], eps[pick], len(cands), int(reached.sum()),
                        float((eps[reached] > 0).mean()) if reached.any() else 0.0,
                        closure.contact_points[pick, 0], closure.contact_normals[pick, 0],
                        closure.in_contact[pick, 0]), sdf


def planner_holds_with_torsion(planned: PlannerPoses, k: int, mesh: trimesh.Trimesh, mu: float) -> dict[float, bool]:
    """Whether pose ``k``'s planner contacts resist the hold test's six loads (the object's weight
    along +-x, +-y, +-z at its centre of mass) as point contacts (0) and as soft fingers of each
    ``TORSION_RADII``: Drake's contact patches resist twists that epsilon's point contacts do not."""
    from usn_drake.grasping.quality import resists_loads

    m = planned.contact_slots[k]
    loads = np.hstack([np.asarray(list(HOLD_DIRECTIONS.values()), float), np.zeros((len(HOLD_DIRECTIONS), 3))])
    return {r: resists_loads(planned.contact_points[k][m], planned.contact_normals[k][m], mesh.center_mass,
                             loads, mu, r) for r in (0.0,) + TORSION_RADII}


def planner_closes_with_torsion(planned: PlannerPoses, k: int, sdf, mu: float) -> dict[float, bool]:
    """Whether pose ``k``'s planner contacts are force closure (epsilon > 0, qhull, on the planner's
    torque scale) as soft fingers of each ``TORSION_RADII``; 0 is the planner's own verdict."""
    from usn_drake.grasping.quality import contact_wrenches, grasp_quality
    from usn_drake.grasping.wrench_space import ZERO

    m = planned.contact_slots[k]
    points, normals = planned.contact_points[k][m], planned.contact_normals[k][m]
    stats = sdf.stats[0]
    out = {0.0: bool(planned.epsilon[k] > 0)}
    for r in TORSION_RADII:
        if len(points) < 2:
            out[r] = False
            continue
        scale = np.abs(contact_wrenches(points, normals, stats.centroid, stats.max_radius, mu, torsion_radius=r)).max()
        eps = grasp_quality(points, normals, stats.centroid, stats.max_radius, mu, torsion_radius=r).epsilon
        out[r] = bool(eps > ZERO * scale)   # the kernel's threshold: qhull's joggle leaves ~1e-10 on the boundary
    return out
