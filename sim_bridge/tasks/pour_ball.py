"""PB - Pour Ball: grasp a cup holding a small ball, move it above the bowl, tilt it to pour the ball in."""

from __future__ import annotations

import dataclasses

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from sim_bridge import objects
from sim_bridge.tasks.base import State, Task, local_point, pads_in_contact, robot_touches
from sim_bridge.tasks.config import PBConfig, PBSuccess


def _cup_bottom_z_m(state: State) -> float:
    """Lowest point of the cup's bottom disc (the cup is a cylinder along its z axis)."""
    axis = Rotation.from_quat(state["cup_quat_xyzw"]).as_matrix()[:, 2]
    radial = state["cup_outer_radius_m"] * np.sqrt(max(0.0, 1.0 - axis[2] ** 2))
    return float(state["cup_position_m"][2] - radial)


def cup_lifted(state: State, success: PBSuccess) -> bool:
    return bool(state["cup_grasped"] and _cup_bottom_z_m(state) >= success.lift_height_m)


def cup_above_bowl(state: State, success: PBSuccess) -> bool:
    """Cup bottom above the bowl rim (by above_bowl_clearance_m), cup origin near the bowl axis."""
    horizontal = np.hypot(*(np.asarray(state["cup_position_m"])[:2] - np.asarray(state["bowl_position_m"])[:2]))
    return bool(_cup_bottom_z_m(state) >= state["bowl_rim_z_m"] + success.above_bowl_clearance_m
                and horizontal <= success.above_bowl_radius_m)


def ball_in_cup(state: State) -> bool:
    local = local_point(state["cup_position_m"], state["cup_quat_xyzw"], state["ball_position_m"])
    return bool(np.hypot(local[0], local[1]) < state["cup_inner_radius_m"] + 1e-3
                and -1e-3 < local[2] < state["cup_height_m"])


def ball_in_bowl(state: State, success: PBSuccess) -> bool:
    """Ball inside the bowl (within its inner radius, below its rim), out of the cup, nearly still."""
    local = local_point(state["bowl_position_m"], state["bowl_quat_xyzw"], state["ball_position_m"])
    return bool(np.hypot(local[0], local[1]) < state["bowl_inner_radius_m"]
                and 0.0 < local[2] < state["bowl_height_m"] and not ball_in_cup(state)
                and state["ball_speed_m_s"] <= success.ball_rest_speed_m_s)


def pb_success(state: State, success: PBSuccess) -> bool:
    """Ball poured into the bowl and the cup not dropped into the bowl with it."""
    return bool(ball_in_bowl(state, success) and not state["cup_touches_bowl"])


class PourBallTask(Task):
    config: PBConfig

    def build(self) -> None:
        cfg = self.config
        cup_mass = self.draw("cup.mass_kg", cfg.cup.mass_kg)
        cup_friction = self.draw("cup.friction", cfg.cup.friction)
        ball_mass = self.draw("cup.ball_mass_kg", cfg.cup.ball_mass_kg)
        cx, cy, cyaw = self.draw_placement("cup", cfg.cup.placement)
        bx, by, _ = self.draw_placement("bowl", cfg.bowl.placement)  # a round bowl: yaw is irrelevant
        spec = dataclasses.replace(cfg.cup.geometry, mass_kg=cup_mass, friction=cup_friction, ball_mass_kg=ball_mass)
        self.cup = objects.add_cup_with_ball(self.world, spec, (cx, cy), cyaw)
        self.bowl = objects.add_bowl(self.world, cfg.bowl.geometry, (bx, by))
        self.settle()

    def privileged_state(self) -> State:
        state = self.robot_state()
        state.update(self.pose_state("cup", self.cup.pose(self.world)))
        state.update(self.pose_state("bowl", self.bowl.pose(self.world)))
        linear, _ = p.getBaseVelocity(self.cup.ball_id, physicsClientId=self.world.client)
        spec, bowl = self.cup.spec, self.bowl.spec
        state.update({
            "ball_position_m": self.cup.ball_position(self.world), "ball_speed_m_s": float(np.linalg.norm(linear)),
            "ball_radius_m": spec.ball_radius_m, "cup_inner_radius_m": spec.inner_radius_m,
            "cup_outer_radius_m": spec.inner_radius_m + spec.wall_m, "cup_height_m": spec.height_m,
            "cup_grasped": all(pads_in_contact(self.world, self.cup.cup_id)),
            "cup_touched": robot_touches(self.world, self.cup.cup_id),
            "cup_touches_bowl": len(p.getContactPoints(self.cup.cup_id, self.bowl.body_id,
                                                       physicsClientId=self.world.client)) > 0,
            "bowl_inner_radius_m": bowl.inner_radius_m, "bowl_height_m": bowl.height_m,
            "bowl_rim_z_m": self.bowl.rim_z_m(self.world)})
        return state

    def subgoals(self, state: State | None = None) -> dict[str, bool]:
        state = state or self.privileged_state()
        s = self.config.success
        return {"cup_grasped": bool(state["cup_grasped"]), "cup_lifted": cup_lifted(state, s),
                "cup_above_bowl": cup_above_bowl(state, s), "ball_in_cup": ball_in_cup(state),
                "ball_in_bowl": ball_in_bowl(state, s)}

    def success(self, state: State | None = None) -> bool:
        return pb_success(state or self.privileged_state(), self.config.success)
