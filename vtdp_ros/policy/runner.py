"""ROS-free core of policy_node: observation assembly by stamp, observation history, action chunking, the
absolute gripper target, and observation staleness.

The in-process closed loop (vtdp_ros.eval.closed_loop.run_episode) and policy_node act the same way: the first
observation of an episode fills the whole history (edge padding, as the sampler pads an episode's first
window); a chunk of ``n_action_steps`` actions is predicted when the queue is empty and executed one per
control step; the sampling noise comes from a generator seeded with the episode's scene seed.

Optional temporal ensembling (ACT, Zhao et al. 2023): each prediction's whole chunk (``n_pred_actions``) is kept,
and a step executes the weighted mean of every kept chunk's action for that step, weight exp(-m * i) with i = 0
for the oldest prediction. Predictions stay as often as without it (every ``n_action_steps`` steps); what changes
is that one outlying sample (a wide gripper width mid-carry) is averaged with the one or two earlier predictions
of the same step instead of executing alone.
"""

from __future__ import annotations

import collections
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from msgs_py import topics as T
from vtdp_ros.policy.dataset import state_vector

# The parts of one observation set; each arrives on its own topic with the step's stamp.
PARTS = ("tcp_pose", "gripper", *(f"wrench_{side}" for side in T.PAD_SIDES), "point_cloud", "tactile_point_cloud")


def temporal_ensemble_setting(text: str) -> float | str | None:
    """A temporal-ensembling setting as text (`vtdp policy eval --temporal-ensemble`, policy_node's parameter) ->
    PolicyRunner's argument: '' or 'checkpoint' -> "checkpoint" (the checkpoint's config), 'off' -> None, else the
    weight decay m, a finite number >= 0. ValueError names what it got."""
    word = text.strip().lower()
    if word in ("", "checkpoint"):
        return "checkpoint"
    if word == "off":
        return None
    try:
        value = float(word)
    except ValueError:
        value = float("nan")
    if not (np.isfinite(value) and value >= 0):
        raise ValueError(f"expected '' or 'checkpoint' (the checkpoint's), 'off' or a number >= 0, got {text!r}")
    return value


class PolicyRunner:
    """History of the last ``n_obs_steps`` observations and the queue of actions still to execute."""

    def __init__(self, policy: Any, n_action_steps: int | None = None,
                 temporal_ensemble: float | str | None = "checkpoint") -> None:
        """``temporal_ensemble``: "checkpoint" (the config's ``temporal_ensemble``), None (off) or the decay m."""
        self.policy = policy
        config = policy.config
        self.n_obs_steps = int(config.n_obs_steps)
        steps = int(n_action_steps or config.n_action_steps)
        if not 1 <= steps <= int(config.n_pred_actions):
            raise ValueError(f"n_action_steps must be 1..{config.n_pred_actions} (the checkpoint's predicted "
                             f"actions), got {steps}")
        self.n_action_steps = steps
        if temporal_ensemble == "checkpoint":
            temporal_ensemble = config.temporal_ensemble
        if temporal_ensemble is not None and not (isinstance(temporal_ensemble, int | float)
                                                  and np.isfinite(temporal_ensemble) and temporal_ensemble >= 0):
            raise ValueError(f"temporal_ensemble is the weight decay m >= 0 (None: off), got {temporal_ensemble}")
        self.temporal_ensemble = None if temporal_ensemble is None else float(temporal_ensemble)
        self.chunks: collections.deque = collections.deque()  # (first step, (n_pred, 7) chunk), oldest first
        self.step = 0
        self.obs_keys = tuple(config.obs_keys)
        self.device = next(policy.parameters()).device
        self.history: collections.deque = collections.deque(maxlen=self.n_obs_steps)
        self.queue: list[np.ndarray] = []
        self.generator = torch.Generator()
        self.predict_s: list[float] = []

    def reset(self, generator_seed: int | None = None, generator: torch.Generator | None = None) -> None:
        """A new episode: empty history and queue; sampling noise from ``generator`` or a generator seeded with
        the episode's seed."""
        self.history.clear()
        self.replan()
        self.step = 0
        self.generator = generator if generator is not None else torch.Generator().manual_seed(int(generator_seed or 0))

    def act(self, obs: dict[str, np.ndarray], gripper_target_m: float | None = None) -> np.ndarray:
        """The (7,) relative action of this control step for the newest observation.

        ``gripper_target_m``: the gripper's commanded width now (the robot's in-process, GripperTarget's in
        policy_node); needed by a checkpoint whose gripper action is the absolute target (config.gripper_action
        "target"), which returns as the delta that reaches it, so callers always execute a delta."""
        absolute = self.policy.config.gripper_action == "target"
        if absolute and gripper_target_m is None:
            raise ValueError("this checkpoint's gripper action is the absolute width target: pass the current "
                             "gripper_target_m")
        missing = [k for k in self.obs_keys if k not in obs]
        if missing:
            raise ValueError(f"observation lacks {missing} (the policy reads {list(self.obs_keys)})")
        if not self.history:  # edge padding, as the sampler pads an episode's first window
            self.history.extend([obs] * self.n_obs_steps)
        else:
            self.history.append(obs)
        if not self.queue:
            batch = {k: torch.from_numpy(np.stack([h[k] for h in self.history])[None]).to(self.device)
                     for k in self.obs_keys}
            started = time.perf_counter()
            out = self.policy.predict_action(batch, self.generator)
            self.predict_s.append(time.perf_counter() - started)
            key = "action" if self.n_action_steps == self.policy.config.n_action_steps else "chunk"
            self.queue = list(out[key][0, : self.n_action_steps].cpu().numpy())
            if self.temporal_ensemble is not None:
                self.chunks.append((self.step, out["chunk"][0].cpu().numpy().astype(np.float64)))
        action = np.asarray(self.queue.pop(0), np.float64)  # a row popped from the queue: ours to change
        if self.temporal_ensemble is not None:
            action = self._ensembled()
        self.step += 1
        if absolute:
            action[6] -= float(gripper_target_m)
        return action

    def replan(self) -> None:
        """Drop the queued actions (and the kept chunks): the next step predicts from a fresh observation."""
        self.queue = []
        self.chunks.clear()

    def _ensembled(self) -> np.ndarray:
        """Weighted mean over the kept chunks of their action for this step (ACT's exp(-m * i), oldest i = 0)."""
        while self.chunks and self.step - self.chunks[0][0] >= len(self.chunks[0][1]):
            self.chunks.popleft()  # predictions whose chunk ended before this step
        rows = np.stack([chunk[self.step - first] for first, chunk in self.chunks])
        weights = np.exp(-float(self.temporal_ensemble) * np.arange(len(rows)))
        return (weights[:, None] * rows).sum(axis=0) / weights.sum()


