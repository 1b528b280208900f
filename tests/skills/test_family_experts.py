"""Family experts (skill_training.yaml ``family_experts``): a family served by a SAC policy of its own beside the
skill's base policy. The config roles (library / base / expert), routing on the observation's family one-hot,
and the clear errors of a missing expert or a bad observation."""

import os
import re
from pathlib import Path

import numpy as np
import pytest
from skill_configs import config_copy_with

from sim_bridge.config import ConfigError
from sim_bridge.skill_envs import families, make_skill_env
from sim_bridge.skill_envs.base import family_experts, load_skill_config
from vtdp_ros.skills.checkpoints import CheckpointError, FamilyExpertPolicy, checkpoint_path, load_policy
from vtdp_ros.skills.family_experts import EXPERT_KEYS, write_experts_config


@pytest.fixture
def experts_on(tmp_path, monkeypatch):
    """The committed config with the family experts switched on (vtdp_ros.skills.family_experts)."""
    monkeypatch.setenv("VTDP_CONFIG_DIR", str(write_experts_config(tmp_path / "config_experts")))


def test_the_committed_config_keeps_the_experts_off_and_documents_the_switch():
    from sim_bridge.config import config_dir

    text = (config_dir() / "skill_training.yaml").read_text()
    on_by_default = {"grasp": ["handle"], "move": []}   # the handle expert is on; the cup experts are opt-in
    for skill, keys in EXPERT_KEYS.items():
        assert family_experts(load_skill_config(skill).extra) == on_by_default[skill]
        entry = text[text.index(f"\n  {skill}:\n") + 1:]
        entry = entry[:re.search(r"\n  [a-z_]+:\n", entry).start()]   # up to the next skill's entry
        for key in keys:   # each key the switch sets is in the skill's entry, commented out
            assert f"# {key}:" in entry, (skill, key)


def test_the_committed_experts_load_beside_their_base_policies(experts_on):
    for skill in EXPERT_KEYS:
        for force_penalty in (True, False):
            policy = load_policy(skill, force_penalty)
            assert isinstance(policy, FamilyExpertPolicy)
            assert set(policy.experts) == ({"handle", "cup"} if skill == "grasp" else {"cup"})
            assert policy.base_sees_family == (skill == "grasp")   # the committed Move predates families
    with pytest.raises(FileExistsError, match="choose a new directory"):
        write_experts_config(Path(os.environ["VTDP_CONFIG_DIR"]))


def test_the_grasp_config_has_three_roles(experts_on):
    library = families.family_weights(load_skill_config("grasp").extra)
    base = families.family_weights(load_skill_config("grasp", library=False).extra)
    expert = load_skill_config("grasp", family="cup", library=False).extra
    assert family_experts(load_skill_config("grasp").extra) == ["handle", "cup"]
    assert set(library) == {"block", "knob", "handle", "cup"}
    assert set(base) == {"block", "knob"}          # the base policy never trains on the expert's family
    assert families.family_weights(expert) == {"cup": 1.0} and expert["expert_family"] == "cup"
    with pytest.raises(ValueError, match="'knob' has no expert policy"):
        load_skill_config("grasp", family="knob")


@pytest.mark.parametrize("experts, message", [
    (["bowl"], "unknown object family 'bowl'"),
    (["cup"], "needs its family_weight_cup key"),
    ("cup", "expected a list of family names"),
    (["block", "knob", "handle"], "every family is an expert"),
])
def test_a_bad_family_experts_key_is_a_clear_error(experts, message, tmp_path, monkeypatch):
    config_copy_with(tmp_path, monkeypatch, "grasp", family_experts=experts)
    with pytest.raises(ConfigError, match=message):
        load_skill_config("grasp")


