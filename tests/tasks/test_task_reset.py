"""Seeded reset: same seed -> same initial state; drawn values stay within the declared ranges."""

import numpy as np
import pytest

from sim_bridge.tasks import TASK_NAMES
from sim_bridge.world import SimWorld


@pytest.fixture(scope="module")
def world():
    with SimWorld(seed=0) as sim:
        yield sim


def snapshot(world: SimWorld) -> dict:
    state = world.task.privileged_state()
    return {k: np.asarray(v, dtype=float) for k, v in state.items()}


@pytest.mark.parametrize("name", TASK_NAMES)
def test_same_seed_gives_the_same_initial_state(world, name):
    world.reset(task=name, seed=7)
    first, first_sampled = snapshot(world), dict(world.task.sampled)
    world.reset(task="OS" if name != "OS" else "PB", seed=3)   # something else in between
    world.reset(task=name, seed=7)
    second = snapshot(world)
    assert world.task.sampled == first_sampled
    assert first.keys() == second.keys()
    for key in first:
        np.testing.assert_allclose(second[key], first[key], atol=1e-9, err_msg=key)


@pytest.mark.parametrize("name", TASK_NAMES)
def test_different_seeds_give_different_scenes(world, name):
    world.reset(task=name, seed=1)
    a = dict(world.task.sampled)
    world.reset(task=name, seed=2)
    b = dict(world.task.sampled)
    assert a.keys() == b.keys()
    varied = [k for k in a if world.task.ranges[k].high > world.task.ranges[k].low]
    assert varied and all(a[k] != b[k] for k in varied)


@pytest.mark.parametrize("name", TASK_NAMES)
def test_randomized_values_stay_within_declared_ranges(world, name):
    names = set()
    for seed in range(8):
        world.reset(task=name, seed=seed)
        task = world.task
        for key, value in task.sampled.items():
            assert task.ranges[key].contains(value), f"{name} seed {seed}: {key}={value} outside {task.ranges[key]}"
        names |= set(task.sampled)
    # Pose, mass and friction are all randomized (the paper's domain randomization).
    assert any(k.endswith(".x_m") for k in names) and any(k.endswith("yaw_rad") for k in names)
    assert any("mass_kg" in k for k in names) and any("friction" in k for k in names)


@pytest.mark.parametrize("name", TASK_NAMES)
def test_initial_scene_matches_the_draw_and_is_not_solved(world, name):
    world.reset(task=name, seed=5)
    task = world.task
    state = task.privileged_state()
    prefix = {"OS": "block", "OP": "object", "CP": "object", "PB": "cup"}[name]
    position = state[f"{prefix}_position_m"]
    assert abs(position[0] - task.sampled[f"{prefix}.x_m"]) < 0.005
    assert abs(position[1] - task.sampled[f"{prefix}.y_m"]) < 0.005
    assert not task.success()
    assert not any(v for k, v in task.subgoals().items() if k != "ball_in_cup")
    if name == "PB":
        assert task.subgoals()["ball_in_cup"]


def test_sampled_physics_reach_the_simulator(world):
    import pybullet as p

    world.reset(task="OS", seed=4)
    task = world.task
    mass, friction = p.getDynamicsInfo(task.block.body_id, -1, physicsClientId=world.client)[:2]
    assert mass == pytest.approx(task.sampled["block.mass_kg"])
    assert friction == pytest.approx(task.sampled["block.friction"])


def test_reset_replaces_the_previous_tasks_bodies(world):
    import pybullet as p

    world.reset(task="CP", seed=0)
    world.reset(task="PB", seed=0)
    assert len(world.task_bodies) == 3                # cup, ball, bowl: the cabinet and its object are gone
    n_bodies = p.getNumBodies(physicsClientId=world.client)
    assert n_bodies == 2 + len(world.task_bodies)   # table + robot + this task's objects
