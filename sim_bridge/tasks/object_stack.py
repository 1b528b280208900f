"""OS - Object Stack: grasp a random block and stack it onto the platform."""

from __future__ import annotations

import numpy as np

from sim_bridge import objects
from sim_bridge.tasks.base import State, Task, box_bottom_z_m, local_point, tilt_rad
from sim_bridge.tasks.config import OSConfig, OSSuccess


def block_lifted(state: State, success: OSSuccess) -> bool:
    """Held in the gripper with its bottom lift_height_m above the table."""
    bottom = box_bottom_z_m(state["block_position_m"], state["block_quat_xyzw"], state["block_size_m"])
    return bool(state["block_grasped"] and bottom >= success.lift_height_m)


def block_above_platform(state: State, success: OSSuccess) -> bool:
    """Block centre over the platform's top face (inside its edge by inside_margin_m)."""
    local = local_point(state["platform_position_m"], state["platform_quat_xyzw"], state["block_position_m"])
    half = np.asarray(state["platform_size_m"])[:2] / 2 - success.inside_margin_m
    return bool(np.all(np.abs(local[:2]) <= half))


def block_on_platform(state: State, success: OSSuccess) -> bool:
    """Resting on the platform's top face: over it, bottom at the top face's height, upright."""
    bottom = box_bottom_z_m(state["block_position_m"], state["block_quat_xyzw"], state["block_size_m"])
    top = state["platform_position_m"][2] + state["platform_size_m"][2] / 2
    return bool(block_above_platform(state, success) and abs(bottom - top) <= success.z_tolerance_m
                and tilt_rad(state["block_quat_xyzw"]) <= success.max_tilt_rad)


def os_success(state: State, success: OSSuccess) -> bool:
    """Stacked, released (robot no longer touches it) and at rest."""
    return bool(block_on_platform(state, success) and not state["block_touched"]
                and state["block_speed_m_s"] <= success.rest_speed_m_s)


class ObjectStackTask(Task):
    config: OSConfig

    def build(self) -> None:
        cfg = self.config
        scale = self.draw("block.size_scale", cfg.block.size_scale)
        size = tuple(float(s * scale) for s in cfg.block.size_m)
        mass = self.draw("block.mass_kg", cfg.block.mass_kg)
        friction = self.draw("block.friction", cfg.block.friction)
        x, y, yaw = self.draw_placement("block", cfg.block.placement)
        px, py, pyaw = self.draw_placement("platform", cfg.platform.placement)
        platform_friction = self.draw("platform.friction", cfg.platform.friction)
        self.block = objects.add_block(self.world, size, mass, friction, (x, y), yaw, tuple(cfg.block.rgba))
        self.platform = objects.add_platform(self.world, tuple(cfg.platform.size_m), platform_friction, (px, py),
                                             pyaw)
        self.settle()

    def privileged_state(self) -> State:
        state = self.robot_state()
        state.update(self.rigid_state("block", self.block.body_id, self.block.size_m))
        platform = self.rigid_state("platform", self.platform.body_id, self.platform.size_m)
        state.update({k: v for k, v in platform.items() if k in ("platform_position_m", "platform_quat_xyzw",
                                                                 "platform_size_m")})
        return state

    def subgoals(self, state: State | None = None) -> dict[str, bool]:
        state = state or self.privileged_state()
        s = self.config.success
        return {"block_grasped": bool(state["block_grasped"]), "block_lifted": block_lifted(state, s),
                "block_above_platform": block_above_platform(state, s),
                "block_on_platform": block_on_platform(state, s)}

    def success(self, state: State | None = None) -> bool:
        return os_success(state or self.privileged_state(), self.config.success)
