"""SAC training of one atomic skill, top to bottom: env -> SAC -> checkpoints + logs (resumable).

Optionally (skill key ``demo_episodes`` in config/skill_training.yaml, or ``demo_episodes=``) the replay
buffer is seeded before learning with transitions of the env's scripted privileged solver
(sim_bridge/skill_envs/oracles.py), as in SAC from demonstrations: the demo transitions are ordinary
off-policy data with the env's own reward (F_p included or not, per variant); every action the trained
policy takes is its own. Without seeding, random exploration of a 10-20 cm reach + squeeze + lift (or a
slow 8-14 cm pull) under the protective stop found 0 successes in ~60k steps (three attempts).

Outputs in models/skills/<skill>/<variant>/: policy.zip (latest), checkpoints/step_<N>.zip,
replay_buffer.pkl (for resume, not committed), progress.csv (SB3 logger), episodes.csv (one row per
training episode: return, success, mean contact force), config.json (the exact training set-up).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from sim_bridge.skill_envs import make_skill_env
from vtdp_ros.skills.checkpoints import run_dir


def _episode_logger_callback(path: Path, total_steps: int, progress_bar: bool):
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class EpisodeLogger(BaseCallback):
        """Writes one CSV row per finished episode and drives a tqdm bar over environment steps."""

        def _on_training_start(self) -> None:
            new_file = not path.exists()
            self.file = path.open("a", newline="")
            self.writer = csv.writer(self.file)
            if new_file:
                self.writer.writerow(["timesteps", "episode_return", "episode_length", "success",
                                      "mean_contact_force_n", "wall_time_s"])
            self.episode_return, self.episode_length, self.start = 0.0, 0, time.time()
            self.bar = tqdm(total=total_steps, initial=self.num_timesteps, unit="step", disable=not progress_bar,
                            desc="SAC", smoothing=0.05)

        def _on_step(self) -> bool:
            self.bar.update(1)
            self.episode_return += float(self.locals["rewards"][0])
            self.episode_length += 1
            if self.locals["dones"][0]:
                info = self.locals["infos"][0]
                env = self.training_env.envs[0].unwrapped
                forces = getattr(env, "last_episode_contact_forces_n", [])
                self.writer.writerow([self.num_timesteps, round(self.episode_return, 4), self.episode_length,
                                      int(bool(info.get("is_success", False))),
                                      round(float(np.mean(forces)), 4) if forces else 0.0,
                                      round(time.time() - self.start, 1)])
                self.file.flush()
                self.bar.set_postfix(ret=f"{self.episode_return:.1f}")
                self.episode_return, self.episode_length = 0.0, 0
            return True

        def _on_training_end(self) -> None:
            self.bar.close()
            self.file.close()

    return EpisodeLogger()


class _RememberContactForces:
    """Gymnasium wrapper-free hook: keep the finished episode's contact forces before reset clears them."""

    def __init__(self, env) -> None:
        original_reset = env.reset

        def reset(*args, **kwargs):
            env.last_episode_contact_forces_n = list(env.episode_contact_forces_n)
            return original_reset(*args, **kwargs)

        env.last_episode_contact_forces_n = []
        env.reset = reset


DEMO_SEED_OFFSET = 2_000_000  # demo resets never overlap training resets or the eval seeds (1_000_000 + ...)


