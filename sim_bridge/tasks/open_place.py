"""OP - Open and Place: open the hinged lid of a box by its handle, then put the object inside."""

from __future__ import annotations

import dataclasses

import numpy as np

from sim_bridge import objects
from sim_bridge.tasks.base import State, Task, box_bottom_z_m, local_point, pads_in_contact, tilt_rad
from sim_bridge.tasks.config import OPConfig, OPSuccess


def lid_open(state: State, success: OPSuccess) -> bool:
    return bool(state["lid_angle_rad"] >= success.lid_open_rad)


def object_lifted(state: State, success: OPSuccess) -> bool:
    bottom = box_bottom_z_m(state["object_position_m"], state["object_quat_xyzw"], state["object_size_m"])
    return bool(state["object_grasped"] and bottom >= success.lift_height_m)


def object_inside_box(state: State, success: OPSuccess) -> bool:
    """Object centre within the box cavity (inside its walls by inside_margin_m, below the rim)."""
    local = local_point(state["box_position_m"], state["box_quat_xyzw"], state["object_position_m"])
    low = np.asarray(state["box_inner_low_m"]) + success.inside_margin_m
    high = np.asarray(state["box_inner_high_m"]) - success.inside_margin_m
    return bool(np.all(local[:2] >= low[:2]) and np.all(local[:2] <= high[:2])
                and state["box_inner_low_m"][2] - 0.005 <= local[2] <= state["box_inner_high_m"][2])


def op_success(state: State, success: OPSuccess) -> bool:
    """Lid open, object inside, released, at rest and not tipped beyond max_tilt_rad."""
    return bool(lid_open(state, success) and object_inside_box(state, success) and not state["object_touched"]
                and state["object_speed_m_s"] <= success.rest_speed_m_s
                and tilt_rad(state["object_quat_xyzw"]) <= success.max_tilt_rad)


class OpenPlaceTask(Task):
    config: OPConfig

    def build(self) -> None:
        cfg = self.config
        lid_mass = self.draw("box.lid_mass_kg", cfg.box.lid_mass_kg)
        hinge_friction = self.draw("box.hinge_friction_nm", cfg.box.hinge_friction_nm)
        bx, by, byaw = self.draw_placement("box", cfg.box.placement)
        spec = dataclasses.replace(cfg.box.geometry, lid_mass_kg=lid_mass, hinge_friction_nm=hinge_friction)
        self.box = objects.add_lid_box(self.world, spec, (bx, by), byaw)
        self.object = self.add_placed_object(cfg.object)
        self.settle()

    def privileged_state(self) -> State:
        state = self.robot_state()
        state.update(self.rigid_state("object", self.object.body_id, self.object.size_m))
        low, high = self.box.inner_bounds_local_m()
        state.update(self.pose_state("box", self.box.base_pose(self.world)))
        state.update(self.pose_state("handle", self.box.handle_pose(self.world)))
        state.update({"box_inner_low_m": low, "box_inner_high_m": high,
                      "lid_angle_rad": self.box.lid_angle_rad(self.world),
                      "handle_grasped": all(pads_in_contact(self.world, self.box.body_id, self.box.handle_link))})
        return state

    def subgoals(self, state: State | None = None) -> dict[str, bool]:
        state = state or self.privileged_state()
        s = self.config.success
        return {"handle_grasped": bool(state["handle_grasped"]), "lid_open": lid_open(state, s),
                "object_grasped": bool(state["object_grasped"]), "object_lifted": object_lifted(state, s),
                "object_inside": object_inside_box(state, s)}

    def success(self, state: State | None = None) -> bool:
        return op_success(state or self.privileged_state(), self.config.success)
