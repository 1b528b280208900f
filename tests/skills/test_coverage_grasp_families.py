"""Skills v2 item 6: Grasp on every object family (block, knob, handle, cup), opt-in through
family_weight_<family> keys; the scripted privileged solver grasps each family gently, a knob is not
pushed down, and the default block-only env is unchanged."""

import numpy as np
import pytest
from skill_configs import without_families

from sim_bridge.config import ConfigError
from sim_bridge.skill_envs import families
from sim_bridge.skill_envs.base import load_skill_config
from sim_bridge.skill_envs.grasp import GraspEnv
from sim_bridge.skill_envs.oracles import ORACLES, FamilyGraspOracle, GraspOracle, run_episode


def family_env(*names: str) -> GraspEnv:
    """A Grasp env with exactly these families (none: the block-only mode), whatever the committed config has."""
    config = without_families(load_skill_config("grasp"))
    config.extra.update({f"family_weight_{name}": 1.0 for name in names})
    return GraspEnv(config=config)


def test_the_committed_grasp_covers_blocks_the_knob_and_the_handle():
    env = GraspEnv()   # the library's families: the base policy's block + knob, the handle expert's handle
    try:
        assert env.family_weights() == pytest.approx({"block": 1 / 3, "knob": 1 / 3, "handle": 1 / 3})
        seen = set()
        for seed in range(12):
            env.reset(seed=seed)
            seen.add(env.object_family)
        assert seen == {"block", "knob", "handle"}
    finally:
        env.close()


def test_family_weights_are_opt_in_normalized_and_checked():
    assert families.family_weights({"target_lift_m": 0.05}) is None
    assert families.family_weights({"family_weight_block": 3.0, "family_weight_cup": 1.0}) == \
        {"block": 0.75, "cup": 0.25}
    with pytest.raises(ConfigError, match="family_weight_bottle: unknown object family 'bottle'"):
        families.family_weights({"family_weight_bottle": 1.0})
    with pytest.raises(ConfigError, match="family_weight_knob: expected a positive weight"):
        families.family_weights({"family_weight_knob": 0})


def test_block_only_grasp_has_no_family_in_its_observation():
    default = family_env()
    mixed = family_env("block", "knob", "handle", "cup")
    try:
        assert default.family_weights() is None and default.object_family == "block"
        assert mixed.observation_space.shape[0] == default.observation_space.shape[0] + len(families.FAMILIES)
        seen = set()
        for seed in range(8):
            observation, _ = mixed.reset(seed=seed)
            seen.add(mixed.object_family)
            # the one-hot sits just before the last entry (the step fraction)
            assert np.array_equal(observation[-1 - len(families.FAMILIES):-1], families.one_hot(mixed.object_family))
        assert len(seen) >= 3
    finally:
        default.close()
        mixed.close()


@pytest.mark.parametrize("family", ["knob", "handle", "cup", "block"])
def test_the_family_oracle_grasps_each_family_gently(family):
    env = family_env(family)
    oracle = ORACLES["grasp"](env)
    try:
        for seed in range(3):
            result = run_episode(env, oracle, seed)
            assert env.object_family == family
            assert result["is_success"], f"{family} seed {seed}: no success after {result['steps']} steps"
            assert not env.protective_stopped
            assert env.episode_force_stats.max_hand_force_n < 30.0
            if family == "cup":
                assert env.block.ball_in_cup(env.world)
            if family in families.FIXED_FAMILIES:
                # nothing lifted, nothing moved: the knob's lid and the drawer stay shut
                assert abs(env.block.articulation(env.world) - env.articulation_start) < 0.01
    finally:
        env.close()


def test_the_registered_grasp_solver_is_the_block_oracle_on_blocks():
    """ORACLES['grasp'] delegates blocks to GraspOracle: the same actions, step by step."""
    first, second = family_env(), family_env()
    try:
        first.reset(seed=3)
        second.reset(seed=3)
        family_oracle, block_oracle = FamilyGraspOracle(first), GraspOracle(second)
        for _ in range(30):
            a, b = family_oracle.act(), block_oracle.act()
            assert np.allclose(a, b)
            first.step(a)
            second.step(b)
    finally:
        first.close()
        second.close()


def test_pushing_the_knob_down_is_not_a_grasp():
    env = family_env("knob")
    oracle = FamilyGraspOracle(env)
    try:
        env.reset(seed=0)
        oracle.reset()
        while oracle.phase != "squeeze":
            env.step(oracle.act())
        press = np.zeros(len(env.axis_index))
        press[env.config.action_axes.index("az")] = 0.4   # tool z points down: 4 mm/step onto the lid
        pushes = []
        for _ in range(6):
            _, _, terminated, _, info = env.step(press)
            pushes.append(env.fixed_push_n())
            assert not info["is_success"]
            if terminated:
                break
        assert max(pushes) > env.config.extra.get("fixed_push_limit_n", 2.0)
    finally:
        env.close()


def test_family_keys_of_a_skill_without_that_family_are_a_clear_error():
    config = load_skill_config("lateral_move")
    config.extra["family_weight_cup"] = 1.0
    from sim_bridge.skill_envs.holding import LateralMoveEnv

    with pytest.raises(ConfigError, match=r"skills.lateral_move: families \['cup'\] are not supported"):
        LateralMoveEnv(config=config)


def test_the_executor_binds_a_family_trained_skill_to_the_cups_family_rules():
    """A family-trained skill bound by the executor sees the PB cup as in training: families.CupTarget (its ball
    rule) and the cup's one-hot; a block stays a block; a block-only skill keeps what it was bound to."""
    from vtdp_ros.skills.executor.runners import bind_family
    from vtdp_ros.skills.executor.targets import CupTarget as ExecutorCup

    mixed, default = family_env("block", "cup"), family_env()
    try:
        mixed.reset(seed=0, options={"object_family": "cup"})
        executor_cup = ExecutorCup(mixed.block.cup)
        mixed.object_family = "block"
        bind_family(mixed, executor_cup)
        assert isinstance(mixed.block, families.CupTarget) and mixed.block.cup is executor_cup.cup
        assert mixed.object_family == "cup"
        assert np.array_equal(mixed._observe_task()[-len(families.FAMILIES):], families.one_hot("cup"))
        bind_family(mixed, default.block)
        assert mixed.object_family == "block"
        default.block = executor_cup
        bind_family(default, executor_cup)
        assert default.block is executor_cup and default.object_family == "block"
        no_cup = family_env("block", "knob")
        no_cup.block = executor_cup
        bind_family(no_cup, executor_cup)
        assert no_cup.block is executor_cup and no_cup.object_family == "block"
        no_cup.close()
    finally:
        mixed.close()
        default.close()
