"""In-process closed-loop evaluation of a policy in the PyBullet task scene (no ROS graph).

Per control step the observation is built exactly as the demo recorder builds it (vtdp_ros.datagen.recording):
the sim cell's robot state and tactile readings (SimCellCore), the TwinMerger with the lockstep graph's
settings for the policy clouds (visual cloud seeded by the stamp), the same proprioception vector as the
dataset. Commands take the graph's path: action -> TwistStamped + gripper width target (what policy_node
publishes) -> SimCellCore.step_command, i.e. through the safety filter, one control step each.
Episode i uses scene seed ``seed + i``; seeds 0..69 (the first demos) and the scene seeds of the checkpoint's own
training demos (``checkpoint_demo_seeds``) are refused, so evaluation seeds start above them.
"""

from __future__ import annotations

import collections
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from msgs_py.stamps import seconds_to_ns
from vtdp_ros.graph.safety import action_to_twist
from vtdp_ros.policy.dataset import policy_rgb, reading_wrench, state_vector

DEMO_SEEDS = range(0, 70)


class PolicyObserver:
    """The recorder's observation path, for a live SimCellCore."""

    def __init__(self, core: Any, merger_settings: Any, image_size_px: int | None) -> None:
        from vtdp_ros.graph.merger import TwinMerger

        self.core = core
        self.merger = TwinMerger(merger_settings)
        self.image_size_px = image_size_px
        self._extrinsic: np.ndarray | None = None

    def observe(self) -> tuple[dict[str, np.ndarray], list[float]]:
        """(observation of the current step, both pads' normal forces)."""
        stamp = seconds_to_ns(float(self.core.world.sim_time_s))
        state = self.core.robot_state()
        self.merger.set_tcp(state.tcp_position_m)
        merged, wrenches, forces = None, {}, []
        for reading in self.core.tactile():
            position, quat = reading.pad_pose_base
            self.merger.set_pad_pose(reading.pad_name, position, quat, stamp)
            merged = self.merger.add_pad_points(reading.pad_name, stamp, reading.points_pad)
            wrenches[reading.pad_name] = reading_wrench(reading)
            forces.append(float(reading.normal_force_n))
        if merged is None:
            raise RuntimeError("tactile merge incomplete (pads missing)")
        frame = self.core.capture_camera()
        if self._extrinsic is None or not np.array_equal(self._extrinsic, frame.T_base_camera):
            self._extrinsic = frame.T_base_camera.copy()
            self.merger.set_camera_pose(frame.T_base_camera[:3, 3],
                                        Rotation.from_matrix(frame.T_base_camera[:3, :3]).as_quat())
        obs = {"point_cloud": self.merger.visual(frame.points_camera, seed=stamp % (2**32)).astype(np.float32),
               "tactile_point_cloud": np.asarray(merged, np.float32),
               "state": state_vector(state.tcp_position_m, state.tcp_quat_xyzw, state.gripper_width_m, wrenches)}
        if self.image_size_px:
            obs["img"] = policy_rgb(frame.rgb, self.image_size_px)
        return obs, forces


def command(core: Any, action7: np.ndarray) -> Any:
    """One control step of a 7-D action through the graph's command path (twist + gripper width target)."""
    action7 = np.asarray(action7, float)
    linear, angular = action_to_twist(action7[:6], core.control_dt_s, core.tcp_offset_m)
    core.set_gripper_target(float(core.world.robot.target_gripper_width_m()) + float(action7[6]))
    return core.step_command(linear, angular)