def seed_replay_buffer(model, env, skill: str, episodes: int, seed: int = 0) -> dict:
    """Add ``episodes`` oracle episodes' transitions to ``model``'s replay buffer; returns their figures.

    Every transition (successful episode or not) goes in as it happened: the buffer must also show what a
    slip or a stop costs. Truncation at max_steps is flagged as a time-out, not a terminal state.
    """
    from sim_bridge.skill_envs.oracles import ORACLES

    if skill not in ORACLES:
        raise ValueError(f"demo_episodes is set for {skill!r}, which has no scripted solver; "
                         f"solvers exist for {sorted(ORACLES)}")
    oracle = ORACLES[skill](env)
    buffer = getattr(model.replay_buffer, "demo", model.replay_buffer)   # the demo side of a mixing buffer
    successes = transitions = stops = 0
    for episode in range(episodes):
        observation, _ = env.reset(seed=DEMO_SEED_OFFSET + seed * 10_000 + episode)
        oracle.reset()
        while True:
            action = np.asarray(oracle.act(), dtype=np.float32)
            next_observation, reward, terminated, truncated, info = env.step(action)
            buffer.add(observation[None], next_observation[None], action[None], np.array([reward]),
                                    np.array([terminated or truncated]),
                                    [{**info, "TimeLimit.truncated": bool(truncated and not terminated)}])
            transitions += 1
            observation = next_observation
            if terminated or truncated:
                successes += int(bool(info.get("is_success")))
                stops += int(bool(env.protective_stopped))
                break
    return {"demo_episodes": episodes, "demo_successes": successes, "demo_protective_stops": stops,
            "demo_transitions": transitions}


def pretrain_from_demos(model, actor_steps: int, critic_steps: int, batch_size: int = 256) -> dict:
    """Initialise SAC from the demo buffer before any interaction (then SAC trains as usual).

    Actor: behaviour cloning of the demo actions (MSE of the squashed mean, plus a pull of log-std towards
    -1.5, so the first online actions are the demos' with moderate exploration noise). Critics: TD policy
    evaluation of that actor on the demo transitions, so the first SAC actor updates climb a Q-function that
    already knows the demos' returns instead of a random one (which undoes a cloned actor within ~1k steps).
    """
    import torch
    import torch.nn.functional as F

    demo = getattr(model.replay_buffer, "demo", model.replay_buffer)
    if demo.size() == 0:
        raise ValueError("pretraining needs demo transitions in the replay buffer (demo_episodes > 0)")
    actor, critic, critic_target = model.actor, model.critic, model.critic_target
    bc_losses, td_losses = [], []
    for _ in range(actor_steps):
        batch = demo.sample(batch_size)
        mean, log_std, _ = actor.get_action_dist_params(batch.observations)
        loss = F.mse_loss(torch.tanh(mean), batch.actions) + 0.01 * ((log_std + 1.5) ** 2).mean()
        actor.optimizer.zero_grad()
        loss.backward()
        actor.optimizer.step()
        bc_losses.append(float(loss.detach()))
    for _ in range(critic_steps):
        batch = demo.sample(batch_size)
        with torch.no_grad():
            next_actions, _ = actor.action_log_prob(batch.next_observations)
            next_q = torch.min(torch.cat(critic_target(batch.next_observations, next_actions), dim=1), dim=1,
                               keepdim=True)[0]
            target = batch.rewards + (1 - batch.dones) * model.gamma * next_q
        loss = 0.5 * sum(F.mse_loss(q, target) for q in critic(batch.observations, batch.actions))
        critic.optimizer.zero_grad()
        loss.backward()
        critic.optimizer.step()
        with torch.no_grad():
            for param, target_param in zip(critic.parameters(), critic_target.parameters(), strict=True):
                target_param.mul_(1 - model.tau).add_(model.tau * param)
        td_losses.append(float(loss.detach()))
    return {"bc_steps": actor_steps, "critic_steps": critic_steps,
            "final_bc_loss": round(float(np.mean(bc_losses[-50:])), 5) if bc_losses else None,
            "final_td_loss": round(float(np.mean(td_losses[-50:])), 5) if td_losses else None}


