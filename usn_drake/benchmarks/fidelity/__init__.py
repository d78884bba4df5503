"""Drake as the judge of the planner's closure (``usn-drake bench fidelity``).

The planner closes a kinematic Barrett hand on a signed-distance grid and
scores the contacts it finds (``grasping.closure``, ``grasping.planner``).
Here the same palm poses are closed by the simulated hand Drake runs in a
trial, and the two answers are compared:

* **the Drake closure**: a plant with the BH8-282 alone (``models/barrett/bh282.sdf``),
  its palm frame ``bh_palm`` welded at the planner's contact pose ``X_WP``, the
  object a free body with the station's compliant hydroelastic convex pieces,
  gravity off, discrete SAP at the station's time step; the hand driven by the
  station's Barrett driver (plant PD actuators, ``BarrettMotorsToDesiredState``)
  with the spread set and the three flexion motors ramped to the trial's close
  angle over the trial's close duration, then held;
* **joint angles**: proximal and distal of each finger, planner vs Drake;
* **links touching**: the planner's ``in_contact`` per link vs Drake's contact
  results per hand body (hydroelastic and point pairs);
* **force closure**: planner epsilon > 0 on the true shape vs a hold test: from
  the closed state, a 1 g force on the object's centre of mass along each of
  +-x, +-y, +-z of the world in turn (the palm stays welded, the fingers keep
  their command); held when the object stays within ``HOLD_TOLERANCE`` of where
  it was held in all six.

Poses come from the planner's own 600 candidates closed on the true mesh:
those that reach it, half with force closure and half without where the
object has both, spread evenly over the candidate list.

What Drake finds that the planner does not model is named for each
disagreement (``comparison.diagnose``): the palm, a knuckle or a link sinking into the
object at the planned pose (more than 1 mm: the planner's spheres leave at most
0.5 mm, the object's distance grid adds its own error), a free finger stopping
at the motor's close angle instead of the joint limit, breakaway of the distal
link, and the free object being pushed away while the fingers close. The
planner's palm link is the palm face, the thumb housing and both knuckles.

The modules, in the order a pose goes through them: ``settings`` (the fixed
choices and targets), ``planned`` (the planner's poses and verdicts),
``penetration`` (what sinks), ``hand_scene`` (the hand-alone closure scene),
``judge`` (closing it in Drake), ``hold`` (the hold test), ``comparison`` (one
pose both ways, and why they part), ``report`` (the summaries and JSON rows),
``benchmark`` (the whole run).
"""

from usn_drake.benchmarks.fidelity.benchmark import bench_fidelity
from usn_drake.benchmarks.fidelity.comparison import PoseComparison, compare_object, diagnose
from usn_drake.benchmarks.fidelity.judge import DrakeClosure, DrakeHandJudge
from usn_drake.benchmarks.fidelity.penetration import hand_part_points, penetration
from usn_drake.benchmarks.fidelity.planned import (
    PlannerPoses,
    choose_poses,
    planner_closes_with_torsion,
    planner_holds_with_torsion,
    planner_poses,
)
from usn_drake.benchmarks.fidelity.report import hold_ladder
from usn_drake.benchmarks.fidelity.settings import (
    DEFAULT_OBJECTS,
    DEFAULT_POSES,
    HAND_PARTS,
    HOLD_DIRECTIONS,
    HOLD_LOADS,
    HOLD_TOLERANCE,
    OBJECT_MOTIONS,
    TORSION_RADII,
    check_hold_loads,
    check_object_modulus,
)

__all__ = ["DEFAULT_OBJECTS", "DEFAULT_POSES", "HAND_PARTS", "HOLD_DIRECTIONS", "HOLD_LOADS", "HOLD_TOLERANCE",
           "OBJECT_MOTIONS", "TORSION_RADII", "DrakeClosure", "DrakeHandJudge", "PlannerPoses", "PoseComparison",
           "bench_fidelity", "check_hold_loads", "check_object_modulus", "choose_poses", "compare_object",
           "diagnose", "hand_part_points", "hold_ladder", "penetration", "planner_closes_with_torsion",
           "planner_holds_with_torsion", "planner_poses"]
