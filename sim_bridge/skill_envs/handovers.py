"""Hand-over starts: the state in which a plan hands a held object to the next skill, recorded and restored.

A held-object skill trained only from a hand-made set-up meets a different start in a plan: in PB the F_p Grasp
and Move hand the cup to Rotate pinched lighter, lower, elsewhere and with the fingers commanded less far inside
it than any set-up drew (README, "A pour"). Widening the set-up one dimension at a time did not converge, so a
held skill may instead start from recorded hand-overs (skill keys ``start_bank``: a file written by
``vtdp skills handovers``, ``start_bank_share``: the share of episodes that start from it, default 1).

An entry holds what the physics needs to continue: the arm's joints, each finger's position, the commanded
width, the object's spec (the drawn masses and friction) and its poses: the cup and its ball (family "cup", PB's
Rotate), or the OP box with its lid angle (family "knob", the knob pinched for ``open_lid``). Velocities are
not kept: a hand-over happens at a skill boundary, where the arm is at rest, and the restored scene settles for
a few hold steps before the episode starts.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p

from sim_bridge import objects

BANK_KIND = "vtdp_handover_bank"
BANK_VERSION = 1


class HandoverBankError(ValueError):
    """A start bank that cannot be used (missing, corrupt, another kind of file, empty)."""


def _pose(world: Any, body: int) -> list[float]:
    position, quat = p.getBasePositionAndOrientation(body, physicsClientId=world.client)
    return [*map(float, position), *map(float, quat)]


def _robot_entry(world: Any) -> dict[str, Any]:
    """What every entry holds of the robot: the arm's joints, each finger, the commanded width."""
    robot = world.robot
    return {"arm_joints_rad": robot.joint_positions().tolist(),
            "finger_positions_m": robot.finger_positions().tolist(),
            "target_gripper_width_m": float(robot.target_gripper_width_m())}


def capture_cup_handover(world: Any, cup: objects.CupWithBall, **labels: Any) -> dict[str, Any]:
    """The robot + PB cup + ball state now, as a JSON-ready bank entry (``labels``: seed, task, ...)."""
    return {**labels, "family": "cup", **_robot_entry(world),
            "cup_spec": dataclasses.asdict(cup.spec),
            "cup_pose": _pose(world, cup.cup_id), "ball_pose": _pose(world, cup.ball_id)}


def restore_cup_handover(world: Any, entry: dict[str, Any]) -> objects.CupWithBall:
    """Rebuild the entry's cup and ball in ``world`` (task bodies removed first) and put robot and objects in
    the recorded state; returns the cup. The caller lets the scene settle (hold steps)."""
    world.remove_task_bodies()
    spec = objects.CupSpec(**entry["cup_spec"])
    cup_pose, ball_pose = entry["cup_pose"], entry["ball_pose"]
    cup = objects.add_cup_with_ball(world, spec, (cup_pose[0], cup_pose[1]))
    for body, pose in ((cup.cup_id, cup_pose), (cup.ball_id, ball_pose)):
        p.resetBasePositionAndOrientation(body, pose[:3], pose[3:], physicsClientId=world.client)
        p.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=world.client)
    world.robot.restore(np.asarray(entry["arm_joints_rad"], float), np.asarray(entry["finger_positions_m"], float),
                        float(entry["target_gripper_width_m"]))
    return cup


def capture_knob_handover(world: Any, box: objects.LidBox, **labels: Any) -> dict[str, Any]:
    """The robot + OP lidded box (its spec, base pose, lid angle) now, with the knob pinched, as a bank entry."""
    return {**labels, "family": "knob", **_robot_entry(world),
            "box_spec": dataclasses.asdict(box.spec), "box_pose": _pose(world, box.body_id),
            "lid_angle_rad": float(box.lid_angle_rad(world))}


def restore_knob_handover(world: Any, entry: dict[str, Any]) -> objects.LidBox:
    """Rebuild the entry's box (task bodies removed first) with its lid where it was, and the robot as recorded;
    returns the box. The caller lets the scene settle (hold steps)."""
    world.remove_task_bodies()
    spec = objects.LidBoxSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in entry["box_spec"].items()})
    pose = entry["box_pose"]
    yaw_rad = float(p.getEulerFromQuaternion(pose[3:])[2])
    box = objects.add_lid_box(world, spec, (pose[0], pose[1]), yaw_rad, lid_angle_rad=float(entry["lid_angle_rad"]))
    world.robot.restore(np.asarray(entry["arm_joints_rad"], float), np.asarray(entry["finger_positions_m"], float),
                        float(entry["target_gripper_width_m"]))
    return box


ENTRY_KEYS = {"cup": ("cup_spec", "cup_pose", "ball_pose"), "knob": ("box_spec", "box_pose", "lid_angle_rad")}


def write_bank(path: Path, entries: list[dict[str, Any]], source: dict[str, Any]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps({"kind": BANK_KIND, "version": BANK_VERSION, "source": source, "entries": entries},
                              indent=1))
    tmp.replace(path)  # atomic: an interrupted write leaves the old bank
    return path


_BANKS: dict[Path, list[dict[str, Any]]] = {}


def load_bank(path: str | Path) -> list[dict[str, Any]]:
    """The entries of a start bank (cached per path); a clear error for a missing, corrupt or empty one."""
    from sim_bridge.config import REPO_ROOT

    resolved = Path(path) if Path(path).is_absolute() else REPO_ROOT / path
    if resolved in _BANKS:
        return _BANKS[resolved]
    if not resolved.is_file():
        raise HandoverBankError(f"start bank {resolved} does not exist (write it with `vtdp skills handovers`)")
    try:
        data = json.loads(resolved.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise HandoverBankError(f"start bank {resolved} is not valid JSON: {error}") from error
    if not isinstance(data, dict) or data.get("kind") != BANK_KIND:
        raise HandoverBankError(f"start bank {resolved} is not a hand-over bank (kind != {BANK_KIND!r})")
    entries = data.get("entries")
    if not isinstance(entries, list) or not entries:
        raise HandoverBankError(f"start bank {resolved} has no entries")
    for index, entry in enumerate(entries):
        family = entry.get("family", "cup") if isinstance(entry, dict) else None   # version-1 banks: cups only
        if family not in ENTRY_KEYS:
            raise HandoverBankError(f"start bank {resolved}: entry {index} has family {family!r}, expected one of "
                                    f"{sorted(ENTRY_KEYS)}")
        keys = ("arm_joints_rad", "finger_positions_m", "target_gripper_width_m", *ENTRY_KEYS[family])
        missing = [k for k in keys if k not in entry]
        if missing:
            raise HandoverBankError(f"start bank {resolved}: entry {index} lacks {missing}")
        poses = ([*entry["cup_pose"], *entry["ball_pose"]] if family == "cup"
                 else [*entry["box_pose"], entry["lid_angle_rad"]])
        numbers = [*entry["arm_joints_rad"], *entry["finger_positions_m"], entry["target_gripper_width_m"], *poses]
        if not np.isfinite(np.asarray(numbers, float)).all():
            raise HandoverBankError(f"start bank {resolved}: entry {index} has a non-finite number")
    _BANKS[resolved] = entries
    return entries
