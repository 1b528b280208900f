"""Record one VASK episode as a rosbag2 (MCAP) while the PlanExecutor runs it in-process (no ROS graph).

At every control step (``SimWorld.step``, 20 Hz sim time) the recorder writes, stamped with the sim time
*before* the step (so observation and command of a step share one stamp: the (o_t, a_t) pair a policy learns):

- /joint_states, /gripper/joint_states, TCP pose, F/T wrench (the sim cell's RobotState code path);
- the commanded action: TwistStamped (tool0, m/s, rad/s) + the gripper's absolute width target (JointState),
  the exact inverses of the sim cell's command conversions (twist_to_action, gripper_target_to_delta);
- per GelSight pad: contact cloud (pad frame), contact wrench, pad pose (optionally the 32FC1 depth image);
- the policy-ready clouds (visual 256 + tactile 128, base frame) from the TwinMerger core, with the merger
  settings of the lockstep graph; the full D415 cloud every ``camera_points_every_n_steps`` (0 = never);

once: the camera extrinsic, the plan (SkillPlan JSON) and the EpisodeEvent ``start``; per plan step the
SkillStatus transitions (running -> succeeded / failed / aborted); at the end the EpisodeEvent ``end``
(or ``abort`` when execution raised). The bag is always finished (closed + renamed atomically by
EpisodeBag); nothing is left under ``.partial/`` unless the process itself dies. A SIGINT/SIGTERM
(vtdp_ros.datagen.interrupts) is acted on at the next control step, between whole messages: the bag
gets its ``abort`` event, is closed into ``rejected/`` and :class:`EpisodeInterrupted` carries it out.

The recorder is the executor's ExecutionObserver: ``before_control_step`` sees every command the world is
about to execute (skills, the Open primitive, the scripted approach, settle steps), and the skill hooks give
the transitions.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from msgs_py import geometry, images, pointcloud2, semantic
from msgs_py import topics as T
from msgs_py.semantic import SkillPlan
from msgs_py.stamps import seconds_to_ns
from sim_bridge import validation
from sim_bridge.config import config_dir
from sim_bridge.config import load_yaml as load_sim_yaml
from vtdp_ros.datagen import interrupts
from vtdp_ros.datagen.cdr import serialize
from vtdp_ros.graph.bagging import EpisodeBag
from vtdp_ros.graph.cell import SimCellCore
from vtdp_ros.graph.cell_messages import (
    camera_extrinsic_message,
    camera_points_message,
    robot_state_messages,
    tactile_messages,
)
from vtdp_ros.graph.cloud_ops import CropRegion
from vtdp_ros.graph.config import load_safety, load_yaml
from vtdp_ros.graph.merger import MergerSettings, TwinMerger
from vtdp_ros.graph.safety import action_to_twist
from vtdp_ros.policy.dataset import POLICY_RGB_TOPIC, policy_rgb
from vtdp_ros.skills.executor import ExecutionObserver


class DatagenConfigError(validation.ConfigError):
    """config/datagen.yaml is missing a key or holds a bad value."""


@dataclasses.dataclass(frozen=True)
class DatagenConfig:
    out_root: str
    max_mean_contact_force_n: float | None     # None: that filter is off
    max_peak_contact_force_n: float | None
    merger: MergerSettings
    camera_points_every_n_steps: int
    tactile_depth_images: bool
    contact_threshold_n: float
    # Whole-hand force filter (every robot link vs the task objects, sim_bridge.contacts); None: off.
    max_mean_hand_force_n: float | None = None
    max_peak_hand_force_n: float | None = None
    policy_rgb_size_px: int = 0  # D415 colour at the policy resolution on POLICY_RGB_TOPIC every step (0 = off)


def load_datagen_config(path: Path | None = None) -> DatagenConfig:
    """config/datagen.yaml (+ the merger settings of its ``merger_graph``), every value checked.

    A force threshold may be null (that filter is off); NaN, inf, zero or negative thresholds are errors.
    """
    path = Path(path) if path is not None else config_dir() / "datagen.yaml"
    name = path.name
    try:
        data = validation.load_yaml_file(path)
        validation.check_keys(data, ("version", "out_root", "filter", "recording"), name)
        flt = validation.mapping(validation.require_key(data, "filter", name), f"{name}: filter")
        rec = validation.mapping(validation.require_key(data, "recording", name), f"{name}: recording")
        validation.check_keys(flt, ("max_mean_contact_force_n", "max_peak_contact_force_n", "max_mean_hand_force_n",
                                    "max_peak_hand_force_n"), f"{name}: filter")
        hand_mean, hand_peak = (
            validation.number(flt.get(key), f"{name}: filter.{key}", gt=0, allow_none=True)
            for key in ("max_mean_hand_force_n", "max_peak_hand_force_n"))
        validation.check_keys(rec, ("merger_graph", "camera_points_every_n_steps", "tactile_depth_images",
                                    "policy_rgb_size_px"), f"{name}: recording")
        max_mean, max_peak = (
            validation.number(validation.require_key(flt, key, f"{name}: filter"), f"{name}: filter.{key}",
                              gt=0, allow_none=True)
            for key in ("max_mean_contact_force_n", "max_peak_contact_force_n"))
        if max_mean is not None and max_peak is not None and max_peak < max_mean:
            raise DatagenConfigError(f"{name}: filter.max_peak_contact_force_n: expected >= max_mean_contact_force_n "
                                     f"({max_mean}), got {max_peak}")
        graph = validation.text(validation.require_key(rec, "merger_graph", f"{name}: recording"),
                                f"{name}: recording.merger_graph")
        try:
            settings = _merger_settings(graph)
        except validation.ConfigError as error:
            raise DatagenConfigError(f"{name}: recording.merger_graph ({graph}): {error}") from None
        defaults = validation.mapping(load_sim_yaml(config_dir() / "skill_training.yaml").get("defaults", {}),
                                      "skill_training.yaml: defaults")
        threshold = validation.number(defaults.get("contact_threshold_n"),
                                      "skill_training.yaml: defaults.contact_threshold_n", gt=0)
        return DatagenConfig(
            out_root=validation.text(validation.require_key(data, "out_root", name), f"{name}: out_root"),
            max_mean_contact_force_n=max_mean, max_peak_contact_force_n=max_peak, merger=settings,
            camera_points_every_n_steps=validation.integer(
                validation.require_key(rec, "camera_points_every_n_steps", f"{name}: recording"),
                f"{name}: recording.camera_points_every_n_steps", ge=0),
            tactile_depth_images=validation.boolean(
                validation.require_key(rec, "tactile_depth_images", f"{name}: recording"),
                f"{name}: recording.tactile_depth_images"),
            contact_threshold_n=threshold, max_mean_hand_force_n=hand_mean, max_peak_hand_force_n=hand_peak,
            policy_rgb_size_px=validation.integer(rec.get("policy_rgb_size_px", 0),
                                                  f"{name}: recording.policy_rgb_size_px", ge=0))
    except DatagenConfigError:
        raise
    except validation.ConfigError as error:
        raise DatagenConfigError(str(error)) from None


def _merger_settings(graph: str) -> MergerSettings:
    """The twin_merger parameters of a graph config: crop box, point counts (> 0), voxel size (>= 0)."""
    label = Path(graph).name
    where = f"{label}: parameters.twin_merger"
    parameters = validation.mapping(load_yaml(graph).get("parameters", {}), f"{label}: parameters")
    merger = validation.mapping(parameters.get("twin_merger"), where)
    box_min = validation.number_list(validation.require_key(merger, "crop_box_min_m", where),
                                     f"{where}.crop_box_min_m", length=3)
    box_max = validation.number_list(validation.require_key(merger, "crop_box_max_m", where),
                                     f"{where}.crop_box_max_m", length=3)
    if not all(low < high for low, high in zip(box_min, box_max, strict=True)):
        raise DatagenConfigError(f"{where}.crop_box_max_m: expected > crop_box_min_m on every axis, got "
                                 f"min {box_min} max {box_max}")
    radius = validation.number(validation.require_key(merger, "gripper_radius_m", where),
                               f"{where}.gripper_radius_m", gt=0)
    counts = [validation.integer(validation.require_key(merger, key, where), f"{where}.{key}", gt=0)
              for key in ("n_visual", "n_tactile", "prefilter_max_points")]
    voxel = validation.number(validation.require_key(merger, "voxel_m", where), f"{where}.voxel_m", ge=0)
    return MergerSettings(CropRegion.from_lists(box_min, box_max, radius), *counts, voxel)


def recorded_topics(config: DatagenConfig) -> dict[str, str]:
    """Topic name -> ROS type of an episode bag (every one a contract topic)."""
    specs = [T.JOINT_STATES, T.GRIPPER_STATE, T.TCP_POSE, T.FT_WRENCH, T.TWIST_CMD, T.GRIPPER_CMD,
             T.POLICY_VISUAL, T.POLICY_TACTILE, T.CAMERA_EXTRINSICS, T.SKILL_PLAN, T.SKILL_STATUS, T.EPISODE_EVENTS]
    for side in T.PAD_SIDES:
        pads = T.pad_topics(side)
        specs += [pads.points, pads.contact, pads.pose] + ([pads.depth] if config.tactile_depth_images else [])
    if config.camera_points_every_n_steps:
        specs.append(T.CAMERA_POINTS)
    topics = {s.name: s.msg_type for s in specs}
    if config.policy_rgb_size_px:
        topics[POLICY_RGB_TOPIC] = "sensor_msgs/msg/Image"
    return topics


def per_step_topics(config: DatagenConfig) -> list[str]:
    """Topics written exactly once per control step."""
    skip = {T.CAMERA_EXTRINSICS.name, T.SKILL_PLAN.name, T.SKILL_STATUS.name, T.EPISODE_EVENTS.name,
            T.CAMERA_POINTS.name}
    return [name for name in recorded_topics(config) if name not in skip]


@dataclasses.dataclass
class Recording:
    """What one recorded episode left: the finished bag and the figures the filter needs."""

    episode_id: str
    bag_path: Path | None
    steps: int                                  # control steps recorded (= messages per per-step topic)
    contact_forces_n: list[float]               # both pads' normal forces over contact periods (recorded steps)
    result: Any = None                          # the executor's EpisodeResult (None when execution raised)
    error: str | None = None
    seconds: float = 0.0
    counts: dict[str, int] = dataclasses.field(default_factory=dict)

    @property
    def mean_contact_force_n(self) -> float | None:
        return float(np.mean(self.contact_forces_n)) if self.contact_forces_n else None

    @property
    def peak_contact_force_n(self) -> float | None:
        return float(np.max(self.contact_forces_n)) if self.contact_forces_n else None


class EpisodeRecorder(ExecutionObserver):
    """Writes the contract topics of one episode into an EpisodeBag while the world steps."""

    def __init__(self, world: Any, bag: EpisodeBag, config: DatagenConfig) -> None:
        self.world = world
        self.bag = bag
        self.config = config
        self.core = SimCellCore(world, load_safety(), "lockstep")  # the sim cell's state / sensor code paths
        self.merger = TwinMerger(config.merger)
        self._types = recorded_topics(config)
        self.steps = 0
        self.forces: list[float] = []
        self.plan_id = ""
        self._extrinsic: np.ndarray | None = None

    # ---- time and writing ----
    def now_ns(self) -> int:
        return seconds_to_ns(float(self.world.sim_time_s))

    def _write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        self.bag.write(topic, stamp_ns, serialize(msg, self._types[topic]))

    # ---- the executor hooks ----
    def before_control_step(self, action: np.ndarray) -> None:
        interrupts.check()  # a pending SIGINT/SIGTERM stops the episode here, with the bag at a whole step
        self.record_step(np.asarray(action, float))

    def skill_started(self, index: int, step: Any) -> None:
        self.status(index, step.skill, "running")

    def skill_finished(self, index: int, step: Any, records: list[Any]) -> None:
        """``succeeded`` / ``failed`` with the records' outcomes (the scripted helper's included)."""
        outcomes = [{"skill": r.skill, "outcome": r.outcome, "steps": r.steps} for r in records]
        failed = any(r.outcome != "success" for r in records)
        self.status(index, step.skill, "failed" if failed else "succeeded", json.dumps(outcomes))

    def skill_aborted(self, index: int, step: Any, error: BaseException) -> None:
        self.status(index, step.skill, "aborted", f"{type(error).__name__}: {error}")

    def plan_started(self, plan: SkillPlan, replan: int) -> None:
        """A replanned plan takes over after a failed step: it is written to the bag, its statuses carry its id."""
        self.plan(plan)

    def record_step(self, action: np.ndarray) -> None:
        """Observation of the current state + the command about to be executed, one stamp (recorded before the
        step runs: a step whose execution raises is in the bag)."""
        stamp = self.now_ns()
        state = self.core.robot_state()
        for topic, msg in robot_state_messages(state, stamp).items():
            self._write(topic, stamp, msg)
        # the command: the inverse of what sim_robot_node does with TwistStamped + gripper width target
        linear, angular = action_to_twist(action[:6], self.core.control_dt_s, self.core.tcp_offset_m)
        self._write(T.TWIST_CMD.name, stamp, geometry.twist_to_msg(linear, angular, T.TOOL0_FRAME, stamp))
        target = float(self.world.robot.target_gripper_width_m()) + float(action[6])
        self._write(T.GRIPPER_CMD.name, stamp, geometry.joint_state_to_msg([T.GRIPPER_JOINT], [target], stamp_ns=stamp))
        self.merger.set_tcp(state.tcp_position_m)
        merged = None
        for reading in self.core.tactile():
            side, pads = reading.pad_name, T.pad_topics(reading.pad_name)
            for kind, msg in tactile_messages(reading, stamp, self.config.tactile_depth_images).items():
                self._write(getattr(pads, kind).name, stamp, msg)
            position, quat = reading.pad_pose_base
            if float(reading.normal_force_n) > self.config.contact_threshold_n:
                self.forces.append(float(reading.normal_force_n))
            self.merger.set_pad_pose(side, position, quat, stamp)
            merged = self.merger.add_pad_points(side, stamp, reading.points_pad)
        if merged is None:
            raise RuntimeError(f"tactile merge incomplete at step {self.steps} (pads: {self.world.robot.pad_names})")
        self._write(T.POLICY_TACTILE.name, stamp, pointcloud2.xyz_to_msg(merged, T.BASE_FRAME, stamp))
        frame_ = self.core.capture_camera()
        if self._extrinsic is None or not np.array_equal(self._extrinsic, frame_.T_base_camera):
            self._extrinsic = frame_.T_base_camera.copy()
            extrinsic = camera_extrinsic_message(frame_.T_base_camera, stamp)
            self._write(T.CAMERA_EXTRINSICS.name, stamp, extrinsic)
            self.merger.set_camera_pose(frame_.T_base_camera[:3, 3], Rotation.from_matrix(
                frame_.T_base_camera[:3, :3]).as_quat())
        visual = self.merger.visual(frame_.points_camera, seed=stamp % (2**32))
        self._write(T.POLICY_VISUAL.name, stamp, pointcloud2.xyz_to_msg(visual, T.BASE_FRAME, stamp))
        if self.config.policy_rgb_size_px:
            rgb = policy_rgb(frame_.rgb, self.config.policy_rgb_size_px)
            self._write(POLICY_RGB_TOPIC, stamp, images.image_to_msg(rgb, "rgb8", T.CAMERA_COLOR_FRAME, stamp))
        every = self.config.camera_points_every_n_steps
        if every and self.steps % every == 0:
            self._write(T.CAMERA_POINTS.name, stamp, camera_points_message(frame_, stamp))
        self.steps += 1

    # ---- semantic messages ----
    def event(self, event: semantic.EpisodeEvent) -> None:
        self._write(T.EPISODE_EVENTS.name, self.now_ns(), semantic.encode(event))

    def plan(self, plan: SkillPlan) -> None:
        self.plan_id = plan.plan_id
        self._write(T.SKILL_PLAN.name, self.now_ns(), semantic.encode(plan))

    def status(self, index: int, skill: str, state: str, message: str = "") -> None:
        status = semantic.SkillStatus(self.plan_id, index, skill, state, message)  # type: ignore[arg-type]
        self._write(T.SKILL_STATUS.name, self.now_ns(), semantic.encode(status))


class EpisodeInterrupted(BaseException):  # noqa: N818 - not an error: the run was asked to stop
    """An interrupt (SIGINT/SIGTERM, KeyboardInterrupt, SystemExit) stopped the episode; its bag is finished
    in ``rejected/`` (``recording.bag_path``); ``interrupt`` is the original exception, to be re-raised."""

    def __init__(self, recording: Recording, interrupt: BaseException) -> None:
        super().__init__(str(interrupt) or type(interrupt).__name__)
        self.recording = recording
        self.interrupt = interrupt


def record_episode(world: Any, executor: Any, plan: SkillPlan, out_dir: Path, episode_id: str, task: str,
                   seed: int, config: DatagenConfig) -> Recording:
    """Execute ``plan`` with ``executor`` (on ``world``, scene already reset) and record it into
    ``out_dir/<episode_id>`` (finished bag). An exception from execution is caught: the bag gets an
    ``abort`` event and is finished all the same; the Recording carries the error."""
    started = time.perf_counter()
    # a SIGINT/SIGTERM waits while the bag is created or written (its guard) and acts at once otherwise
    bag = EpisodeBag(out_dir, episode_id, recorded_topics(config), guard=interrupts.deferred)
    recorder = EpisodeRecorder(world, bag, config)
    result, error = None, None
    try:
        with interrupts.responsive():
            recorder.event(semantic.EpisodeEvent("start", episode_id, task=task, seed=int(seed),
                                                 info={"plan_id": plan.plan_id}))
            recorder.plan(plan)
            result = executor.execute(plan, observer=recorder)
            if result is not None:
                for record in result.records:
                    if record.outcome == "not_run":
                        recorder.status(record.index, record.skill, "aborted", "not run: an earlier plan step failed")
            forces = recorder.forces
            recorder.event(semantic.EpisodeEvent(
                "end", episode_id, task=task, seed=int(seed), success=bool(result.task_success),
                info={"failure": result.failure, "control_steps": result.control_steps,
                      "recorded_steps": recorder.steps,
                      "mean_contact_force_n": float(np.mean(forces)) if forces else None,
                      "peak_contact_force_n": float(np.max(forces)) if forces else None}))
    except BaseException as exc:  # noqa: BLE001 - any failure of one episode is recorded, not fatal
        error = f"{type(exc).__name__}: {exc}"
        recorder.event(semantic.EpisodeEvent("abort", episode_id, task=task, seed=int(seed), info={"error": error}))
        if not isinstance(exc, Exception):  # Ctrl-C / SIGTERM / exit: finish the bag into rejected/, stop
            path = bag.finish(Path(out_dir) / "rejected" / episode_id)
            _drop_empty_partial(out_dir)
            recording = Recording(episode_id, path, recorder.steps, list(recorder.forces), None, error,
                                  time.perf_counter() - started, dict(bag.counts))
            raise EpisodeInterrupted(recording, exc) from exc
    path = bag.finish()
    _drop_empty_partial(out_dir)
    return Recording(episode_id, path, recorder.steps, list(recorder.forces), result, error,
                     time.perf_counter() - started, dict(bag.counts))


def _drop_empty_partial(out_dir: Path) -> None:
    partial_root = Path(out_dir) / ".partial"
    if partial_root.is_dir() and not any(partial_root.iterdir()):
        partial_root.rmdir()
