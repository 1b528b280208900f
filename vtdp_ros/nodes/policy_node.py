"""policy_node: VT-DP in the graph. Merged policy clouds + robot state -> action chunks -> TwistStamped and
gripper width commands (through sim_robot's safety filter, like every command).

Logic lives in vtdp_ros.policy.runner. Modes (parameter ``mode``):
- ``lockstep``: acts once per complete observation set (TCP pose, gripper width, both pad wrenches, visual
  and tactile cloud of one stamp) and stamps its commands with that stamp, so a run is deterministic. An
  episode starts with the cell's reset_done event (its seed seeds the sampling noise, as in-process). A set
  that does not complete within ``stale_observation_ms`` (wall time) is reported STALE; nothing is sent,
  because in lockstep any command, a zero twist too, would advance the simulation.
- ``realtime``: a timer at ``control_hz`` executes the newest observation; a part missing or older than
  ``stale_observation_ms`` -> zero twist, gripper held at its target, STALE on /diagnostics.
A missing or corrupt checkpoint is one error line and exit 2.

On the real cell (digital-twin deployment, config/graphs/real.yaml): ``observation_pairing: newest`` builds each
observation from the newest message of every part (drivers stamp independently; each part must still be younger
than ``stale_observation_ms``), and ``proprio_alignment`` (config/calibration/proprio_alignment.yaml, `vtdp
calibrate proprio`) maps the real proprioception onto the sim's (per dimension scale + offset) before the policy.
Commands still go out on the command topics, which safety_node gates before the driver.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # spinning OpenMP threads collapse on a shared CPU

import numpy as np  # noqa: E402
from rclpy.node import Node  # noqa: E402

from msgs_py import geometry, pointcloud2, semantic  # noqa: E402
from msgs_py import topics as T  # noqa: E402
from msgs_py.errors import MessageFormatError  # noqa: E402
from msgs_py.stamps import time_to_ns  # noqa: E402
from vtdp_ros.graph.safety import action_to_twist  # noqa: E402
from vtdp_ros.nodes.common import (  # noqa: E402
    declare,
    diagnostics,
    diagnostics_publisher,
    now_ns,
    publisher,
    steady_timer,
    subscription,
)
from vtdp_ros.policy.runner import (  # noqa: E402
    PARTS,
    GripperTarget,
    ObservationAssembler,
    PolicyRunner,
    stale_parts,
    temporal_ensemble_setting,
)


def _temporal_ensemble(text: str) -> float | str | None:
    """Parameter temporal_ensemble: '' the checkpoint's setting, 'off', or ACT's weight decay m >= 0."""
    try:
        return temporal_ensemble_setting(text)
    except ValueError as error:
        raise ValueError(f"parameter temporal_ensemble: {error}") from None


class PolicyNode(Node):
    def __init__(self) -> None:
        super().__init__("policy")
        p = declare(self, {"checkpoint": "", "mode": "lockstep", "control_hz": 20.0, "n_action_steps": 0,
                           "stale_observation_ms": 200.0, "device": "cpu", "threads": 1, "seed": 0,
                           "diagnostics_period_s": 0.5, "observation_pairing": "stamp", "proprio_alignment": ""})
        from rcl_interfaces.msg import ParameterDescriptor

        # a string ('' the checkpoint's, 'off') or a number (-p temporal_ensemble:=0.5): typed at run time
        p["temporal_ensemble"] = self.declare_parameter("temporal_ensemble", "",
                                                        ParameterDescriptor(dynamic_typing=True)).value
        if p["observation_pairing"] not in ("stamp", "newest"):
            raise ValueError(f"parameter observation_pairing: expected 'stamp' or 'newest', got "
                             f"{p['observation_pairing']!r}")
        if p["observation_pairing"] == "newest" and p["mode"] != "realtime":
            raise ValueError("parameter observation_pairing: 'newest' needs mode realtime (lockstep pairs by stamp)")
        if p["mode"] not in ("lockstep", "realtime"):
            raise ValueError(f"parameter mode: expected 'lockstep' or 'realtime', got {p['mode']!r}")
        for key in ("control_hz", "stale_observation_ms", "diagnostics_period_s"):
            if not float(p[key]) > 0 or not np.isfinite(float(p[key])):
                raise ValueError(f"parameter {key}: expected a finite number > 0, got {p[key]!r}")
        if int(p["threads"]) < 1 or int(p["n_action_steps"]) < 0:
            raise ValueError(f"parameters threads >= 1 and n_action_steps >= 0 (0: the checkpoint's), got "
                             f"{p['threads']}, {p['n_action_steps']}")
        if not str(p["checkpoint"]):
            raise ValueError("parameter checkpoint: a policy .safetensors path is required")
        import torch

        from vtdp_ros.policy.checkpoint import load_policy
        from vtdp_ros.policy.dataset import robot_limits

        if p["device"] not in ("cpu", "cuda") or (p["device"] == "cuda" and not torch.cuda.is_available()):
            raise ValueError(f"parameter device: expected 'cpu' or 'cuda' (when available), got {p['device']!r}")
        torch.set_num_threads(int(p["threads"]))
        from vtdp_ros.graph.config import resolve_config_path

        # models/... is found in the resolved models dir (checkout or installed share/vtdp_ros/models)
        policy = load_policy(resolve_config_path(str(p["checkpoint"])), device=str(p["device"]))
        self.alignment = None
        if str(p["proprio_alignment"]):
            from vtdp_ros.real.alignment import load_proprio_alignment

            self.alignment = load_proprio_alignment(resolve_config_path(str(p["proprio_alignment"])))
        self.pair_newest = p["observation_pairing"] == "newest"
        self.newest_parts: dict[str, tuple[int, object]] = {}
        if "img" in policy.config.obs_keys:
            raise ValueError(f"{p['checkpoint']}: method {policy.config.method} reads RGB; policy_node serves the "
                             "point-cloud methods (vtdp, dp3)")
        self.runner = PolicyRunner(policy, int(p["n_action_steps"]) or None,
                                   _temporal_ensemble(str(p["temporal_ensemble"])))
        self.runner.reset(int(p["seed"]))
        self.gripper = GripperTarget.from_config()
        self.assembler = ObservationAssembler()
        limits = robot_limits()
        self.control_dt_s, self.tcp_offset_m = limits["control_dt_s"], limits["tcp_offset_m"]
        self.lockstep = p["mode"] == "lockstep"
        self.stale_ms = float(p["stale_observation_ms"])
        self.seed = int(p["seed"])
        self.resets: list[int] = []  # seeds of reset_done events not yet consumed by an episode start
        self.last_stamp: int | None = None
        self.waiting: tuple[int, dict] | None = None  # lockstep: an episode's first observation, until reset_done
        self.latest: tuple[int, dict] | None = None  # realtime: the newest complete observation
        self.pending_since: dict[int, float] = {}
        self.steps, self.stale, self.stale_parts = 0, False, []
        self._twist = publisher(self, T.TWIST_CMD)
        self._gripper = publisher(self, T.GRIPPER_CMD)
        self._diag = diagnostics_publisher(self)
        qos = "record" if self.lockstep else None  # lockstep: deep queues, every observation set counts
        subscription(self, T.TCP_POSE, self._guard("tcp_pose", geometry.msg_to_pose), qos=qos)
        subscription(self, T.GRIPPER_STATE, self._guard("gripper", lambda m: float(
            geometry.msg_to_joint_state(m, [T.GRIPPER_JOINT]).position[0])), qos=qos)
        for side in T.PAD_SIDES:
            subscription(self, T.pad_topics(side).contact,
                         self._guard(f"wrench_{side}", lambda m: np.concatenate(geometry.msg_to_wrench(m))), qos=qos)
        for part, spec in (("point_cloud", T.POLICY_VISUAL), ("tactile_point_cloud", T.POLICY_TACTILE)):
            subscription(self, spec, self._guard(part, lambda m: pointcloud2.msg_to_xyz(m, nan_policy="reject")),
                         qos=qos)
        subscription(self, T.EPISODE_EVENTS, self._on_event)
        if not self.lockstep:
            self.create_timer(1.0 / float(p["control_hz"]), self._on_control_timer)
        steady_timer(self, 0.05, self._check_lockstep_stale)
        steady_timer(self, float(p["diagnostics_period_s"]), self._publish_diagnostics)
        self.get_logger().info(f"policy up: {policy.config.method}, mode={p['mode']}, "
                               f"{self.runner.n_action_steps} of {policy.config.n_pred_actions} actions per chunk")

    # ---- inputs -------------------------------------------------------------------------------------
    def _guard(self, part: str, convert):  # noqa: ANN001, ANN202
        def callback(msg) -> None:  # noqa: ANN001
            try:
                value = convert(msg)
            except MessageFormatError as error:
                self.get_logger().warning(f"rejected {part} message: {error}")
                return
            stamp = time_to_ns(msg.header.stamp)
            if self.pair_newest:  # real drivers: every part its own stamp; the control timer takes the newest
                self.assembler.newest[part] = stamp
                self.newest_parts[part] = (stamp, value)
                return
            self.pending_since.setdefault(stamp, time.monotonic())
            done = self.assembler.add(part, stamp, value)
            if done is not None:  # by arrival, as the assembler drops sets (sim time restarts at a reset)
                keys = list(self.pending_since)
                for key in keys[: keys.index(stamp) + 1]:
                    del self.pending_since[key]
                self._on_observation(*done)

        return callback

    def _on_event(self, msg) -> None:  # noqa: ANN001
        try:
            event = semantic.decode(msg, expected=semantic.EpisodeEvent)
        except (MessageFormatError, ValueError):
            return  # other kinds of events are not ours to judge
        if event.event == "reset_done":
            self.resets = [int(event.seed)]  # a reset supersedes one whose episode never started
            if self.waiting is not None:
                self._on_observation(*self.waiting)

    def _aligned(self, obs: dict) -> dict:
        """The real proprioception mapped onto the sim's (identity without an alignment file)."""
        if self.alignment is not None:
            obs = {**obs, "state": self.alignment.apply(obs["state"])}
        return obs

    def _on_observation(self, stamp: int, obs: dict) -> None:
        obs = self._aligned(obs)
        new_episode = self.last_stamp is None or stamp <= self.last_stamp  # sim time restarts at every reset
        if not self.lockstep:
            if new_episode and self.last_stamp is not None:
                self._start_episode(self.resets.pop(0) if self.resets else self.seed)
            self.latest, self.last_stamp = (stamp, obs), stamp
            return
        if new_episode:
            if not self.resets:
                self.waiting = (stamp, obs)
                return
            self.waiting = None
            self._start_episode(self.resets.pop(0))
        self.last_stamp = stamp
        self._execute(self.runner.act(obs, self.gripper.target_m), stamp)

    def _start_episode(self, seed: int) -> None:
        self.runner.reset(seed)
        self.gripper.reset()

    # ---- commands -----------------------------------------------------------------------------------
    def _execute(self, action7: np.ndarray, stamp: int) -> None:
        """Gripper target first, then the twist of the same step (the lockstep sim takes a queued target)."""
        width = self.gripper.command(float(action7[6]))
        self._gripper.publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [width], stamp_ns=stamp))
        linear, angular = action_to_twist(action7[:6], self.control_dt_s, self.tcp_offset_m)
        self._twist.publish(geometry.twist_to_msg(linear, angular, T.TOOL0_FRAME, stamp))
        self.steps += 1

    def _on_control_timer(self) -> None:
        stale = stale_parts(self.assembler.newest, now_ns(self), self.stale_ms)
        if self.pair_newest and not stale and len(self.newest_parts) == len(PARTS):
            from vtdp_ros.policy.runner import observation_from_parts

            stamp = max(t for t, _ in self.newest_parts.values())
            self.latest = (stamp, self._aligned(observation_from_parts({k: v for k, (_, v) in
                                                                        self.newest_parts.items()})))
        if stale or self.latest is None:
            self._hold(stale or ["observation"])
            return
        action = self.runner.act(self.latest[1], self.gripper.target_m)
        if self.pair_newest:  # hardware: an inference that outlasted the observation's freshness must not move
            late = stale_parts(self.assembler.newest, now_ns(self), self.stale_ms)
            if late:
                self._hold([f"{part} (after inference)" for part in late])
                return
        self._set_stale([])
        self._execute(action, now_ns(self))

    def _hold(self, parts: list[str]) -> None:
        """Zero twist, gripper held at its target, STALE; the action queue is dropped."""
        self.runner.replan()  # from a fresh observation once it is back
        self._set_stale(parts)
        self._gripper.publish(geometry.joint_state_to_msg([T.GRIPPER_JOINT], [self.gripper.target_m],
                                                          stamp_ns=now_ns(self)))
        self._twist.publish(geometry.twist_to_msg([0.0] * 3, [0.0] * 3, T.TOOL0_FRAME, now_ns(self)))

    def _check_lockstep_stale(self) -> None:
        if self.lockstep:
            waited = [time.monotonic() - t for t in self.pending_since.values()]
            late = bool(waited) and max(waited) * 1000.0 > self.stale_ms
            newest = self.assembler.pending.get(next(reversed(self.pending_since)), {}) if self.pending_since else {}
            self._set_stale([p for p in PARTS if p not in newest] if late else [])

    def _set_stale(self, parts: list[str]) -> None:
        if bool(parts) != self.stale:
            self.stale, self.stale_parts = bool(parts), parts
            if parts:
                self.get_logger().error(f"observation STALE: {parts}")
            else:
                self.get_logger().info("observation back")
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        predict = self.runner.predict_s
        values = {"steps": self.steps, "predictions": len(predict),
                  "inference_hz": f"{len(predict) / sum(predict):.2f}" if predict else "none"}
        status = ("observation", "stale" if self.stale else "ok",
                  f"STALE: {','.join(self.stale_parts)}" if self.stale else "ok", values)
        self._diag.publish(diagnostics(self, now_ns(self), [status]))


def main(argv: list[str] | None = None) -> int:
    from vtdp_ros.nodes.common import run_main

    return run_main(lambda: [PolicyNode()], argv)


if __name__ == "__main__":
    raise SystemExit(main())
