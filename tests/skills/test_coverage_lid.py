"""Skills v2 item 6: open_lid, a learned way to open the OP box's hinged lid along its arc (knob pinched ->
lid at a goal angle). The scripted solver opens it gently; letting go of the knob is a failure."""

import numpy as np
import pytest

from sim_bridge.skill_envs import make_skill_env
from sim_bridge.skill_envs.base import load_skill_config
from sim_bridge.skill_envs.oracles import ORACLES, run_episode
from vtdp_ros.skills.library import load_skill_library


def test_open_lid_is_in_the_training_config_and_the_knowledge_base():
    config = load_skill_config("open_lid")
    assert config.action_axes == ["ax", "az", "ary", "ac"]
    low, high = config.randomization["goal_angle_rad"]
    # every success leaves the lid at least as open as OP's 'lid open' (1.2 rad)
    assert low - config.extra["success_tolerance_rad"] >= 1.2
    entry = load_skill_library()["open_lid"]
    assert entry.learned and entry.gripper_before == ["holding"] and entry.gripper_after == "holding"
    assert "lid_angle_rad" in entry.parameters


def test_the_episode_starts_with_the_knob_pinched_and_the_lid_closed():
    env = make_skill_env("open_lid")
    try:
        for seed in range(3):
            env.reset(seed=seed)
            # a recorded OP hand-over (start_bank) may start with the lid lifted by the Grasp: OP's are 0.01-0.03 rad
            assert env.grasped() and abs(env.lid_angle_rad()) < 0.05 and env.object_family == "knob"
            assert np.allclose(np.linalg.norm(env.hinge_axis), 1.0)
    finally:
        env.close()


def test_the_lid_oracle_opens_the_lid_along_its_arc_gently():
    env = make_skill_env("open_lid")
    oracle = ORACLES["open_lid"](env)
    try:
        for seed in range(3):
            result = run_episode(env, oracle, seed)
            assert result["is_success"], f"seed {seed}: lid at {env.lid_angle_rad():.2f} after {result['steps']} steps"
            assert env.lid_angle_rad() >= 1.2 and env.grasped()
            assert not env.protective_stopped and env.episode_force_stats.max_hand_force_n < 30.0
    finally:
        env.close()


def test_letting_go_of_the_knob_is_a_failure_and_a_bad_goal_is_an_error():
    env = make_skill_env("open_lid")
    try:
        env.reset(seed=1)
        release = np.zeros(len(env.axis_index))
        release[env.config.action_axes.index("ac")] = 1.0   # open the gripper
        info = {}
        for _ in range(12):
            _, _, terminated, _, info = env.step(release)
            if terminated:
                break
        assert terminated and info["failed"] and not info["is_success"]
        with pytest.raises(ValueError, match="lid_angle_rad 2.5 outside the hinge's range"):
            env.reset(seed=1, options={"lid_angle_rad": 2.5})
    finally:
        env.close()


def test_a_grasp_on_the_knob_hands_over_to_open_lid_in_the_same_world():
    """Chained as in an OP plan: the Grasp solver pinches the knob (knob family), then open_lid binds to that
    box in the same world, with no set-up of its own, and its solver opens the lid gently."""
    from sim_bridge.skill_envs.grasp import GraspEnv
    from sim_bridge.skill_envs.lid_open import LidOpenEnv

    config = load_skill_config("grasp")
    config.extra["family_weight_knob"] = 1.0
    grasp = GraspEnv(config=config)
    try:
        assert run_episode(grasp, ORACLES["grasp"](grasp), 4)["is_success"]
        box = grasp.block.box

        class ChainedLidOpen(LidOpenEnv):
            rebuilds_scene = False

            def _setup_scene(self, options: dict) -> None:
                self.bind_lid(box, options.get("lid_angle_rad", 1.35))

        lid = ChainedLidOpen(world=grasp.world)
        assert lid.grasped() and lid.lid_angle_rad() < 0.02
        oracle = ORACLES["open_lid"](lid)
        info = {}
        for _ in range(lid.config.max_steps):
            _, _, terminated, truncated, info = lid.step(oracle.act())
            if terminated or truncated:
                break
        assert info["is_success"] and lid.lid_angle_rad() >= 1.2
        assert not lid.protective_stopped and lid.episode_force_stats.max_hand_force_n < 30.0
    finally:
        grasp.close()