def run_episode(world: Any, core: Any, policy: Any, observer_settings: Any, task: str, seed: int,
                max_steps: int | None, contact_threshold_n: float, generator: torch.Generator,
                perturbed: Any = None, n_action_steps: int | None = None,
                temporal_ensemble: float | str | None = "checkpoint") -> dict[str, Any]:
    """One seeded episode until the task predicate holds or ``max_steps`` (default: the task's) run out.

    ``perturbed`` (PerturbedTask, ``--perturb``): the scene from the widened task config and noisy observations."""
    config = policy.config
    noise = None
    if perturbed is None:
        core.reset(task, seed)
    else:
        from sim_bridge.tasks import make_task
        from vtdp_ros.eval.perturbation import ObservationNoise

        core.reset(None, seed)  # homes the robot and clears the scene, as a task reset does before building
        world.task = make_task(task, world, seed=seed, config=perturbed.config)
        noise = ObservationNoise(perturbed.noise, seed)
    max_steps = max_steps or int(world.task.max_steps)
    image_size = config.encoder.image_size if "img" in config.obs_keys else None
    observer = PolicyObserver(core, observer_settings, image_size)
    from sim_bridge.contacts import ForceStatistics
    from vtdp_ros.policy.runner import PolicyRunner

    # history (edge-padded at the start), chunking and timing: the same code as policy_node
    runner = PolicyRunner(policy, n_action_steps, temporal_ensemble)
    runner.reset(generator=generator)
    contact_forces, hand, predict_s, flags = [], ForceStatistics(), runner.predict_s, collections.Counter()
    steps, success, stop, reached, at_end = 0, False, None, {}, {}
    while steps < max_steps:
        obs, forces = observer.observe()
        contact_forces += [f for f in forces if f > contact_threshold_n]  # the true forces, never the noisy ones
        if noise is not None:
            obs = noise(obs)
        report = command(core, runner.act(obs, float(core.world.robot.target_gripper_width_m())))
        flags.update(f for f in report.flags if not f.startswith("clipped_"))
        steps += 1
        hand.add(world.last_contacts)  # whole-hand contacts of this control step (sim_bridge.contacts)
        at_end = note_subgoals(world.task, reached)
        if world.protective_stop_event is not None:  # latched: the robot holds until reset, the episode ends
            stop = stop_record(world, steps)
            break
        if world.task.success():
            success = True
            break
    result = {"seed": seed, "success": success, "steps": steps, "contact_forces_n": contact_forces,
              "hand_step_means_n": list(hand.contact_step_means_n), "max_hand_force_n": hand.max_hand_force_n,
              "protective_stop": stop, "predict_s": predict_s, "safety_flags": dict(flags),
              "subgoals_reached": reached, "subgoals_at_end": at_end}
    if perturbed is not None:
        from vtdp_ros.eval.perturbation import out_of_range

        result["out_of_range"] = out_of_range(world.task.sampled, perturbed.train_ranges)
    return result


def note_subgoals(task: Any, reached: dict[str, bool]) -> dict[str, bool]:
    """Marks in ``reached`` every sub-goal of the task's predicate (sim_bridge.tasks: e.g. OP handle_grasped,
    lid_open, object_grasped, object_lifted, object_inside) that holds now: an episode's funnel, where it got to.
    Returns the sub-goals as they hold now (the last call's: the episode's end state)."""
    now = {name: bool(holds) for name, holds in task.subgoals().items()}
    for name, holds in now.items():
        reached[name] = reached.get(name, False) or holds
    return now


def stop_record(world: Any, steps: int) -> dict[str, Any]:
    """The latched protective stop event, with the control step it ended and the TCP's height then."""
    return {**world.protective_stop_event.to_dict(), "step": int(steps),
            "tcp_z_m": round(float(world.robot.tcp_pose()[0][2]), 4)}


def checkpoint_demo_seeds(checkpoint: Path) -> list[int]:
    """The scene seeds of the demos a checkpoint was trained on: its info's ``demo_seeds`` (written by
    ``vtdp policy train``), else those of its training dataset if that store is still there, else none known."""
    from vtdp_ros.policy.checkpoint import read_checkpoint
    from vtdp_ros.policy.dataset import DatasetError, episode_seeds

    info = read_checkpoint(checkpoint)[0].get("info", {})
    if "demo_seeds" in info:
        return [int(s) for s in info["demo_seeds"]]
    try:
        return episode_seeds(Path(info["data"])) if info.get("data") else []
    except DatasetError:
        return []


def _load_checked(method: str, checkpoint: Path) -> Any:
    from vtdp_ros.policy.checkpoint import load_policy
    from vtdp_ros.policy.policy import model_method

    policy = load_policy(checkpoint)
    if model_method(method) != policy.config.method:
        raise ValueError(f"--method {method} needs a {model_method(method)} checkpoint; {checkpoint} is "
                         f"{policy.config.method}")
    return policy