@dataclass
class GripperTarget:
    """The absolute gripper width target the policy's relative ``ac`` commands integrate to.

    The gripper topic takes an absolute width, the policy outputs a relative one. The target is tracked as the
    robot tracks it (sim_bridge.robot: the safety filter's speed bound, the per-step bound, the width range),
    starting from the open gripper at reset, so the width the robot is asked for is the same as in-process.
    Not mirrored: the contact-limit filter removing closing above the pad force limit, and a protective stop.
    """

    initial_m: float
    width_min_m: float
    width_max_m: float
    max_delta_m: float
    target_m: float = field(init=False)

    def __post_init__(self) -> None:
        self.target_m = float(self.initial_m)

    def reset(self) -> None:
        self.target_m = float(self.initial_m)

    def command(self, ac_m: float) -> float:
        """Absolute width (m) to send for a relative step ``ac_m``; the tracked target becomes what executes."""
        requested = float(self.target_m + ac_m)
        executed = float(np.clip(requested - self.target_m, -self.max_delta_m, self.max_delta_m))
        new_width = float(np.clip(self.target_m + executed, self.width_min_m, self.width_max_m))
        if abs((new_width - self.target_m) - executed) > 1e-12:  # as SimRobot.clip_action reports it
            executed = new_width - self.target_m
        self.target_m += executed
        return requested

    @classmethod
    def from_config(cls) -> GripperTarget:
        from vtdp_ros.graph.config import load_safety
        from vtdp_ros.policy.dataset import robot_limits

        limits = robot_limits()
        delta = min(limits["max_gripper_delta_m"], load_safety().max_gripper_speed_m_s * limits["control_dt_s"])
        return cls(limits["initial_target_m"], limits["width_min_m"], limits["width_max_m"], delta)


class ObservationAssembler:
    """Collects the parts of observation sets by stamp; an observation is complete when every part of one
    stamp is in. Sets begun before it (incomplete ones) are dropped once a set completes."""

    def __init__(self, max_pending: int = 32) -> None:
        self.pending: dict[int, dict[str, Any]] = {}
        self.newest: dict[str, int] = {}  # part -> stamp of its newest message (staleness)
        self.max_pending = max_pending

    def add(self, part: str, stamp_ns: int, value: Any) -> tuple[int, dict[str, np.ndarray]] | None:
        """Store a part; returns (stamp, observation) when this completes the set of ``stamp_ns``."""
        if part not in PARTS:
            raise ValueError(f"unknown observation part {part!r}; known: {PARTS}")
        self.newest[part] = int(stamp_ns)
        entry = self.pending.setdefault(int(stamp_ns), {})
        entry[part] = value
        while len(self.pending) > self.max_pending:
            self.pending.pop(next(iter(self.pending)))  # the oldest entry
        if len(entry) < len(PARTS):
            return None
        # drop this set and every set begun before it, by arrival: a lockstep reset restarts sim time, so the
        # next episode's first stamp is smaller than the last episode's last one
        keys = list(self.pending)
        for stamp in keys[: keys.index(int(stamp_ns)) + 1]:
            del self.pending[stamp]
        return int(stamp_ns), observation_from_parts(entry)

    def clear(self) -> None:
        self.pending.clear()
        self.newest.clear()


def observation_from_parts(parts: dict[str, Any]) -> dict[str, np.ndarray]:
    """The policy observation (dataset layout) from one stamp's parts: tcp_pose = (position, quat_xyzw),
    gripper = width (m), wrench_<side> = (6,) pad-frame wrench, clouds (N, 3) in base."""
    position, quat = parts["tcp_pose"]
    wrenches = {side: np.asarray(parts[f"wrench_{side}"], float) for side in T.PAD_SIDES}
    return {"point_cloud": np.asarray(parts["point_cloud"], np.float32),
            "tactile_point_cloud": np.asarray(parts["tactile_point_cloud"], np.float32),
            "state": state_vector(position, quat, float(parts["gripper"]), wrenches)}


def stale_parts(newest_ns: dict[str, int], now_ns: int, stale_observation_ms: float) -> list[str]:
    """Parts missing, or whose newest message is older than ``stale_observation_ms`` at ``now_ns``."""
    limit_ns = int(stale_observation_ms * 1e6)
    return [p for p in PARTS if p not in newest_ns or now_ns - newest_ns[p] > limit_ns]
