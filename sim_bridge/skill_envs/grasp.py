"""Grasp: move the gripper to the object and grasp and lift it, with gentle normal force."""

from __future__ import annotations

import numpy as np

from sim_bridge import objects
from sim_bridge.skill_envs import rewards
from sim_bridge.skill_envs.base import SkillEnv, uniform
from sim_bridge.transforms import wrap_symmetric


class GraspEnv(SkillEnv):
    skill_name = "grasp"
    # The object looks the same every this many radians about z (a square block: 90 deg), so the relative
    # yaw the policy sees is folded into [-period/2, period/2).
    yaw_symmetry_rad = np.pi / 2

    def _setup_scene(self, options: dict) -> None:
        r = self.config.randomization
        size_m = uniform(self.rng, r["object_size_m"])
        (x_lo, x_hi), (y_lo, y_hi) = r["object_xy_m"]
        self.block = objects.add_block(
            self.world, (size_m, size_m, size_m), uniform(self.rng, r["object_mass_kg"]),
            uniform(self.rng, r["object_friction"]),
            (uniform(self.rng, [x_lo, x_hi]), uniform(self.rng, [y_lo, y_hi]), 0.0),
            yaw_rad=uniform(self.rng, r["object_yaw_rad"]))
        self.block_start = self.block.position(self.world).copy()
        # Learned reach: the TCP starts 10-20 cm from the block (any azimuth, from above the horizontal).
        self.place_reach_start(self.block_start)
        self.goal = {"target_lift_m": float(options.get("target_lift_m", self.config.extra["target_lift_m"]))}

    def _relative_yaw(self) -> float:
        tcp_x = self.world.robot.tcp_matrix()[:3, 0]
        block_x = self.block.pose(self.world)[:3, 0]
        return wrap_symmetric(np.arctan2(block_x[1], block_x[0]) - np.arctan2(tcp_x[1], tcp_x[0]),
                              self.yaw_symmetry_rad)

    def _observe_task(self) -> np.ndarray:
        position = self.block.position(self.world)
        relative = position - self.world.robot.tcp_matrix()[:3, 3]
        velocity = objects.body_velocity(self.world, self.block.body_id)[0]
        return np.concatenate([relative * 10, [self._relative_yaw(), self.block.size_m[1] * 10,
                                               (position[2] - self.block_start[2]) * 10], velocity])

    def grasp_distance_m(self) -> float:
        """D_e: block centre to the fingertip pinch point (not the TCP, 15 mm above the tips: a TCP distance
        pays the policy for pushing the tips past a small block, into the table)."""
        return float(np.linalg.norm(self.block.position(self.world) - self.world.robot.fingertip_pinch_point()))

    def _evaluate(self) -> tuple[float, bool, bool]:
        weights = self.config.reward
        position = self.block.position(self.world)
        distance_m = self.grasp_distance_m()
        lift_m = float(position[2] - self.block_start[2])
        grasped = self.grasped()
        in_contact = self.pads_in_contact()
        progress = (rewards.distance_term(distance_m, weights["distance_scale_per_m"])
                    + rewards.premature_closure_penalty(self.world.robot.target_gripper_width_m(), self.block.size_m[1],
                                                        distance_m, weights["near_m"], weights["premature_closure"])
                    + rewards.height_reward(lift_m, self.goal["target_lift_m"], weights["height"], grasped)
                    + rewards.contact_reward(*in_contact, weights["contact"]))
        achieved = grasped and lift_m >= self.goal["target_lift_m"]
        # Carrying the grasped block sideways is fine; pushing it away without holding it is a failure.
        knocked_away = (not grasped and float(np.linalg.norm(position[:2] - self.block_start[:2])) > 0.08) \
            or position[2] < -0.05
        return progress, achieved, knocked_away
