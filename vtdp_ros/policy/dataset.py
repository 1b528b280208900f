"""VASK demo bags -> a DP3-style zarr replay buffer, and the sequence sampler that trains on it.

Layout (zarr v3, one group):

- data/point_cloud (T, 256, 3) float32: the merger's visual policy cloud, base frame
- data/tactile_point_cloud (T, 128, 3) float32: the merged tactile cloud of both pads, base frame
- data/state (T, 22) float32: STATE_NAMES (TCP position, rotation as the first two columns of R, gripper
  width, both pads' contact wrench in the pad frame)
- data/action (T, 7) float32: the relative TCP command {ax, ay, az, arx, ary, arz, ac} executed at that step
  (after the robot's per-step bounds), recovered from the TwistStamped and the gripper width target
  (see :func:`recover_actions`)
- data/skill_index (T,) int16: index into attrs["skill_names"] of the plan step running at that step
- data/img (T, H, W, 3) uint8: only when the bags carry the policy RGB stream
- meta/episode_ends (E,) int64, meta/episode_seed (E,) int64, meta/episode_instruction (E,) int16 (index into
  attrs["instructions"]); attrs: episode_ids, state_names, action_names, source manifest.

Every observation and the action of a step share one stamp (the recorder writes them before the step runs).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from msgs_py import images, pointcloud2
from msgs_py import topics as T

STATE_NAMES = (
    ["tcp_x_m", "tcp_y_m", "tcp_z_m"] + [f"tcp_r{r}{c}" for c in range(2) for r in range(3)] + ["gripper_width_m"]
    + [f"{side}_{k}" for side in T.PAD_SIDES for k in ("fx_n", "fy_n", "fz_n", "tx_nm", "ty_nm", "tz_nm")])
ACTION_NAMES = ["ax", "ay", "az", "arx", "ary", "arz", "ac"]
STATE_DIM = len(STATE_NAMES)  # 22
# The normalizer's span floor per state dimension (vtdp_ros.policy.policy.Normalizer): the smallest range the
# policy's input is scaled for, so that a dimension the demos hardly vary (the TCP's tilt, the pad torques about
# x and y) does not magnify sensor noise; a deviation of half the floor reaches the network as 1.
STATE_MIN_SPAN = np.array(
    [0.02] * 3                                       # TCP position, m
    + [0.5] * 6                                      # rotation entries (0.5: about 15 degrees of tilt)
    + [0.01]                                         # gripper width, m
    + [1.0, 1.0, 1.0, 0.01, 0.01, 0.01] * len(T.PAD_SIDES))  # per pad: force N, torque N m
assert len(STATE_MIN_SPAN) == STATE_DIM
ACTION_DIM = 7
POLICY_RGB_TOPIC = T.POLICY_RGB.name  # the downscaled D415 colour stream (vtdp_ros.datagen.recording)


class DatasetError(ValueError):
    """A bag, manifest or zarr store does not hold what the policy dataset needs."""


def rotation_6d(quat_xyzw: np.ndarray) -> np.ndarray:
    """First two columns of the rotation matrix (continuous, unlike a quaternion near w = 0: the TCP points
    down, so its quaternion sits at the sign flip)."""
    from scipy.spatial.transform import Rotation

    matrix = Rotation.from_quat(np.asarray(quat_xyzw, float)).as_matrix()
    return np.concatenate([matrix[..., :, 0], matrix[..., :, 1]], axis=-1)


def state_vector(tcp_position_m: np.ndarray, tcp_quat_xyzw: np.ndarray, gripper_width_m: float,
                 pad_wrenches: dict[str, np.ndarray]) -> np.ndarray:
    """(22,) proprioception in STATE_NAMES order; ``pad_wrenches[side]`` = (fx, fy, fz, tx, ty, tz) in the pad
    frame, as the contact_wrench message carries it (shear x, y; normal z; torque about z)."""
    pads = [np.asarray(pad_wrenches[side], float).reshape(6) for side in T.PAD_SIDES]
    return np.concatenate([np.asarray(tcp_position_m, float).reshape(3), rotation_6d(tcp_quat_xyzw),
                           [float(gripper_width_m)], *pads]).astype(np.float32)


def policy_rgb(rgb: np.ndarray, size_px: int) -> np.ndarray:
    """The D415 colour frame (H, W, 3) uint8 at the policy resolution (size_px x size_px, area-resized: the
    whole view is kept, the aspect is not)."""
    import cv2

    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be (H, W, 3), got {rgb.shape}")
    return np.ascontiguousarray(cv2.resize(rgb.astype(np.uint8), (size_px, size_px), interpolation=cv2.INTER_AREA))


def reading_wrench(reading: Any) -> np.ndarray:
    """A sim TactileReading as the (6,) pad wrench of its contact_wrench message."""
    shear = np.asarray(reading.shear_force_n, float).reshape(2)
    return np.array([shear[0], shear[1], float(reading.normal_force_n), 0.0, 0.0, float(reading.torque_nm)])


def recover_actions(linear_mps: np.ndarray, angular_radps: np.ndarray, gripper_target_m: np.ndarray,
                    limits: dict[str, float]) -> np.ndarray:
    """(T, 7) relative TCP commands *as executed* from the recorded commands.

    The recorder wrote ``action_to_twist(action[:6])`` and ``target = robot target before the step + ac``; the
    twist inverts with ``twist_to_action``. The robot then bounds the command (SimRobot.clip_action: translation
    and rotation norms, ac and the width range), so the command that was requested can be larger than what
    happened (the scripted approach asks for up to 7 cm a step). The policy learns the executed command: it
    executes identically and keeps the normalizer's range meaningful. The gripper target before step t is the
    executed target after step t-1, rebuilt step by step from the gripper's reset width.
    """
    from vtdp_ros.graph.safety import twist_to_action

    steps = len(gripper_target_m)
    actions = np.zeros((steps, ACTION_DIM), np.float64)
    executed = float(limits["initial_target_m"])
    for t in range(steps):
        six = twist_to_action(linear_mps[t], angular_radps[t], limits["control_dt_s"], limits["tcp_offset_m"])
        for part, bound in ((slice(0, 3), limits["max_translation_m"]), (slice(3, 6), limits["max_rotation_rad"])):
            norm = float(np.linalg.norm(six[part]))
            if norm > bound:
                six[part] *= bound / norm
        actions[t, :6] = six
        step = float(np.clip(float(gripper_target_m[t]) - executed, -limits["max_gripper_delta_m"],
                             limits["max_gripper_delta_m"]))
        new_target = float(np.clip(executed + step, limits["width_min_m"], limits["width_max_m"]))
        actions[t, 6] = new_target - executed
        executed = new_target
    return actions.astype(np.float32)


def gripper_targets_from_deltas(action: np.ndarray, episode_ends: np.ndarray, initial_target_m: float) -> np.ndarray:
    """(T, 7) actions with the gripper column turned from the step's executed change of the width target into
    the target after the step (each episode starts from ``initial_target_m``, the open gripper at reset)."""
    action = np.array(action, np.float32, copy=True)
    start = 0
    for end in np.asarray(episode_ends, np.int64):
        action[start:end, 6] = initial_target_m + np.cumsum(action[start:end, 6], dtype=np.float64)
        start = int(end)
    return action


@dataclass
class Episode:
    """One episode's arrays (all with the same leading T)."""

    episode_id: str
    seed: int
    instruction: str
    point_cloud: np.ndarray
    tactile_point_cloud: np.ndarray
    state: np.ndarray
    action: np.ndarray
    skills: list[str]
    img: np.ndarray | None = None


