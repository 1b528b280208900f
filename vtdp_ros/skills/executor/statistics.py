"""A run's figures over many episodes: success rates, forces, step shares (learned / scripted / primitive)."""

from __future__ import annotations

from typing import Any

import numpy as np

from sim_bridge.contacts import ForceStatistics
from vtdp_ros.skills.executor.config import APPROACH


# ---- a whole run: plan + execute, many episodes -------------------------------------------------------------
def summarize(task: str, episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """The run's figures from per-episode dicts {"planned": bool, "result": EpisodeResult | None, ...}."""
    n = len(episodes)
    planned = [e for e in episodes if e["planned"]]
    results = [e["result"] for e in planned if e["result"] is not None]
    successes = [r for r in results if r.task_success]
    forces = [f for r in results for f in r.contact_forces_n()]
    per_skill: dict[str, list[bool]] = {}
    for result in results:
        for record in result.records:
            if record.outcome != "not_run":
                per_skill.setdefault(record.skill, []).append(record.outcome == "success")
    failures: dict[str, int] = {}
    for episode in episodes:
        reason = episode.get("failure")
        if reason:
            failures[reason] = failures.get(reason, 0) + 1
    # The task predicate decides success; a later step may still have failed (e.g. PB's rotate back upright).
    late: dict[str, int] = {}
    for result in successes:
        if result.step_failure:
            late[result.step_failure] = late.get(result.step_failure, 0) + 1
    # where the protective stops happen: "<the step running>:<reason>:<robot link>" -> episodes
    stop_causes: dict[str, int] = {}
    for result in results:
        if result.protective_stop is not None:
            skill = (result.step_failure or "settle").split(":")[0]
            cause = f"{skill}:{result.protective_stop.get('reason')}:{result.protective_stop.get('link')}"
            stop_causes[cause] = stop_causes.get(cause, 0) + 1
    control = [r.control_steps for r in results]
    scripted = [r.scripted_steps for r in results]
    hand = ForceStatistics()
    for result in results:
        hand.extend(result.hand_forces())
    total_steps = sum(control)

    def share(steps: int) -> float:
        return round(steps / total_steps, 4) if total_steps else 0.0

    return {
        "task": task, "episodes": n,
        "plan_success_rate": round(len(planned) / n, 4) if n else 0.0,
        "task_success_rate": round(len(successes) / n, 4) if n else 0.0,
        "mean_success_path_length_steps": (round(float(np.mean([r.control_steps for r in successes])), 2)
                                           if successes else None),
        "mean_contact_force_n": round(float(np.mean(forces)), 4) if forces else None,
        # Whole hand (pads + fingers + gripper + wrist vs movable objects), contact periods of the control steps.
        "mean_hand_force_n": round(hand.mean_hand_force_n, 4) if hand.contact_step_means_n else None,
        "max_hand_force_n": round(hand.max_hand_force_n, 4),
        "protective_stops": sum(1 for r in results if r.protective_stop is not None),
        "protective_stop_causes": dict(sorted(stop_causes.items())),
        # bounded replanning after failed steps (transitions.max_replans): plans asked for, episodes saved by one
        "replans": sum(r.replans for r in results),
        "successes_after_replan": sum(1 for r in successes if r.replans),
        # Who produced the control steps (plan execution, settle steps excluded): learned policies, the
        # scripted approach helper, primitives (Open).
        "learned_step_share": share(sum(r.learned_steps for r in results)),
        "scripted_step_share": share(sum(scripted)),
        "primitive_step_share": share(sum(r.primitive_steps for r in results)),
        "skill_step_success": {k: round(float(np.mean(v)), 4) for k, v in sorted(per_skill.items())},
        "failures": dict(sorted(failures.items())),
        "step_failures_in_successful_episodes": dict(sorted(late.items())),
        "scripted_helpers": {"names": [APPROACH], "share_of_control_steps": (round(sum(scripted) / sum(control), 4)
                                                                            if sum(control) else 0.0),
                             "note": "approach[scripted] is a Cartesian P-controller into the learned skill's "
                                     "training start distribution (10-20 cm from the object / handle), not a "
                                     "learned skill"},
    }
