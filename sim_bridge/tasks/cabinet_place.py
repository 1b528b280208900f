"""CP - Cabinet and Place: pull the drawer open by its handle, then put the object inside the drawer."""

from __future__ import annotations

import dataclasses

import numpy as np

from sim_bridge import objects
from sim_bridge.tasks.base import State, Task, box_bottom_z_m, local_point, pads_in_contact, tilt_rad
from sim_bridge.tasks.config import CPConfig, CPSuccess


def drawer_open(state: State, success: CPSuccess) -> bool:
    """Drawer pulled out by at least drawer_open_m."""
    return bool(state["drawer_opening_m"] >= success.drawer_open_m)


def object_lifted(state: State, success: CPSuccess) -> bool:
    bottom = box_bottom_z_m(state["object_position_m"], state["object_quat_xyzw"], state["object_size_m"])
    return bool(state["object_grasped"] and bottom >= success.lift_height_m)


def object_inside_drawer(state: State, success: CPSuccess) -> bool:
    """Object centre within the drawer's cavity (in the moving drawer frame), below its rim."""
    local = local_point(state["drawer_position_m"], state["drawer_quat_xyzw"], state["object_position_m"])
    low = np.asarray(state["drawer_inner_low_m"]) + success.inside_margin_m
    high = np.asarray(state["drawer_inner_high_m"]) - success.inside_margin_m
    return bool(np.all(local[:2] >= low[:2]) and np.all(local[:2] <= high[:2])
                and state["drawer_inner_low_m"][2] - 0.005 <= local[2] <= state["drawer_inner_high_m"][2])


def cp_success(state: State, success: CPSuccess) -> bool:
    """Object inside the drawer, released, at rest, not tipped beyond max_tilt_rad."""
    return bool(object_inside_drawer(state, success) and not state["object_touched"]
                and state["object_speed_m_s"] <= success.rest_speed_m_s
                and tilt_rad(state["object_quat_xyzw"]) <= success.max_tilt_rad)


class CabinetPlaceTask(Task):
    config: CPConfig

    def build(self) -> None:
        cfg = self.config
        slide_friction = self.draw("cabinet.slide_friction_n", cfg.cabinet.slide_friction_n)
        drawer_mass = self.draw("cabinet.drawer_mass_kg", cfg.cabinet.drawer_mass_kg)
        cx, cy, cyaw = self.draw_placement("cabinet", cfg.cabinet.placement)
        spec = dataclasses.replace(cfg.cabinet.geometry, slide_friction_n=slide_friction, drawer_mass_kg=drawer_mass)
        self.cabinet = objects.add_drawer_cabinet(self.world, spec, (cx, cy), cyaw)
        self.object = self.add_placed_object(cfg.object)
        self.settle()

    def privileged_state(self) -> State:
        state = self.robot_state()
        state.update(self.rigid_state("object", self.object.body_id, self.object.size_m))
        low, high = self.cabinet.drawer_inner_bounds_local_m()
        state.update(self.pose_state("cabinet", self.cabinet.base_pose(self.world)))
        state.update(self.pose_state("drawer", self.cabinet.drawer_pose(self.world)))
        state.update(self.pose_state("handle", self.cabinet.handle_pose(self.world)))
        state.update({"drawer_inner_low_m": low, "drawer_inner_high_m": high,
                      "drawer_opening_m": self.cabinet.opening_m(self.world),
                      "handle_grasped": all(pads_in_contact(self.world, self.cabinet.body_id,
                                                            self.cabinet.handle_link))})
        return state

    def subgoals(self, state: State | None = None) -> dict[str, bool]:
        state = state or self.privileged_state()
        s = self.config.success
        return {"handle_grasped": bool(state["handle_grasped"]), "drawer_open": drawer_open(state, s),
                "object_grasped": bool(state["object_grasped"]), "object_lifted": object_lifted(state, s),
                "object_inside": object_inside_drawer(state, s)}

    def success(self, state: State | None = None) -> bool:
        return cp_success(state or self.privileged_state(), self.config.success)
