"""The scripted privileged solvers solve their skill envs under the contact rules (solvability), and their
transitions seed SAC's replay buffer (SAC from demonstrations)."""

import numpy as np
import pytest

from sim_bridge.skill_envs import make_skill_env
from sim_bridge.skill_envs.oracles import ORACLES, run_episode


@pytest.mark.parametrize("skill,episodes", [("grasp", 6), ("horizontal_pull", 3)])
def test_the_oracle_solves_the_env_gently(skill, episodes):
    env = make_skill_env(skill)
    oracle = ORACLES[skill](env)
    try:
        for seed in range(episodes):
            result = run_episode(env, oracle, seed)
            assert result["is_success"], f"{skill} seed {seed}: no success after {result['steps']} steps"
            assert not env.protective_stopped
            assert result["steps"] <= env.config.max_steps
            # gentle: the whole hand stays well below the 40 N crush limit
            assert env.episode_force_stats.max_hand_force_n < 30.0
    finally:
        env.close()


def test_seeded_buffer_holds_the_oracle_transitions(tmp_path):
    from stable_baselines3 import SAC

    from vtdp_ros.skills.train import seed_replay_buffer

    env = make_skill_env("grasp")
    try:
        model = SAC("MlpPolicy", env, buffer_size=5000, device="cpu", seed=0)
        figures = seed_replay_buffer(model, env, "grasp", episodes=2)
        assert figures["demo_successes"] == 2 and figures["demo_protective_stops"] == 0
        assert model.replay_buffer.size() == figures["demo_transitions"] > 0
        rewards = model.replay_buffer.rewards[:figures["demo_transitions"], 0]
        # each successful episode ends in a terminal transition paying the success bonus
        assert int(model.replay_buffer.dones[:figures["demo_transitions"], 0].sum()) == 2
        assert float(rewards.max()) >= env.config.reward["success"] - 5.0
        assert np.all(np.abs(model.replay_buffer.actions[:figures["demo_transitions"]]) <= 1.0)
    finally:
        env.close()


def test_a_skill_without_a_solver_cannot_be_seeded():
    from stable_baselines3 import SAC

    from vtdp_ros.skills.train import seed_replay_buffer

    env = make_skill_env("lateral_move")   # rotate, move and open_lid have solvers since Skills v2 item 6
    try:
        model = SAC("MlpPolicy", env, buffer_size=100, device="cpu")
        with pytest.raises(ValueError, match="no scripted solver"):
            seed_replay_buffer(model, env, "lateral_move", episodes=1)
    finally:
        env.close()


def test_demo_mixing_buffer_draws_its_share_from_the_demos_and_survives_resume(tmp_path):
    import pickle

    from vtdp_ros.skills.train import train_skill

    train_skill("grasp", steps=150, models_dir=tmp_path, progress_bar=False, demo_episodes=1, pretrain_steps=20,
                sac_overrides={"learning_starts": 100, "batch_size": 32})
    path = tmp_path / "grasp" / "force_penalty" / "replay_buffer.pkl"
    buffer = pickle.loads(path.read_bytes())
    assert type(buffer).__name__ == "DemoMixReplayBuffer" and buffer.size() == 150 and buffer.demo.size() > 0
    batch = buffer.sample(32)
    assert batch.observations.shape[0] == 32
    # the demo half: every row of it is a demo row
    demo_rows = buffer.demo.observations[:buffer.demo.size(), 0]
    tail = batch.observations[16:].numpy()
    assert all(any(np.allclose(row, demo) for demo in demo_rows) for row in tail)
    # resume keeps the demos and does not seed again
    train_skill("grasp", steps=180, models_dir=tmp_path, progress_bar=False,
                sac_overrides={"learning_starts": 100, "batch_size": 32})
    resumed = pickle.loads(path.read_bytes())
    assert resumed.demo.size() == buffer.demo.size() and resumed.size() == 180
