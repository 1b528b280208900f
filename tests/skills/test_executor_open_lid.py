"""The executor runs open_lid: bound to the OP box already in the world, its goal from the plan's parameters."""

from __future__ import annotations

import numpy as np
import pytest

from msgs_py.semantic import SkillPlan, SkillStep
from sim_bridge.skill_envs.base import load_skill_config
from sim_bridge.skill_envs.oracles import ORACLES
from sim_bridge.world import SimWorld
from vtdp_ros.skills.executor import LEARNED_SKILLS, PlanBindingError, PlanExecutor
from vtdp_ros.skills.executor import runners as runners_module

OP_OPEN = [SkillStep("grasp", {"target_object": "lid_handle", "target_lift_m": 0.0}),
           SkillStep("open_lid", {"target_object": "lid_handle", "lid_angle_rad": 1.35})]


def _plan(steps: list[SkillStep]) -> SkillPlan:
    return SkillPlan(plan_id="test", instruction="Open the box", steps=steps, task="OP")


class SolverPolicy:
    """A skill's scripted privileged solver behind the policy interface (predict), for the skills a test does
    not take from a checkpoint: it acts on the env the executor bound for the step (set by _capture)."""

    def __init__(self) -> None:
        self.oracle = None

    def predict(self, observation: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        return self.oracle.act(), None


@pytest.fixture()
def op_world():
    world = SimWorld(seed=0)
    world.reset(task="OP", seed=0)
    yield world
    world.close()


def _executor(world: SimWorld, monkeypatch, solved: tuple[str, ...]) -> PlanExecutor:
    """The executor with a knob-family Grasp config, and the skills in ``solved`` run by their solvers."""
    executor = PlanExecutor(world)
    grasp = load_skill_config("grasp", executor.config.force_penalty)
    grasp.extra["family_weight_knob"] = 1.0
    executor._skill_configs["grasp"] = grasp
    solvers = {skill: SolverPolicy() for skill in solved}
    executor._policies.update(solvers)
    original = runners_module.bound_skill_env

    def capture(skill, world, binder, config=None, yaw_period_rad=np.pi / 2):
        env = original(skill, world, binder, config, yaw_period_rad)
        if skill in solvers:
            solvers[skill].oracle = ORACLES[skill](env)
        return env

    monkeypatch.setattr(runners_module, "bound_skill_env", capture)
    return executor


def test_open_lid_is_a_learned_skill_of_the_executor(op_world):
    assert "open_lid" in LEARNED_SKILLS
    executor = PlanExecutor(op_world)
    executor.check_plan(_plan(OP_OPEN))
    executor.check_plan(_plan([OP_OPEN[0], SkillStep("open_lid", {})]))   # goal: the knowledge base's default
    with pytest.raises(PlanBindingError, match="lid_angle_rad 2.5 is outside the hinge's range"):
        executor.check_plan(_plan([OP_OPEN[0], SkillStep("open_lid", {"lid_angle_rad": 2.5})]))
    with pytest.raises(PlanBindingError, match="'object' is a rigid"):
        executor.check_plan(_plan([OP_OPEN[0], SkillStep("open_lid", {"target_object": "object"})]))


def test_open_lid_without_the_knob_held_does_not_move(op_world, monkeypatch):
    executor = _executor(op_world, monkeypatch, ("open_lid",))
    result = executor.execute(_plan([SkillStep("open_lid", {"lid_angle_rad": 1.35})]))
    assert result.records[0].outcome == "nothing_held" and result.records[0].steps == 0
    assert op_world.task.box.lid_angle_rad(op_world) < 0.02


@pytest.mark.parametrize("seed", [0, 3])
def test_grasp_knob_then_open_lid_solvers_open_the_lid_in_one_world(op_world, monkeypatch, seed):
    """The executor's wiring alone: Grasp (knob family) and open_lid both by their solvers, each in the env the
    executor binds to the task's box (bind_lid takes the hinge pose with the lid where it is)."""
    op_world.reset(task="OP", seed=seed)
    executor = _executor(op_world, monkeypatch, ("grasp", "open_lid"))
    result = executor.execute(_plan(OP_OPEN))
    outcomes = [(r.skill, r.outcome) for r in result.records]
    assert outcomes[-2:] == [("grasp", "success"), ("open_lid", "success")], outcomes
    lid = result.records[-1]
    assert lid.goal == {"lid_angle_rad": 1.35} and lid.kind == "learned (SAC)"
    assert abs(op_world.task.box.lid_angle_rad(op_world) - 1.35) < 0.06
    assert result.protective_stop is None
