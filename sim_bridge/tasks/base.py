"""Task base class and geometric helpers shared by the four benchmark tasks.

A task builds its objects in a `SimWorld` with seeded domain randomization, exposes the privileged
state as a flat dict (positions in the base frame, joint positions, contact flags), and judges that
state with pure predicate functions: the same functions run on a live world and on a recorded or
constructed state, which is how the tests check them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from sim_bridge import objects
from sim_bridge.tasks.config import Placement, Range, RigidObjectConfig, TaskConfig
from sim_bridge.transforms import matrix_to_pose

if TYPE_CHECKING:
    from sim_bridge.world import SimWorld

State = dict[str, Any]


def local_point(position_m: np.ndarray, quat_xyzw: np.ndarray, point_m: np.ndarray) -> np.ndarray:
    """A base-frame point expressed in the frame (position, quaternion)."""
    rotation = Rotation.from_quat(quat_xyzw).as_matrix()
    return rotation.T @ (np.asarray(point_m, float) - np.asarray(position_m, float))


def tilt_rad(quat_xyzw: np.ndarray) -> float:
    """Angle between a frame's z axis and world up."""
    z_axis = Rotation.from_quat(quat_xyzw).as_matrix()[:, 2]
    return float(np.arccos(np.clip(z_axis[2], -1.0, 1.0)))


def yaw_rad(quat_xyzw: np.ndarray) -> float:
    x_axis = Rotation.from_quat(quat_xyzw).as_matrix()[:, 0]
    return float(np.arctan2(x_axis[1], x_axis[0]))


def box_bottom_z_m(position_m: np.ndarray, quat_xyzw: np.ndarray, size_m: np.ndarray) -> float:
    half = np.asarray(size_m, float) / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    rotation = Rotation.from_quat(quat_xyzw).as_matrix()
    return float((corners @ rotation.T + np.asarray(position_m))[:, 2].min())


def pads_in_contact(world: SimWorld, body: int, link: int | None = None) -> tuple[bool, bool]:
    """(left pad touches body [link], right pad touches it): both = the object is pinched."""
    robot = world.robot
    touching = []
    extra = {} if link is None else {"linkIndexB": link}
    for pad in robot.pad_names:
        contacts = p.getContactPoints(robot.body_id, body, linkIndexA=robot.pad_links[pad],
                                      physicsClientId=world.client, **extra)
        touching.append(len(contacts) > 0)
    return touching[0], touching[1]


def robot_touches(world: SimWorld, body: int) -> bool:
    return len(p.getContactPoints(world.robot.body_id, body, physicsClientId=world.client)) > 0


@dataclass
class Task:
    """One episode's task instance: its objects, the values drawn for them, and its predicates."""

    world: SimWorld
    config: TaskConfig
    seed: int
    sampled: dict[str, float] = field(default_factory=dict)     # every randomized value, by name
    ranges: dict[str, Range] = field(default_factory=dict)      # the range each value was drawn from

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.build()

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def instruction(self) -> str:
        return self.config.instruction

    @property
    def max_steps(self) -> int:
        return self.config.max_steps

    # ---- randomization -------------------------------------------------------------------------
    def draw(self, name: str, value_range: Range) -> float:
        """Sample one value; recorded so tests can check it lies in its declared range."""
        value = value_range.sample(self.rng)
        self.sampled[name] = value
        self.ranges[name] = value_range
        return value

    def draw_placement(self, prefix: str, placement: Placement) -> tuple[float, float, float]:
        return (self.draw(f"{prefix}.x_m", placement.x_m), self.draw(f"{prefix}.y_m", placement.y_m),
                self.draw(f"{prefix}.yaw_rad", placement.yaw_rad))

    def add_placed_object(self, object_config: RigidObjectConfig) -> objects.RigidObject:
        """Draw the object's size scale, mass, friction and placement (in that order), then add it."""
        scale = self.draw("object.size_scale", object_config.size_scale)
        size = tuple(float(s * scale) for s in object_config.size_m)
        mass = self.draw("object.mass_kg", object_config.mass_kg)
        friction = self.draw("object.friction", object_config.friction)
        x, y, yaw = self.draw_placement("object", object_config.placement)
        return objects.add_block(self.world, size, mass, friction, (x, y), yaw, tuple(object_config.rgba),
                                 name="object")

    def settle(self, steps: int = 10) -> None:
        """Let objects come to rest before the episode starts (holding the robot at home)."""
        for _ in range(steps):
            self.world.hold()

    # ---- to be provided by each task --------------------------------------------------------------
    def build(self) -> None:
        raise NotImplementedError

    def privileged_state(self) -> State:
        raise NotImplementedError

    def subgoals(self, state: State | None = None) -> dict[str, bool]:
        raise NotImplementedError

    def success(self, state: State | None = None) -> bool:
        raise NotImplementedError

    # ---- shared state pieces -----------------------------------------------------------------------
    def robot_state(self) -> State:
        position, quat = self.world.robot.tcp_pose()
        return {"tcp_position_m": position, "tcp_quat_xyzw": quat,
                "gripper_width_m": self.world.robot.gripper_width_m()}

    def rigid_state(self, prefix: str, body: int, size_m: tuple[float, float, float]) -> State:
        position, quat = p.getBasePositionAndOrientation(body, physicsClientId=self.world.client)
        linear, _ = p.getBaseVelocity(body, physicsClientId=self.world.client)
        left, right = pads_in_contact(self.world, body)
        return {f"{prefix}_position_m": np.asarray(position), f"{prefix}_quat_xyzw": np.asarray(quat),
                f"{prefix}_size_m": np.asarray(size_m), f"{prefix}_speed_m_s": float(np.linalg.norm(linear)),
                f"{prefix}_grasped": bool(left and right), f"{prefix}_touched": robot_touches(self.world, body)}

    def pose_state(self, prefix: str, transform: np.ndarray) -> State:
        position, quat = matrix_to_pose(transform)
        return {f"{prefix}_position_m": position, f"{prefix}_quat_xyzw": quat}
