"""Horizontal pull env on the CP cabinet: its geometry, the opening-progress shaping, PC_p and the slow zone."""

import numpy as np
import pytest

from sim_bridge import objects
from sim_bridge.skill_envs import families, make_skill_env


@pytest.fixture(scope="module")
def env():
    env = make_skill_env("horizontal_pull")
    yield env
    env.close()


def test_the_env_builds_the_cp_cabinet(env):
    env.reset(seed=3)
    geometry = families.task_config("CP").cabinet.geometry
    assert env.cabinet.spec.handle_size_m == geometry.handle_size_m
    assert env.cabinet.spec.handle_cap_size_m == geometry.handle_cap_size_m
    # the rigid fingers (22 mm along the stem) clear panel and cap by more than a cloned policy's 4-7 mm error
    assert (geometry.handle_size_m[0] - 0.022) / 2 >= 0.015
    low, high = env.config.randomization["drawer_mass_kg"]
    assert low <= env.cabinet.spec.drawer_mass_kg <= high


def test_opening_progress_is_paid_per_cm_and_taken_back(env):
    env.reset(seed=4)
    weight = env.config.reward["opening_progress_per_cm"]
    assert weight > 0
    base, _, _ = env._evaluate()                       # drawer closed, nothing moved
    objects.set_joint_position(env.world, env.cabinet.body_id, env.cabinet.drawer_joint, 0.01)
    opened, _, _ = env._evaluate()
    objects.set_joint_position(env.world, env.cabinet.body_id, env.cabinet.drawer_joint, 0.0)
    shut, _, _ = env._evaluate()
    still, _, _ = env._evaluate()                      # shut, nothing moved since
    # against the unmoved baseline: 1 cm out pays ~weight (the other terms change little over 1 cm), 1 cm back
    # in costs the same, so opening and shutting again earns nothing
    assert opened - base == pytest.approx(weight, abs=0.15)
    assert shut - base == pytest.approx(-weight, abs=1e-6)
    assert (opened - base) + (shut - base) == pytest.approx(0.0, abs=0.15)
    assert still == pytest.approx(base, abs=1e-6)


def test_closing_away_from_the_stem_costs_pc_p(env):
    env.reset(seed=5)
    assert np.linalg.norm(env.cabinet.handle_pose(env.world)[:3, 3] - env.world.robot.tcp_matrix()[:3, 3]) > 0.05
    opened, _, _ = env._evaluate()
    env.world.robot._target_width_m = 0.0   # the commanded width, as a closing action sets it
    closed, _, _ = env._evaluate()
    stem_m = env.cabinet.spec.handle_size_m[1]
    expected = -env.config.reward["premature_closure"] * (stem_m + 0.005) / 0.01
    assert closed - opened == pytest.approx(expected, abs=1e-6)


def test_translation_is_slowed_near_the_cabinet(env):
    env.reset(seed=6)
    far = env.command(np.ones(env.action_space.shape[0]))
    handle = env.cabinet.handle_pose(env.world)[:3, 3]
    env.place_tcp(handle + np.array([0.0, 0.0, 0.04]))   # open fingertips 15 mm above the stem
    near = env.command(np.ones(env.action_space.shape[0]))
    scale = env.config.extra["slow_translation_scale"]
    assert near[:3] == pytest.approx(far[:3] * scale)
    assert near[6] == pytest.approx(far[6])               # the gripper is not slowed
