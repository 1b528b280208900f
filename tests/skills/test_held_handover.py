"""Held-object skills take over what Grasp hands over: the TCP's yaw (Move's yaw-frame observation), the hold
offset keys of the held set-up, and the executor's Move waypoints (no leg inside Move's success radius)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim_bridge.skill_envs import make_skill_env
from sim_bridge.world import SimWorld
from vtdp_ros.skills.executor import PlanExecutor

GOAL_ERROR = slice(19, 22)   # MoveEnv observation: robot (11), pad forces (8), then the goal error (x10)


def _yaw_of_tcp(env) -> float:
    x_axis = env.world.robot.tcp_matrix()[:3, 0]
    return float(np.arctan2(x_axis[1], x_axis[0]))


@pytest.fixture()
def move_env():
    env = make_skill_env("move")
    yield env
    env.close()


def test_move_yaw_frame_observation_equals_the_base_frame_one_at_yaw_0(move_env):
    assert move_env.config.extra.get("yaw_frame_observation")  # config/skill_training.yaml: on for Move
    move_env.reset(seed=3)
    assert _yaw_of_tcp(move_env) == pytest.approx(0.0, abs=1e-3)
    in_yaw_frame = move_env._observation()
    move_env.config.extra.pop("yaw_frame_observation")
    in_base_frame = move_env._observation()
    assert np.allclose(in_yaw_frame, in_base_frame, atol=1e-4)  # the committed checkpoint sees what it trained on


def test_move_yaw_frame_observation_turns_with_the_tcp_and_hold_offsets_are_set_up(move_env):
    r = move_env.config.randomization
    r["hold_yaw_rad"], r["hold_offset_x_m"], r["hold_offset_z_m"] = [0.5, 0.5], [0.005, 0.005], [0.02, 0.02]
    move_env.reset(seed=1)
    assert move_env.grasped()
    assert _yaw_of_tcp(move_env) == pytest.approx(0.5, abs=0.02)
    tcp = move_env.world.robot.tcp_matrix()
    held_in_tool = tcp[:3, :3].T @ (move_env.block.position(move_env.world) - tcp[:3, 3])
    expected = np.array([0.005, 0.0, min(0.02, move_env.block.size_m[2] / 2)])
    assert np.allclose(move_env.hold_offset_tool_m, expected)
    assert np.linalg.norm(held_in_tool - expected) <= move_env.max_setup_offset_m   # held where drawn, seated
    assert move_env.seated_offset_m() <= move_env.max_setup_offset_m
    observation = move_env._observation()
    assert np.allclose(observation[3:6], [1.0, 0.0, 0.0], atol=1e-3)  # the tool x axis, in the yaw frame
    c, s = np.cos(_yaw_of_tcp(move_env)), np.sin(_yaw_of_tcp(move_env))
    frame = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    error = (move_env.goal["target_position_m"] - move_env.block.position(move_env.world)) * 10
    assert np.allclose(observation[GOAL_ERROR], frame.T @ error, atol=1e-4)
    assert not np.allclose(observation[GOAL_ERROR], error, atol=1e-3)   # not the base-frame error


def test_held_start_without_hold_keys_is_centred_at_yaw_0():
    env = make_skill_env("rotate")
    try:
        assert not {"hold_yaw_rad", "hold_offset_x_m", "hold_offset_z_m"} & set(env.config.randomization)
        env.reset(seed=0)
        assert np.allclose(env.hold_offset_tool_m, 0.0)
        assert _yaw_of_tcp(env) == pytest.approx(0.0, abs=1e-3)
    finally:
        env.close()


def test_move_waypoints_drop_a_rise_inside_the_success_radius():
    with SimWorld(seed=0) as world:
        world.reset(task="OS", seed=0)
        executor = PlanExecutor(world)
        executor.config = dataclasses.replace(executor.config, move_min_leg_m=0.02)
        start, goal = np.array([0.45, -0.14, 0.077]), np.array([0.46, 0.13, 0.082])   # a 5 mm rise, 27 cm across
        points = executor.move_waypoints(start, goal)
        assert not np.allclose(points[0][:2], start[:2])  # no 5 mm straight-up leg first
        assert np.allclose(points[-1], goal)
        legs = np.linalg.norm(np.diff(np.vstack([start, *points]), axis=0), axis=1)
        assert legs.min() >= executor.config.move_min_leg_m and legs.max() <= executor.config.move_max_segment_m
        executor.config = dataclasses.replace(executor.config, move_min_leg_m=None)
        unfiltered = executor.move_waypoints(start, goal)
        assert np.allclose(unfiltered[0], [start[0], start[1], goal[2]])   # null: the rise is its own leg
        # a rise longer than the minimum leg stays (rise first, then across)
        executor.config = dataclasses.replace(executor.config, move_min_leg_m=0.02)
        high = goal + np.array([0.0, 0.0, 0.04])
        assert np.allclose(executor.move_waypoints(start, high)[0][:2], start[:2])
