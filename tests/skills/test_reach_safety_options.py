"""Opt-in reach options of the skill envs: start-pose clearance and proximity speed scaling."""

import dataclasses

import numpy as np

from sim_bridge.skill_envs.base import load_skill_config
from sim_bridge.skill_envs.grasp import GraspEnv


def _env(**extra: float) -> GraspEnv:
    config = load_skill_config("grasp", True)
    return GraspEnv(config=dataclasses.replace(config, extra={**config.extra, **extra}))


def test_start_poses_keep_the_configured_clearance():
    env = _env(start_clearance_m=0.01)
    try:
        for seed in range(6):
            env.reset(seed=seed)
            assert not env.hand_near_other_body(0.01), seed
            assert env.steps == 0
    finally:
        env.close()


def test_translation_slows_down_near_other_bodies_only():
    env = _env(slow_zone_m=0.03, slow_translation_scale=0.3)
    try:
        env.reset(seed=0)
        full = np.ones(env.action_space.shape)
        assert not env.hand_near_other_body(0.03)
        far = env.command(full)
        assert np.isclose(far[0], env.world.config.robot.control.max_translation_m)
        # put the pinch point on the block: the fingers straddle it, within the slow zone
        env.place_tcp(env.block.position(env.world) + np.array([0.0, 0.0, 0.015]))
        assert env.hand_near_other_body(0.03)
        near = env.command(full)
        assert np.isclose(near[0], 0.3 * far[0]) and np.isclose(near[-1], far[-1])  # gripper axis unscaled
    finally:
        env.close()


def test_options_off_by_default_leave_the_command_unscaled():
    env = _env()
    try:
        env.reset(seed=0)
        env.place_tcp(env.block.position(env.world) + np.array([0.0, 0.0, 0.015]))
        command = env.command(np.ones(env.action_space.shape))
        assert np.isclose(command[0], env.world.config.robot.control.max_translation_m)
    finally:
        env.close()