def robot_limits() -> dict[str, float]:
    from sim_bridge.config import load_cell_config

    config = load_cell_config()
    control, gripper = config.robot.control, config.robot.gripper
    return {"control_dt_s": 1.0 / control.control_hz, "tcp_offset_m": gripper.tcp_offset_from_tool0_m,
            "initial_target_m": gripper.width_max_m, "max_gripper_delta_m": control.max_gripper_delta_m,
            "width_min_m": gripper.width_min_m, "width_max_m": gripper.width_max_m,
            "max_translation_m": control.max_translation_m, "max_rotation_rad": control.max_rotation_rad}


def read_episode(bag_dir: Path, episode_id: str = "", seed: int = -1) -> Episode:
    """Decode one recorded episode bag (rosbags AnyReader, no ROS needed)."""
    from rosbags.highlevel import AnyReader

    from msgs_py import semantic

    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise DatasetError(f"{bag_dir}: episode bag folder does not exist")
    pads = {side: T.pad_topics(side).contact.name for side in T.PAD_SIDES}
    per_step: dict[str, dict[int, Any]] = {name: {} for name in [
        T.POLICY_VISUAL.name, T.POLICY_TACTILE.name, T.TCP_POSE.name, T.GRIPPER_STATE.name, T.TWIST_CMD.name,
        T.GRIPPER_CMD.name, POLICY_RGB_TOPIC, *pads.values()]}
    running: list[tuple[int, str]] = []
    instruction = ""
    with AnyReader([bag_dir]) as reader:
        for connection, stamp, raw in reader.messages():
            topic = connection.topic
            if topic in per_step:
                per_step[topic][stamp] = reader.deserialize(raw, connection.msgtype)
            elif topic == T.SKILL_STATUS.name:
                status = semantic.decode(reader.deserialize(raw, connection.msgtype).data, semantic.SkillStatus)
                if status.state == "running":
                    running.append((stamp, status.skill))
            elif topic == T.SKILL_PLAN.name:
                instruction = semantic.decode(reader.deserialize(raw, connection.msgtype).data,
                                              semantic.SkillPlan).instruction
    stamps = sorted(per_step[T.TWIST_CMD.name])
    if not stamps:
        raise DatasetError(f"{bag_dir}: no {T.TWIST_CMD.name} messages")
    required = [name for name in per_step if name != POLICY_RGB_TOPIC]
    for name in required:
        missing = [s for s in stamps if s not in per_step[name]]
        if missing:
            raise DatasetError(f"{bag_dir}: {name} lacks {len(missing)} of {len(stamps)} control-step stamps")

    def cloud(name: str, n_points: int) -> np.ndarray:
        out = np.stack([pointcloud2.msg_to_xyz(per_step[name][s], nan_policy="keep") for s in stamps])
        if out.shape[1:] != (n_points, 3):
            raise DatasetError(f"{bag_dir}: {name} clouds have shape {out.shape[1:]}, expected ({n_points}, 3)")
        return out.astype(np.float32)

    def vec3(v: Any) -> np.ndarray:
        return np.array([v.x, v.y, v.z], float)

    states = []
    for s in stamps:
        pose = per_step[T.TCP_POSE.name][s].pose
        quat = [pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w]
        width = float(per_step[T.GRIPPER_STATE.name][s].position[0])
        wrenches = {side: np.concatenate([vec3(per_step[topic][s].wrench.force),
                                          vec3(per_step[topic][s].wrench.torque)]) for side, topic in pads.items()}
        states.append(state_vector(vec3(pose.position), quat, width, wrenches))
    twists = [per_step[T.TWIST_CMD.name][s].twist for s in stamps]
    k = robot_limits()
    actions = recover_actions(
        np.array([vec3(t.linear) for t in twists]), np.array([vec3(t.angular) for t in twists]),
        np.array([float(per_step[T.GRIPPER_CMD.name][s].position[0]) for s in stamps]), k)
    running.sort()
    skills = []
    for s in stamps:
        current = [skill for stamp, skill in running if stamp <= s]
        skills.append(current[-1] if current else "")
    img = None
    if per_step[POLICY_RGB_TOPIC]:
        # at every commanded stamp, as every observation topic (a graph bag also holds the one after the last)
        if any(s not in per_step[POLICY_RGB_TOPIC] for s in stamps):
            raise DatasetError(f"{bag_dir}: {POLICY_RGB_TOPIC} is not recorded at every control step")
        img = np.stack([np.asarray(images.msg_to_image(per_step[POLICY_RGB_TOPIC][s], "rgb8")) for s in stamps])
    episode = Episode(episode_id or bag_dir.name, int(seed), instruction, cloud(T.POLICY_VISUAL.name, 256),
                      cloud(T.POLICY_TACTILE.name, 128), np.stack(states), actions, skills, img)
    validate_episode(episode, str(bag_dir))
    return episode