def evaluate_seeds(task: str, method: str, checkpoint: Path, seeds: list[int], max_steps: int | None,
                   threads: int, perturbation: Any = None, n_action_steps: int | None = None,
                   temporal_ensemble: float | str | None = "checkpoint") -> list[dict[str, Any]]:
    """Per-episode results of the given scene seeds (a fresh world and sampling noise seeded per episode, so an
    episode's result does not depend on the episodes before it, nor on how the seeds are split among workers)."""
    from sim_bridge.world import SimWorld
    from vtdp_ros.datagen.recording import load_datagen_config
    from vtdp_ros.graph.cell import SimCellCore
    from vtdp_ros.graph.config import load_safety

    torch.set_num_threads(threads)
    policy = _load_checked(method, checkpoint)
    datagen = load_datagen_config()
    perturbed = None
    if perturbation is not None:
        from vtdp_ros.eval.perturbation import PerturbedTask

        perturbed = PerturbedTask.build(task, perturbation)
    results = []
    for seed in seeds:
        # a fresh world per episode (~0.4 s): a reset world kept some state of the episodes before it; CP seed 1020
        # had 139 contact steps as the 6th episode of its world, 411 as the 21st, 139 in a fresh world
        with SimWorld(seed=seed) as world:
            core = SimCellCore(world, load_safety(), "lockstep")
            results.append(run_episode(world, core, policy, datagen.merger, task, seed, max_steps,
                                       datagen.contact_threshold_n, torch.Generator().manual_seed(seed), perturbed,
                                       n_action_steps, temporal_ensemble))
    return results


def _worker(args: tuple) -> list[dict[str, Any]]:
    return evaluate_seeds(*args)