def add_bc_regularizer(model, weight: float, batch_size: int = 128) -> None:
    """During SAC, every actor update also descends ``weight`` x the demos' behaviour-cloning MSE (as TD3+BC /
    Nair et al. 2018): the gradient is added just before the actor optimizer steps, after SB3's own actor loss.

    Horizontal pull needs it: its 140-step, mm-precise demos are cloned with MSE 0.0024, but within 10k SAC
    steps the actor drifted to closing the gripper beside the handle (runs/skills_v7, every episode stopped).
    """
    import torch
    import torch.nn.functional as F

    demo = getattr(model.replay_buffer, "demo", model.replay_buffer)
    optimizer = model.actor.optimizer
    sac_step = optimizer.step

    def step(*args, **kwargs):
        batch = demo.sample(batch_size)
        mean, _, _ = model.actor.get_action_dist_params(batch.observations)
        (weight * F.mse_loss(torch.tanh(mean), batch.actions)).backward()
        return sac_step(*args, **kwargs)

    optimizer.step = step


def train_skill(skill: str, steps: int | None = None, force_penalty: bool = True, seed: int = 0,
                models_dir: Path | None = None, progress_bar: bool = True, resume: bool = True,
                sac_overrides: dict | None = None, demo_episodes: int | None = None,
                pretrain_steps: int | None = None, family: str | None = None) -> Path:
    """Train one policy of a skill: its base policy, or with ``family`` that family's expert (skill key
    ``family_experts``), on that family alone, into <variant>/experts/<family>/."""
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.monitor import Monitor

    torch.set_num_threads(1)  # two trainings side by side on 2 cores beat one with 2 threads
    env = make_skill_env(skill, force_penalty=force_penalty, family=family, library=False)
    out = run_dir(skill, force_penalty, models_dir, family)
    out.mkdir(parents=True, exist_ok=True)
    _RememberContactForces(env)
    config = env.config
    total_steps = int(steps if steps is not None else config.total_steps)
    monitored = Monitor(env)
    policy_path, buffer_path = out / "policy.zip", out / "replay_buffer.pkl"
    sac = {**config.sac, **(sac_overrides or {})}
    net_arch = sac.pop("net_arch")
    n_demos = int(demo_episodes if demo_episodes is not None else config.extra.get("demo_episodes", 0))
    if resume and policy_path.exists():
        model = SAC.load(str(policy_path), env=monitored, device="cpu")
        if buffer_path.exists():
            model.load_replay_buffer(str(buffer_path))
        warm_up = int(sac.get("learning_starts", 100))
        if model.replay_buffer.size() < warm_up:
            # a committed checkpoint travels without its replay buffer (not committed), or a run stopped in its
            # first steps saved a near-empty one: collect learning_starts fresh steps before the first update,
            # which would otherwise sample an empty buffer
            model.learning_starts = model.num_timesteps + warm_up
            print(f"{skill}: {model.replay_buffer.size()} transitions in the replay buffer; collecting {warm_up} "
                  "steps before training")
        demo_side = getattr(model.replay_buffer, "demo", None)
        if demo_side is not None and demo_side.size() == 0 and n_demos > 0:
            # the demo half of every batch (and the BC term) samples the demo buffer: refill it from the solver
            # on the same seeds (no pretraining: the actor and critics are trained already)
            refilled = seed_replay_buffer(model, env, skill, n_demos, seed)
            print(f"{skill}: demo buffer refilled with {refilled['demo_transitions']} transitions of {n_demos} "
                  "scripted oracle episodes")
        print(f"resuming {skill} ({out.name}) from {model.num_timesteps} steps")
    else:
        demo_fraction = float(config.extra.get("demo_batch_fraction", 0.0))
        if n_demos > 0 and demo_fraction > 0:
            from vtdp_ros.skills.demo_buffer import DemoMixReplayBuffer

            sac["replay_buffer_class"] = DemoMixReplayBuffer
            sac["replay_buffer_kwargs"] = {"demo_fraction": demo_fraction}
        if n_demos > 0 and int(config.extra.get("bc_pretrain_steps", 0)) > 0 and sac.get("ent_coef") == "auto":
            # a cloned actor starts with a small std; SB3's default initial temperature (1.0) would blow it up
            # in the first updates, so the automatic temperature starts low and adapts from there
            sac["ent_coef"] = "auto_0.02"
        model = SAC("MlpPolicy", monitored, policy_kwargs={"net_arch": net_arch}, seed=seed, device="cpu",
                    verbose=0, **sac)
    remaining = max(0, total_steps - model.num_timesteps)
    demos = {"demo_episodes": 0}
    if n_demos > 0 and model.num_timesteps == 0 and model.replay_buffer.size() == 0 \
            and getattr(model.replay_buffer, "demo", model.replay_buffer).size() == 0:
        demos = seed_replay_buffer(model, env, skill, n_demos, seed)
        print(f"{skill}: replay buffer seeded with {demos['demo_transitions']} transitions of {n_demos} scripted "
              f"oracle episodes ({demos['demo_successes']} successful, {demos['demo_protective_stops']} stopped)")
        actor_steps = int(config.extra.get("bc_pretrain_steps", 0))
        critic_steps = int(config.extra.get("critic_pretrain_steps", 0))
        if pretrain_steps is not None:  # smoke tests: each pretraining phase at most this long (the config's: 3000)
            actor_steps, critic_steps = min(actor_steps, pretrain_steps), min(critic_steps, pretrain_steps)
        if actor_steps or critic_steps:
            demos["pretraining"] = pretrain_from_demos(model, actor_steps, critic_steps)
            model.learning_starts = 0   # the cloned actor acts from the first step (no uniform-random warm-up)
            print(f"{skill}: pretrained from the demos: {demos['pretraining']}")
    elif resume and (out / "config.json").exists():
        demos = json.loads((out / "config.json").read_text()).get("demos", demos)
    bc_weight = float(config.extra.get("bc_weight", 0.0))
    if bc_weight > 0:
        add_bc_regularizer(model, bc_weight)
        demos["bc_weight"] = bc_weight
    (out / "config.json").write_text(json.dumps({
        "demos": demos,
        "skill": skill, "force_penalty": force_penalty, "seed": seed, "total_steps": total_steps,
        "family_expert": family,
        "sac": config.sac, "reward": config.reward, "randomization": config.randomization,
        "skill_config": {k: v for k, v in dataclasses.asdict(config).items()
                         if k in ("max_steps", "action_axes", "extra", "contact_threshold_n")},
        "observation_dim": int(env.observation_space.shape[0]),
    }, indent=2, default=float))
    # SB3's CSV logger opens progress.csv for writing: a resumed run would overwrite the rows before it (the
    # committed open_lid's first 30k steps were lost that way). They are kept in progress_earlier.csv until the
    # run ends and then written back in front (a run killed meanwhile leaves them there for the next resume).
    earlier_path = out / "progress_earlier.csv"
    earlier_progress = (_read_progress(earlier_path) + _read_progress(out / "progress.csv")) if resume else []
    if earlier_progress:
        _write_progress(earlier_path, earlier_progress)
    model.set_logger(configure(str(out), ["csv", "tensorboard"]))
    callbacks = CallbackList([
        CheckpointCallback(save_freq=config.checkpoint_every_steps, save_path=str(out / "checkpoints"),
                           name_prefix="step"),
        _episode_logger_callback(out / "episodes.csv", total_steps, progress_bar),
    ])
    try:
        model.learn(total_timesteps=remaining, callback=callbacks, reset_num_timesteps=False, log_interval=10)
    finally:
        model.save(str(policy_path))
        model.save_replay_buffer(str(buffer_path))
        env.close()
        model.logger.close()
        if earlier_progress:
            _write_progress(out / "progress.csv", earlier_progress + _read_progress(out / "progress.csv"))
            earlier_path.unlink()
    return policy_path


def _read_progress(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def _write_progress(path: Path, rows: list[dict[str, str]]) -> None:
    """progress.csv with every row (the columns of all of them, in first-seen order; a missing value is empty)."""
    columns = list(dict.fromkeys(key for row in rows for key in row))
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=columns, restval="")
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(path)