def test_the_observation_names_the_family_of_every_episode(experts_on):
    env = make_skill_env("grasp")
    try:
        for family in ("block", "knob", "cup"):
            observation, _ = env.reset(seed=7, options={"object_family": family})
            assert env.object_family == family and families.family_of_observation(observation) == family
    finally:
        env.close()
    with pytest.raises(ValueError, match="not a family one-hot"):
        families.family_of_observation(np.zeros(33))
    with pytest.raises(ValueError, match="one flat skill observation"):
        families.family_of_observation(np.zeros((2, 33)))


class _Constant:
    """A stand-in policy with the skill's spaces that always answers one action (which policy answered shows)."""

    def __init__(self, like, value: float) -> None:
        self.observation_space, self.action_space, self.value = like.observation_space, like.action_space, value

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.full(self.action_space.shape, self.value, dtype=np.float32), state


def test_each_observation_goes_to_its_familys_policy(experts_on):
    env = make_skill_env("grasp")
    try:
        base, cup = _Constant(env, 0.25), _Constant(env, -0.5)
        router = FamilyExpertPolicy(base, {"cup": cup})
        observations = {}
        for family in ("block", "knob", "cup"):
            observations[family], _ = env.reset(seed=3, options={"object_family": family})
    finally:
        env.close()
    assert router.predict(observations["cup"])[0][0] == -0.5
    assert router.predict(observations["block"])[0][0] == 0.25 and router.predict(observations["knob"])[0][0] == 0.25
    batch = router.predict(np.stack([observations["cup"], observations["block"]]))[0]
    assert batch.shape == (2, 5) and batch[0, 0] == -0.5 and batch[1, 0] == 0.25
    assert router.observation_space is cup.observation_space   # the library's spaces
    assert router.value == 0.25                                  # everything else is the base policy's


def test_an_expert_with_other_spaces_is_refused(experts_on):
    rotate, grasp = make_skill_env("rotate"), make_skill_env("grasp")
    try:
        with pytest.raises(CheckpointError, match="the cup expert's spaces"):
            FamilyExpertPolicy(_Constant(grasp, 0.0), {"cup": _Constant(rotate, 0.0)})
    finally:
        rotate.close()
        grasp.close()


class _Recording(_Constant):
    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        self.seen = np.asarray(observation).copy()
        return super().predict(observation, state, episode_start, deterministic)


def test_a_base_trained_before_families_gets_the_observation_without_the_one_hot(tmp_path, monkeypatch):
    """Move's committed base policy was trained block-only (no one-hot); its cup expert observes the family."""
    config_copy_with(tmp_path, monkeypatch, "move", family_weight_block=1.0, family_weight_cup=1.0,
                     family_experts=["cup"], base_observes_family=0)
    assert families.family_weights(load_skill_config("move", library=False).extra) is None   # block-only set-up
    library, plain = make_skill_env("move"), make_skill_env("move", library=False)
    try:
        assert library.observation_space.shape[0] == plain.observation_space.shape[0] + 4
        base, cup = _Recording(plain, 0.1), _Recording(library, -0.1)
        router = FamilyExpertPolicy(base, {"cup": cup})
        block_observation, _ = library.reset(seed=5, options={"object_family": "block"})
        assert router.predict(block_observation)[0][0] == pytest.approx(0.1)
        assert np.array_equal(base.seen, np.concatenate([block_observation[:-5], block_observation[-1:]]))
        assert base.seen.shape == plain.observation_space.shape              # the block-only layout
        assert block_observation[-5:-1].tolist() == [1.0, 0.0, 0.0, 0.0]     # what was cut: the block one-hot
        cup_observation, _ = library.reset(seed=5, options={"object_family": "cup"})
        assert router.predict(cup_observation)[0][0] == pytest.approx(-0.1)
        assert np.array_equal(cup.seen, cup_observation)                      # the expert sees the one-hot
    finally:
        library.close()
        plain.close()
    config_copy_with(tmp_path / "bad", monkeypatch, "move", family_weight_block=1.0, family_weight_cup=1.0,
                     base_observes_family=0)
    with pytest.raises(ConfigError, match="base_observes_family: 0 needs family experts"):
        load_skill_config("move")


