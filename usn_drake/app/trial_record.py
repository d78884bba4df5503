"""What a played trial comes to: its verdict and result.json's record of it.

``app.trial_run`` plays the trial; this module reads what the trial's systems
kept (the shape estimate, the ranking, the plan, the monitor's outcome) and says
what happened: the status, the chosen grasp, the better-ranked grasps passed
over and why, the stage times. It also draws the planning in Meshcat.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from usn_drake.station.scenario import Scenario, object_display_name
from usn_drake.systems.outcome_monitor import TrialOutcome

CHOSEN_GRASP_KEYS = ("X_WP", "X_WP_start", "spread", "joints", "mean_epsilon", "mean_volume", "epsilon", "volume",
                     "rollout", "mean_rollout")
REJECTED_NOTE = ("grasps ranked above the chosen one (executed, or only planned with --until planning; with none "
                 "chosen, above the last one offered), and why each was passed over")


def object_name(station, scenario: Scenario) -> str:
    """The object's name: the model's in simulation, the scenario's on hardware (no model there)."""
    return station.object_model.name if station.simulated else object_display_name(scenario)


def planning_results(trial, context):
    """The completion's and the selector's stored results (what their ports read)."""
    estimate = trial.completion.GetOutputPort("shape_estimate").Eval(trial.completion.GetMyContextFromRoot(context))
    selection = trial.selector.GetOutputPort("grasps").Eval(trial.selector.GetMyContextFromRoot(context))
    return estimate, selection


def trial_outcome(trial, plan, context, executed: bool, simulation_error: str | None) -> TrialOutcome:
    """The verdict: the monitor's in simulation; on hardware, where nobody here sees the object,
    "executed" for the operator to judge; "planned" when the motion was not played; a failure in
    the stage the motion had reached when Drake could not go on with the physics."""
    if trial.monitor is not None:
        outcome = trial.diagram.GetOutputPort("outcome").Eval(context)
    else:
        outcome = TrialOutcome("executed", None, None, 0.0, 0.0, 0.0, None) if plan.ok else \
            TrialOutcome("failure", "plan_failed", "planning", 0.0, 0.0, 0.0, None)
    if not executed and plan.ok:
        outcome = TrialOutcome("planned", None, None, 0.0, 0.0, 0.0, None)
    if simulation_error is not None:
        t_plan = context.get_time() - plan.start_time
        stage = next((st.name for st in plan.motion.stages if st.start <= t_plan < st.end), None)
        outcome = TrialOutcome("failure", "simulation_failed", stage, 0.0, 0.0, 0.0, None)
    return outcome


def passed_over(plan, selection) -> tuple[list[dict], list[tuple[int, str]]]:
    """The grasps ranked above the chosen one and why each was refused, and every refusal.

    The ranking is Algorithm 1's over every grasp that reached the mean shape; what the user needs
    is why the better-ranked grasps were not executed, and the table check's verdicts on the rest
    of the ranking are only counted. With no grasp chosen, the refusals above the last one offered:
    the ranking is exact that far (``planner.plan_grasps`` orders the rest by upper bounds of
    epsilon)."""
    everything = sorted(((int(r), why) for r, why in plan.rejected), key=lambda x: x[0])
    cut = plan.chosen_rank if plan.chosen_rank is not None else \
        (selection.grasps[-1].rank + 1 if selection.grasps else 0)
    return [{"rank": r, "reason": why} for r, why in everything if r < cut], everything


def trial_record(trial, scenario: Scenario, estimate, selection, plan, outcome: TrialOutcome,
                 simulation_error: str | None, wall_planning: float, sim_seconds: float) -> dict:
    """result.json's contents for a trial that was planned (and perhaps executed)."""
    rejected, everything = passed_over(plan, selection)
    return {
        "status": outcome.status, "reason": outcome.reason, "stage": outcome.stage,
        "success": outcome.status == "success",
        "method": scenario.completion.method, "samples": estimate.num_samples,
        "object": object_name(trial.station, scenario),
        "monitor": outcome.as_dict(),
        "chosen_grasp": None if plan.grasp is None else {
            "rank": plan.chosen_rank, **{k: v for k, v in plan.grasp.to_json().items() if k in CHOSEN_GRASP_KEYS}},
        "candidates": selection.candidates, "grasps_ranked": selection.reached,
        "grasps_offered_to_the_motion_planner": len(selection.grasps),
        "grasps_tried_by_the_motion_planner": grasps_tried(selection.grasps, plan.chosen_rank),
        "rejected": {"count": len(rejected), "by_reason": dict(Counter(r["reason"] for r in rejected)),
                     "grasps": rejected, "note": REJECTED_NOTE},
        "table_check_rejections_in_whole_ranking": sum(why.endswith("below_table") for _, why in everything),
        "grasps_given": int(selection.timings.get("given_grasps", 0)),   # run --grasps: offered, not ranked
        "plan_failure": plan.failure,
        "simulation_error": simulation_error,
        "stages": [] if plan.motion is None else [
            {"name": st.name, "start": round(plan.start_time + st.start, 4), "end": round(plan.start_time + st.end, 4)}
            for st in plan.motion.stages],
        "ik_solves": plan.timings.get("ik_solves"),
        "rollouts_run": plan.timings.get("rollouts_run"),   # grasping.metric rollout: Drake rollouts the plan ran
        "planning_wall_s": round(wall_planning, 4),
        "simulated_motion_s": round(sim_seconds, 4),
    }


def late_plan_record(trial, scenario: Scenario, estimate, selection, wall_planning: float) -> dict:
    """result.json for a hardware trial whose plan did not come within ``trial.plan_timeout``."""
    reached = "planning" if selection is not None else "grasp ranking" if estimate is not None else "completion"
    return {
        "status": "failure", "reason": "plan_late", "stage": "planning", "success": False,
        "method": scenario.completion.method, "object": object_name(trial.station, scenario),
        "plan_failure": f"no plan within trial.plan_timeout = {scenario.trial.plan_timeout:g} s (still in the "
                        f"{reached}); the arm was held where it stood, and nothing was executed",
        "chosen_grasp": None, "rejected": {"count": 0, "by_reason": {}, "grasps": []}, "stages": [],
        "planning_wall_s": round(wall_planning, 4), "simulated_motion_s": 0.0,
    }


def grasps_tried(offered: list, chosen_rank: int | None) -> int:
    """How many of the offered grasps (best first) the motion planner worked on: up to and
    including the chosen one, or all when none could be planned."""
    if chosen_rank is None:
        return len(offered)
    return sum(1 for g in offered if g.rank <= chosen_rank)


def draw_planning(meshcat, points_W: np.ndarray, estimate, selection, plan) -> None:
    """The cloud, the mean and sampled shapes (coloured by their disagreement) and the offered
    grasps, the chosen one marked."""
    from usn_drake.app import meshcat_views as views

    views.draw_cloud(meshcat, points_W)
    views.frame_camera(meshcat, np.vstack([points_W, estimate.mean_mesh.vertices]), distance=1.2)
    disagreement = None if estimate.samples is None else \
        views.vertex_disagreement(estimate.mean_mesh.vertices, estimate.samples, estimate.frame)
    views.draw_shapes(meshcat, estimate.mean_mesh, list(estimate.sample_meshes), disagreement=disagreement)
    if selection.grasps:
        X = np.stack([g.X_WP for g in selection.grasps])
        scores = np.array([g.mean_epsilon for g in selection.grasps])
        chosen = next((i for i, g in enumerate(selection.grasps) if g.rank == plan.chosen_rank), None)
        views.draw_grasps(meshcat, X, scores, chosen=chosen)