def evaluate(task: str, method: str, checkpoint: Path, episodes: int, seed: int, max_steps: int | None = None,
             threads: int = 2, workers: int = 1, perturbation: Any = None,
             n_action_steps: int | None = None, temporal_ensemble: float | str | None = "checkpoint") -> dict[str, Any]:
    """The eval JSON of ``vtdp policy eval`` (``workers`` processes share the seeds in contiguous blocks;
    ``perturbation``: a vtdp_ros.eval.perturbation.Perturbation, described under the JSON's "perturbation")."""
    overlap = sorted(set(range(seed, seed + episodes)) & set(DEMO_SEEDS))
    if overlap:
        raise ValueError(f"--seed {seed}: evaluation seeds {overlap[0]}..{overlap[-1]} overlap the demo seeds "
                         f"{DEMO_SEEDS.start}..{DEMO_SEEDS.stop - 1}; use --seed >= {DEMO_SEEDS.stop}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    policy = _load_checked(method, checkpoint)  # fail before starting anything
    from vtdp_ros.policy.runner import PolicyRunner

    probe = PolicyRunner(policy, n_action_steps, temporal_ensemble)  # bad options fail here
    executed, ensemble = probe.n_action_steps, probe.temporal_ensemble
    trained = sorted(set(range(seed, seed + episodes)) & set(checkpoint_demo_seeds(checkpoint)))
    if trained:
        raise ValueError(f"--seed {seed}: evaluation seeds {trained[0]}..{trained[-1]} include scene seeds of "
                         f"{checkpoint}'s training demos (up to {max(checkpoint_demo_seeds(checkpoint))}); "
                         f"use seeds above them")
    seeds = list(range(seed, seed + episodes))
    if perturbation is not None:
        from vtdp_ros.eval.perturbation import PerturbedTask

        PerturbedTask.build(task, perturbation)  # a perturbation that breaks the task config fails here
    if workers == 1:
        results = evaluate_seeds(task, method, checkpoint, seeds, max_steps, threads, perturbation, n_action_steps,
                                 temporal_ensemble)
    else:
        import multiprocessing

        blocks = [b.tolist() for b in np.array_split(np.array(seeds), min(workers, episodes))]
        with multiprocessing.get_context("spawn").Pool(len(blocks)) as pool:
            parts = pool.map(_worker, [(task, method, checkpoint, b, max_steps, threads, perturbation,
                                        n_action_steps, temporal_ensemble) for b in blocks])
        results = [r for part in parts for r in part]
    return {**summarize(task, method, results, perturbation), "n_action_steps": executed,
            "temporal_ensemble": ensemble}


def _subgoal_shares(results: list[dict[str, Any]], key: str) -> dict[str, float]:
    """Sub-goal -> share of the episodes whose ``result[key]`` marks it true, in the task's order."""
    names = dict.fromkeys(name for r in results for name in r[key])
    return {name: round(sum(bool(r[key].get(name)) for r in results) / len(results), 4) for name in names}


def summarize(task: str, method: str, results: list[dict[str, Any]], perturbation: Any = None) -> dict[str, Any]:
    successes = [r for r in results if r["success"]]
    forces = [f for r in results for f in r["contact_forces_n"]]
    hand = [f for r in results for f in r["hand_step_means_n"]]
    predict = [s for r in results for s in r["predict_s"]]
    flags: collections.Counter = collections.Counter()
    for r in results:
        flags.update(r["safety_flags"])
    figures = {
        "task": task, "method": method, "episodes": len(results),
        "success_rate": round(len(successes) / len(results), 4) if results else 0.0,
        "avg_success_path_length": round(float(np.mean([r["steps"] for r in successes])), 2) if successes else None,
        "avg_contact_force_n": round(float(np.mean(forces)), 4) if forces else None,
        "avg_hand_force_n": round(float(np.mean(hand)), 4) if hand else None,
        "protective_stops": sum(r["protective_stop"] is not None for r in results),
        "inference_hz": round(len(predict) / float(np.sum(predict)), 2) if predict else None,
        "seeds": [r["seed"] for r in results], "successes": [bool(r["success"]) for r in results],
        "safety_filter_flags": dict(sorted(flags.items())),
        "max_hand_force_n": round(max((r["max_hand_force_n"] for r in results), default=0.0), 4),
        "notes": "contact force: both pads' normal force over contact periods (as datagen); hand force: the "
                 "whole-hand contact-periods rule of sim_bridge.contacts (mean over contact steps)",
        # per episode, in seed order: every pad normal force sample over contact periods (the report's box plots)
        "episode_contact_forces_n": [[round(float(f), 4) for f in r["contact_forces_n"]] for r in results],
        # per episode: the whole-hand force of each contact step (sim_bridge.contacts), as avg_hand_force_n uses
        "episode_hand_forces_n": [[round(float(f), 4) for f in r["hand_step_means_n"]] for r in results],
    }
    # what stopped the robot: "<reason>:<link>" counts, and per episode (seed order) the stop event or null
    causes = collections.Counter(f"{r['protective_stop']['reason']}:{r['protective_stop']['link']}"
                                 for r in results if r["protective_stop"] is not None)
    figures["protective_stop_causes"] = dict(causes.most_common())
    figures["episode_protective_stops"] = [r["protective_stop"] for r in results]
    # where the episodes got to: the share of episodes in which each of the task's sub-goals held at some control
    # step (in the task's order), and per episode (seed order) the sub-goals reached
    if results and all("subgoals_reached" in r for r in results):
        figures["subgoal_reached_rates"] = _subgoal_shares(results, "subgoals_reached")
        names = list(figures["subgoal_reached_rates"])
        figures["episode_subgoals_reached"] = [[n for n in names if r["subgoals_reached"].get(n)] for r in results]
    # as the episodes ended (a sub-goal true from the start, PB's ball_in_cup, reads as reached in every episode;
    # at the end it says whether it was kept)
    if results and all("subgoals_at_end" in r for r in results):
        figures["subgoal_end_rates"] = _subgoal_shares(results, "subgoals_at_end")
    if perturbation is not None:
        from vtdp_ros.eval.perturbation import PerturbedTask

        figures["perturbation"] = PerturbedTask.build(task, perturbation).describe(
            [r.get("out_of_range", []) for r in results])
    return figures