def validate_episode(episode: Episode, where: str) -> None:
    """Shapes and finiteness of one episode; raises DatasetError naming the array."""
    steps = len(episode.action)
    expected = {"point_cloud": (steps, 256, 3), "tactile_point_cloud": (steps, 128, 3),
                "state": (steps, STATE_DIM), "action": (steps, ACTION_DIM)}
    for name, shape in expected.items():
        array = getattr(episode, name)
        if array.shape != shape:
            raise DatasetError(f"{where}: {name} has shape {array.shape}, expected {shape}")
        if not np.isfinite(array).all():
            bad = int((~np.isfinite(array)).any(axis=tuple(range(1, array.ndim))).sum())
            raise DatasetError(f"{where}: {name} holds NaN/inf at {bad} step(s)")
    if len(episode.skills) != steps:
        raise DatasetError(f"{where}: {len(episode.skills)} skill labels for {steps} steps")
    if episode.img is not None and (episode.img.ndim != 4 or episode.img.shape[0] != steps
                                    or episode.img.shape[3] != 3 or episode.img.dtype != np.uint8):
        raise DatasetError(f"{where}: img has shape {episode.img.shape} {episode.img.dtype}, "
                           "expected (T, H, W, 3) uint8")


def kept_episodes(manifest: Path) -> list[tuple[Path, str, int]]:
    """(bag folder, episode id, seed) of every kept episode of a datagen manifest."""
    manifest = Path(manifest)
    if not manifest.is_file():
        raise DatasetError(f"{manifest}: manifest not found")
    try:
        data = json.loads(manifest.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise DatasetError(f"{manifest}: not a datagen manifest ({type(error).__name__}: {error})") from None
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
        raise DatasetError(f"{manifest}: not a datagen manifest (no 'episodes' list)")
    kept = []
    for index, entry in enumerate(data["episodes"]):
        if not isinstance(entry, dict) or not entry.get("kept"):
            continue
        missing = [key for key in ("bag", "episode_id", "seed") if key not in entry]
        if missing or not isinstance(entry["bag"], str) or isinstance(entry["seed"], bool) \
                or not isinstance(entry["seed"], int):
            raise DatasetError(f"{manifest}: episodes[{index}]: a kept episode needs 'bag' (str), 'episode_id' and "
                               f"'seed' (int); missing or wrong: {missing or ['bag/seed type']}")
        kept.append((manifest.parent / entry["bag"], str(entry["episode_id"]), int(entry["seed"])))
    return kept


def write_zarr(episodes: Iterable[Episode], out: Path, attrs: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write episodes into a new zarr store at ``out``; returns a summary."""
    import zarr

    episodes = list(episodes)
    if not episodes:
        raise DatasetError("no episodes to write")
    has_img = [e.img is not None for e in episodes]
    if any(has_img) and not all(has_img):
        raise DatasetError("some episodes carry the policy RGB stream and some do not; record them alike")
    out = Path(out)
    if out.exists():
        raise DatasetError(f"{out}: exists; remove it or choose another --out")
    skill_names = sorted({s for e in episodes for s in e.skills})
    instructions = sorted({e.instruction for e in episodes})
    root = zarr.open_group(str(out), mode="w")
    data, meta = root.create_group("data"), root.create_group("meta")

    def put(group: Any, name: str, array: np.ndarray, chunk_rows: int) -> None:
        chunks = (min(chunk_rows, max(1, len(array))),) + array.shape[1:]
        group.create_array(name, shape=array.shape, dtype=array.dtype, chunks=chunks)[...] = array

    for name in ["point_cloud", "tactile_point_cloud", "state", "action"]:
        put(data, name, np.concatenate([getattr(e, name) for e in episodes]).astype(np.float32), 256)
    put(data, "skill_index", np.concatenate(
        [np.array([skill_names.index(s) for s in e.skills], np.int16) for e in episodes]), 4096)
    if all(has_img):
        put(data, "img", np.concatenate([e.img for e in episodes]), 256)
    put(meta, "episode_ends", np.cumsum([len(e.action) for e in episodes]).astype(np.int64), 4096)
    put(meta, "episode_seed", np.array([e.seed for e in episodes], np.int64), 4096)
    put(meta, "episode_instruction", np.array([instructions.index(e.instruction) for e in episodes], np.int16), 4096)
    root.attrs.update({"format": "vtdp_replay_v1", "episode_ids": [e.episode_id for e in episodes],
                       "instructions": instructions, "skill_names": skill_names, "state_names": STATE_NAMES,
                       "action_names": ACTION_NAMES, **(attrs or {})})
    return {"episodes": len(episodes), "steps": int(sum(len(e.action) for e in episodes)), "img": all(has_img),
            "skill_names": skill_names, "instructions": instructions}


def build_dataset(manifest: Path, out: Path, limit: int | None = None) -> dict[str, Any]:
    """`vtdp dataset build`: every kept bag of ``manifest`` into a zarr store at ``out``."""
    entries = kept_episodes(manifest)[:limit]
    if not entries:
        raise DatasetError(f"{manifest}: no kept episodes")
    episodes = [read_episode(bag, episode_id, seed) for bag, episode_id, seed in entries]
    return write_zarr(episodes, out, {"manifest": str(manifest)})


# ---- loading + sampling ----------------------------------------------------------------------------


@dataclass
class ReplayBuffer:
    """The zarr store in memory (the stores are tens of MB)."""

    data: dict[str, np.ndarray]
    episode_ends: np.ndarray
    attrs: dict[str, Any]

    @property
    def n_episodes(self) -> int:
        return len(self.episode_ends)

    @property
    def n_steps(self) -> int:
        return int(self.episode_ends[-1]) if len(self.episode_ends) else 0

    def episode_slices(self) -> list[tuple[int, int]]:
        starts = np.concatenate([[0], self.episode_ends[:-1]])
        return [(int(a), int(b)) for a, b in zip(starts, self.episode_ends, strict=True)]


def episode_seeds(path: Path) -> list[int]:
    """The scene seeds of a store's demo episodes (meta/episode_seed); DatasetError if it has none."""
    import zarr

    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: dataset not found (build it with `vtdp dataset build`)")
    try:
        return [int(s) for s in zarr.open_group(str(path), mode="r")["meta/episode_seed"][...]]
    except KeyError:
        raise DatasetError(f"{path}: missing array meta/episode_seed") from None


def load_replay(path: Path, keys: Iterable[str] | None = None) -> ReplayBuffer:
    """Read a store written by :func:`write_zarr`, checking shapes and finiteness (DatasetError otherwise)."""
    import zarr

    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: dataset not found (build it with `vtdp dataset build`)")
    try:
        root = zarr.open_group(str(path), mode="r")
        ends = np.asarray(root["meta/episode_ends"][...], np.int64)
        names = list(keys) if keys is not None else [k for k in root["data"].array_keys()]
        data = {name: np.asarray(root[f"data/{name}"][...]) for name in names}
        attrs = dict(root.attrs)
    except KeyError as error:
        raise DatasetError(f"{path}: missing array {error}") from None
    steps = int(ends[-1]) if len(ends) else 0
    if len(ends) == 0 or np.any(np.diff(ends) <= 0) or ends[0] <= 0:
        raise DatasetError(f"{path}: meta/episode_ends must be strictly increasing and positive, got {ends[:5]}...")
    expected = {"point_cloud": (steps, 256, 3), "tactile_point_cloud": (steps, 128, 3), "state": (steps, STATE_DIM),
                "action": (steps, ACTION_DIM), "skill_index": (steps,)}
    for name, array in data.items():
        if name in expected and array.shape != expected[name]:
            raise DatasetError(f"{path}: data/{name} has shape {array.shape}, expected {expected[name]}")
        if name == "img" and (array.ndim != 4 or array.shape[0] != steps or array.shape[3] != 3):
            raise DatasetError(f"{path}: data/img has shape {array.shape}, expected ({steps}, H, W, 3)")
        if array.dtype.kind == "f" and not np.isfinite(array).all():
            raise DatasetError(f"{path}: data/{name} holds NaN/inf")
    return ReplayBuffer(data, ends, attrs)


def split_episodes(n_episodes: int, val_ratio: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(train, val) episode indices; at least one training episode, validation empty only when val_ratio = 0."""
    if not 0.0 <= val_ratio < 1.0:
        raise ValueError(f"val_ratio must be in [0, 1), got {val_ratio}")
    order = np.random.default_rng(seed).permutation(n_episodes)
    n_val = 0 if val_ratio == 0 else min(n_episodes - 1, max(1, round(val_ratio * n_episodes)))
    return np.sort(order[n_val:]), np.sort(order[:n_val])


class SequenceSampler:
    """diffusion_policy-style windows of ``horizon`` steps over the chosen episodes, padded at the edges.

    A window may start up to ``pad_before`` steps before an episode and end up to ``pad_after`` steps after
    it; padded steps repeat the episode's first / last step (edge padding), so every step of an episode is
    the current observation of some window.
    """

    def __init__(self, replay: ReplayBuffer, episodes: Iterable[int], horizon: int, pad_before: int,
                 pad_after: int, keys: Iterable[str]) -> None:
        if horizon < 1 or pad_before < 0 or pad_after < 0:
            raise ValueError(f"need horizon >= 1 and pads >= 0, got {horizon}, {pad_before}, {pad_after}")
        self.replay, self.horizon, self.keys = replay, horizon, list(keys)
        slices = replay.episode_slices()
        rows = []
        for index in episodes:
            start, end = slices[int(index)]
            length = end - start
            for i in range(-pad_before, length - horizon + pad_after + 1):
                rows.append((start, end, start + i))
        self.windows = np.array(rows, np.int64).reshape(-1, 3)

    def __len__(self) -> int:
        return len(self.windows)

    def indices(self, window: int) -> np.ndarray:
        start, end, first = self.windows[window]
        return np.clip(np.arange(first, first + self.horizon), start, end - 1)

    def batch(self, windows: np.ndarray) -> dict[str, np.ndarray]:
        """{key: (B, horizon, ...)} for the given window indices."""
        rows = np.stack([self.indices(int(w)) for w in windows])
        return {key: self.replay.data[key][rows] for key in self.keys}
