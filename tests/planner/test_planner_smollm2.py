"""The smollm2 planner with the real SmolLM2-135M-Instruct GGUF: one short case (loading takes ~16-60 s here).

It checks the constraint, not the model's judgment: every choice point offered only what the schema and the
gripper state allow, and the answer passes plan_task's validation. How often the plan is the right one is
measured in the README (VASK section), not asserted here.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from vtdp_ros.planner.local_llm import NUMBER_GRID, SmolLM2Planner, gguf_path
from vtdp_ros.planner.vask import plan_task


@pytest.fixture(scope="module")
def smollm2(config, library):
    torch.set_num_threads(2)
    return SmolLM2Planner(config, library, max_steps=1)  # one step bounds the test's decoding time


def test_the_gguf_ships_in_the_wheel():
    assert gguf_path().name == "SmolLM2-135M-Instruct.Q4_1.gguf" and gguf_path().stat().st_size > 50e6


# ~30 s on an idle 2-core machine (load ~16 s); minutes when five jobs share it: a wider timeout than the default.
@pytest.mark.timeout(900)
def test_decoding_is_constrained_to_the_schema_and_validates(smollm2, config, library):
    result = plan_task("Grasp the block and stack it onto the platform", np.zeros((8, 8, 3), np.uint8), smollm2,
                       library, config, task="OS")
    steps = result.plan.steps
    assert len(steps) == 1 and result.attempts == 1
    assert json.loads(result.raw_answers[0])["steps"][0]["skill"] == steps[0].skill
    skill_choices = [cands for what, cands in smollm2.choices if what == "skill"]
    # The first step starts from an empty gripper: only the skills whose gripper_before admits "empty".
    first = {c.rstrip('"') for c, _ in skill_choices[0]}
    assert first == {s.id for s in library.values() if "empty" in s.gripper_before} == {"grasp", "horizontal_pull"}
    for what, cands in smollm2.choices:
        if what == "target_object":
            assert {json.loads(c) for c, _ in cands} == set(config.objects_for("OS"))
        if what in NUMBER_GRID:
            assert all(float(c) in NUMBER_GRID[what] for c, _ in cands)
        assert all(np.isfinite(score) for _, score in cands)
