"""What `run` prints about a trial's ``result.json``."""

from __future__ import annotations

HELD_SCORE = 0.5   # planning.grasp_rollout.HELD_SCORE (not imported: the command line starts light)


def trial_report_lines(r: dict) -> list[str]:
    """What `run` prints about a trial's ``result.json``: the ranking, the grasp chosen and why
    better ones were not, a warning when even that one has no force closure, the verdict."""
    if r["status"] == "executed":
        verdict = "EXECUTED on hardware: judge whether the object stayed in the hand"
    elif r["status"] == "planned":
        verdict = "PLANNED (not executed: --until planning)"
    elif r["success"]:
        verdict = "SUCCESS: the object stayed in the hand"
    else:
        verdict = f"FAILURE: {r['reason']}" + (f" (during {r['stage']})" if r["stage"] else "")
    if r["plan_failure"]:
        verdict += f"; {r['plan_failure']}"
    if r["reason"] == "plan_late":    # hardware: no plan in time, so nothing ranked or chosen to tell
        return [verdict]
    chosen = r["chosen_grasp"]
    why = ", ".join(f"{k} {v}" for k, v in r["rejected"]["by_reason"].items())
    if r.get("grasps_given"):
        lines = [f"{r['method']} ({r['samples']} sample(s)): {r['grasps_given']} grasp(s) given (--grasps), "
                 "tried in order; none ranked"]
    else:
        lines = [f"{r['method']} ({r['samples']} sample(s)): {r['grasps_ranked']} of {r['candidates']} candidates "
                 f"reached the mean shape and were ranked; the table check drops "
                 f"{r['table_check_rejections_in_whole_ranking']} of them"]
    if chosen:
        verb = "chose (not executed)" if r["status"] == "planned" else "executed"
        lines.append(f"{verb} #{chosen['rank']} (ranks count from 0; mean epsilon {chosen['mean_epsilon']:.4f})"
                     + (f"; the {r['rejected']['count']} ranked above it were rejected: {why}" if why else ""))
        rollout = chosen.get("rollout")
        if rollout:
            lines.append(f"tried in Drake first on {len(rollout)} shape(s): rollout score {chosen['mean_rollout']:.2f}"
                         + ("" if min(rollout) > HELD_SCORE else " (none tried held; the best-scoring one)"))
        if not chosen["mean_epsilon"] > 0 and not (rollout and min(rollout) > HELD_SCORE):
            lines.append("warning: no grasp the robot can execute is in force closure on the estimated shape "
                         "(mean epsilon 0); this one is the best left and is likely to fail")
    else:
        lines.append(f"none executed: {why}")
    return lines + [verdict]