def test_a_missing_expert_checkpoint_names_its_file_and_command(tmp_path, experts_on):
    from stable_baselines3 import SAC

    env = make_skill_env("grasp", library=False)
    try:
        path = checkpoint_path("grasp", True, tmp_path)
        path.parent.mkdir(parents=True)
        SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, buffer_size=10, device="cpu").save(str(path))
    finally:
        env.close()
    assert load_policy("grasp", True, tmp_path, experts=False).observation_space.shape == (33,)
    expert = checkpoint_path("grasp", True, tmp_path, family="cup")
    assert expert == path.parent / "experts" / "cup" / "policy.zip"
    with pytest.raises(CheckpointError, match=r"handle expert.*experts/handle/policy.zip.*--family handle"):
        load_policy("grasp", True, tmp_path)


def test_the_cup_grasp_distance_leads_the_pads_to_where_the_solver_pinches(experts_on):
    """D_e's target for a cup puts the pads (the TCP) at the solver's grasp height, 0.6 of the cup's height (the
    PB reference, Rotate's set-up); the cup's centre as the tips' target put them 7 mm higher than the demos."""
    from sim_bridge.skill_envs.oracles import ORACLES

    env = make_skill_env("grasp", family="cup", library=False)
    try:
        solver = ORACLES["grasp"](env)
        for seed in range(2):
            env.reset(seed=seed)
            solver.reset()
            pose, _ = solver._grasp()
            robot = env.world.robot
            tips_below_tcp_m = robot.tcp_matrix()[2, 3] - robot.fingertip_pinch_point()[2]
            bottom_z_m = env.block.cup.position(env.world)[2]
            assert env.grasp_point()[2] + tips_below_tcp_m == pytest.approx(pose[2, 3], abs=1e-6)
            assert pose[2, 3] - bottom_z_m == pytest.approx(0.6 * env.block.cup.spec.height_m, abs=1e-6)
            assert np.allclose(env.grasp_point()[:2], env.block.position(env.world)[:2])
    finally:
        env.close()


def test_expert_settings_apply_to_their_expert_only(tmp_path, monkeypatch):
    config_copy_with(tmp_path, monkeypatch, "move", family_weight_block=1.0, family_weight_cup=1.0,
                     family_experts=["cup"], base_observes_family=0,
                     expert_settings={"cup": {"demo_episodes": 7, "start_bank": "config/handovers/PB_rotate.json"}})
    expert = load_skill_config("move", family="cup", library=False).extra
    assert expert["demo_episodes"] == 7 and expert["start_bank"] == "config/handovers/PB_rotate.json"
    for role in ({}, {"library": False}):
        assert "demo_episodes" not in load_skill_config("move", **role).extra   # the base's recipe is its own
        assert "expert_settings" not in load_skill_config("move", **role).extra


@pytest.mark.parametrize("settings, message", [
    ({"handle": {"demo_episodes": 5}}, "expected a mapping from the family experts"),
    ({"cup": {"family_weight_block": 1.0}}, "families are not an expert's setting"),
    ({"cup": {"start_bank": ""}}, "start_bank: expected a file path"),
    ({"cup": {"demo_episodes": -1}}, "demo_episodes"),
])
def test_bad_expert_settings_are_a_clear_error(settings, message, tmp_path, monkeypatch):
    config_copy_with(tmp_path, monkeypatch, "move", family_weight_block=1.0, family_weight_cup=1.0,
                     family_experts=["cup"], base_observes_family=0, expert_settings=settings)
    with pytest.raises(ConfigError, match=message):
        load_skill_config("move")


def test_the_cli_offers_exactly_the_object_families():
    from vtdp_ros.commands.skills import OBJECT_FAMILIES

    assert OBJECT_FAMILIES == list(families.FAMILIES)   # spelled out there to keep pybullet out of CLI start-up
