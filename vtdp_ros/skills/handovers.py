"""`vtdp skills handovers`: record the states in which a task's plan hands a held object to a skill.

Per seeded episode: plan the task (the chosen planner), execute the plan's steps before the first ``before``
skill with the committed policies, and, when every one of them succeeded and the object is still held, record the
hand-over (sim_bridge/skill_envs/handovers.py). Two kinds: the PB cup with its ball (e.g. Grasp cup, Move to the
bowl, before Rotate) and the OP lid's knob (Grasp on the knob, before ``open_lid``). The bank is a training input
(skill key ``start_bank``); it regenerates from the seeds. The committed banks are config/handovers/PB_rotate.json
and OP_open_lid.json (small, and the committed checkpoints train and evaluate on them).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Any

from sim_bridge.skill_envs.handovers import capture_cup_handover, capture_knob_handover, write_bank


def collect_handovers(task: str, before: str, episodes: int, seed: int, out: Path, backend: Any,
                      models_dir: Path | None = None) -> dict[str, Any]:
    from tqdm import tqdm

    from sim_bridge.tasks.render import world_rgb
    from sim_bridge.world import SimWorld
    from vtdp_ros.planner.service import task_instruction
    from vtdp_ros.planner.vask import plan_task
    from vtdp_ros.skills.executor import PlanExecutor, load_executor_config
    from vtdp_ros.skills.library import load_skill_library

    library = load_skill_library()
    config = load_executor_config()
    instruction = task_instruction(task, "")
    entries: list[dict[str, Any]] = []
    outcomes: dict[str, int] = {}
    with SimWorld(seed=seed) as world:
        for episode in tqdm(range(episodes), desc=f"hand-overs {task} before {before}", unit="ep", file=sys.stderr):
            episode_seed = seed + episode
            world.reset(task=task, seed=episode_seed)
            plan = plan_task(instruction, world_rgb(world), backend.client, library, backend.config, task=task).plan
            skills = [s.skill for s in plan.steps]
            if before not in skills:
                raise ValueError(f"the {task} plan has no {before!r} step: {skills}")
            k = skills.index(before)
            cup = getattr(world.task, "cup", None)
            box = getattr(world.task, "box", None) if before == "open_lid" else None
            if (cup is None and box is None) or k == 0:
                raise ValueError(f"{task}: nothing is handed to {before!r} (no cup in the task, no lidded box before "
                                 f"open_lid, or the first step)")
            executor = PlanExecutor(world, world.task, config, models_dir)
            result = executor.execute(dataclasses.replace(plan, steps=plan.steps[:k]))
            labels = {"task": task, "seed": episode_seed, "before": before,
                      "planned_goal": dict(plan.steps[k].params or {})}
            if not all(r.outcome == "success" for r in result.records) or executor.held is None:
                outcome = result.step_failure or "not_held"
            elif box is not None:
                if getattr(executor.held, "box", None) is not box:
                    outcome = "knob_not_held"
                else:
                    outcome = "recorded"
                    entries.append(capture_knob_handover(world, box, **labels))
            elif not cup.ball_in_cup(world):
                outcome = "ball_spilled"
            else:
                outcome = "recorded"
                entries.append(capture_cup_handover(world, cup, **labels))
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
    source = {"task": task, "before": before, "seeds": [seed, seed + episodes - 1], "planner": backend.info(),
              "models_dir": str(models_dir) if models_dir else None}
    if entries:
        write_bank(out, entries, source)
    return {"task": task, "before": before, "episodes": episodes, "recorded": len(entries), "outcomes": outcomes,
            "out": str(out) if entries else None}
