"""One pose judged both ways: the planner's closure against Drake's, and the reasons they part."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import trimesh

from usn_drake.benchmarks.fidelity.judge import DrakeClosure, DrakeHandJudge
from usn_drake.benchmarks.fidelity.penetration import penetration
from usn_drake.benchmarks.fidelity.planned import planner_closes_with_torsion, planner_holds_with_torsion, planner_poses
from usn_drake.benchmarks.fidelity.settings import HOLD_LOADS, PUSHED_AWAY, SINK_REPORTED, TARGET_JOINT_ERROR_DEG
from usn_drake.grasping.closure import LINKS
from usn_drake.grasping.hand_model import FINGERS
from usn_drake.robots.barrett import DISTAL_COUPLING_OFFSET


@dataclass
class PoseComparison:
    object: str
    candidate: int
    spread: float
    planner_joints: np.ndarray          # 6 (rad)
    drake_joints: np.ndarray            # 6 (rad)
    planner_touching: dict[str, bool]   # LINKS
    drake: DrakeClosure
    planner_epsilon: float
    sink_planned: dict[str, float]      # depth (m) of each part at the planner's closed pose
    sink_open: dict[str, float]         # ... with the hand open at the planned palm pose
    diagnosis: list[str] = field(default_factory=list)
    # Torsion radius (m) -> can the planner's contacts, as soft fingers, resist the hold test's loads?
    planner_holds_with_torsion: dict[float, bool] = field(default_factory=dict)
    # Torsion radius (m) -> is the grasp force closure (epsilon > 0) with soft-finger contacts?
    planner_closes_with_torsion: dict[float, bool] = field(default_factory=dict)

    @property
    def joint_error_deg(self) -> np.ndarray:
        return np.rad2deg(np.abs(self.planner_joints - self.drake_joints))

    @property
    def first_touch_error_deg(self) -> np.ndarray:
        """|planner - Drake at the finger's first touch| (6, NaN where Drake's finger never touched)."""
        return np.rad2deg(np.abs(self.planner_joints - self.drake.first_touch))

    @property
    def links_agree(self) -> np.ndarray:
        """Per planner link: do both touch? The planner's palm link is everything rigid with the
        palm while the fingers close (palm face, thumb housing, knuckles), so Drake's palm counts
        as touching when any of those bodies does."""
        return self._agree(self.drake.touching)

    @property
    def links_agree_settled(self) -> np.ndarray:
        """The same once a ``still`` object was freed and settled in the grip (the fingers' squeeze
        can pull it onto the palm, which a locked object never touches unless pressed)."""
        return self._agree(self.drake.touching_settled or self.drake.touching)

    def _agree(self, touching: dict[str, bool]) -> np.ndarray:
        drake = dict(touching)
        drake["palm"] = drake["palm"] or drake["f1_knuckle"] or drake["f2_knuckle"]
        return np.array([self.planner_touching[l] == drake[l] for l in LINKS])

    @property
    def planner_closure(self) -> bool:
        return self.planner_epsilon > 0

    @property
    def closure_agrees(self) -> bool:
        return self.planner_closure == bool(self.drake.held)

    @property
    def badness(self) -> float:
        """For ordering disagreements: a closure verdict counts most, then links, then degrees."""
        return 100.0 * (not self.closure_agrees) + 20.0 * (~self.links_agree).sum() + self.joint_error_deg.sum()


def diagnose(c: PoseComparison) -> list[str]:
    """Short reasons, ``"kind: detail"``, for where the planner and Drake part ways on one pose."""
    out = []
    sunk = {p: d for p, d in c.sink_open.items() if d > SINK_REPORTED}
    if "palm" in sunk:
        out.append(f"palm sinks: the planner's palm is {1000 * sunk['palm']:.1f} mm inside the object at X_WP")
    knuckles = [p for p in ("f1_knuckle", "f2_knuckle") if p in sunk]
    if knuckles:
        out.append(f"knuckle sinks: {'/'.join(knuckles)} {1000 * max(sunk[k] for k in knuckles):.1f} mm inside "
                   "the object at X_WP")
    sunk_links = [p for p, d in c.sink_planned.items() if d > SINK_REPORTED and p in LINKS and p != "palm"]
    if sunk_links:
        out.append("link sinks: the planner closes " + ", ".join(f"{p} {1000 * c.sink_planned[p]:.1f} mm"
                                                               for p in sunk_links) + " into the object")
    if c.drake.pushed > PUSHED_AWAY:
        out.append(f"object pushed away: Drake's free object moved {100 * c.drake.pushed:.1f} cm while closing")
    err, first = c.joint_error_deg, c.first_touch_error_deg
    for i, f in enumerate(FINGERS):
        prox, dist = err[2 * i], err[2 * i + 1]
        link_p, link_d = f"f{f}_proximal", f"f{f}_distal"
        planner_free = not (c.planner_touching[link_p] or c.planner_touching[link_d])
        drake_free = not (c.drake.touching[link_p] or c.drake.touching[link_d])
        if planner_free and drake_free:
            if max(prox, dist) > TARGET_JOINT_ERROR_DEG:
                out.append(f"free finger: f{f} touches nothing; the planner closes it to the joint limit, "
                           f"Drake's motor to {np.rad2deg(c.drake_joints[2 * i]):.0f} deg")
        elif prox > TARGET_JOINT_ERROR_DEG:
            at_touch = first[2 * i]
            out.append(f"finger stops elsewhere: f{f} proximal {prox:.0f} deg off"
                       + (f" ({at_touch:.0f} deg off when Drake's finger first touched: squeezed on after)"
                          if np.isfinite(at_touch) and at_touch < prox - TARGET_JOINT_ERROR_DEG else ""))
        elif dist > TARGET_JOINT_ERROR_DEG:
            out.append(f"distal breakaway differs: f{f} distal {dist:.0f} deg off")
    for l, agree in zip(LINKS, c.links_agree):
        if not agree:
            out.append(f"planner contact Drake lacks: {l}" if c.planner_touching[l] else
                       f"Drake contact the planner misses: {l} ({c.drake.force[l]:.1f} N)")
    if not c.closure_agrees:
        out.append(f"closure: planner force closure (eps {c.planner_epsilon:.3f}), Drake drops it "
                   f"({c.drake.failed_direction})" if c.planner_closure else
                   "closure: planner no force closure, Drake holds in all six directions")
    return out


def compare_object(name: str, mesh: trimesh.Trimesh, poses: int, mu: float = 1.0, progress=None,
                   object_motion: str = "free", object_modulus: float | None = None,
                   hold_loads: tuple[float, ...] = HOLD_LOADS) -> dict:
    """Planner vs Drake on ``poses`` palm poses of one object: per-pose comparisons and timings."""
    t = time.perf_counter()
    planned, sdf = planner_poses(mesh, poses, mu)
    t_planner = time.perf_counter() - t
    judge = DrakeHandJudge(name, mesh, object_motion=object_motion, object_modulus=object_modulus,
                           hold_loads=hold_loads)
    rows = []
    for k in range(len(planned.index)):
        drake = judge.close(planned.X_WP[k], planned.spread[k])
        j = planned.joints[k]
        open_joints = np.concatenate([[j[0]], np.tile([0.0, DISTAL_COUPLING_OFFSET], 3)])
        c = PoseComparison(name, int(planned.index[k]), float(planned.spread[k]), j[1:].copy(), drake.joints,
                           dict(zip(LINKS, map(bool, planned.in_contact[k]))), drake, float(planned.epsilon[k]),
                           penetration(sdf, planned.X_WP[k], j), penetration(sdf, planned.X_WP[k], open_joints),
                           planner_holds_with_torsion=planner_holds_with_torsion(planned, k, mesh, mu),
                           planner_closes_with_torsion=planner_closes_with_torsion(planned, k, sdf, mu))
        c.diagnosis = diagnose(c)
        rows.append(c)
        if progress:
            progress(f"{name} pose {k + 1}/{len(planned.index)}: joint error {np.median(c.joint_error_deg):.1f} deg,"
                     f" links {c.links_agree.mean():.2f}, planner closure {c.planner_closure} / Drake held "
                     f"{drake.held} ({drake.wall_time:.1f} s)")
    return {"name": name, "planned": planned, "rows": rows, "planner_s": t_planner,
            "drake_s": sum(r.drake.wall_time for r in rows), "sim_s": sum(r.drake.sim_time for r in rows)}
