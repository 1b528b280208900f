"""Horizontal pull: clamp a drawer handle and pull it out horizontally (clamping force + friction)."""

from __future__ import annotations

import dataclasses

import numpy as np

from sim_bridge import objects
from sim_bridge.skill_envs import families, rewards
from sim_bridge.skill_envs.base import SkillEnv, uniform


class HorizontalPullEnv(SkillEnv):
    skill_name = "horizontal_pull"
    object_family = "handle"

    def _setup_scene(self, options: dict) -> None:
        r = self.config.randomization
        # The cabinet the CP task uses (config/tasks/CP.yaml geometry: stem, cap, carcass), with this skill's
        # randomization of the runners' friction and, where given, the drawer's mass.
        spec = dataclasses.replace(families.task_config("CP").cabinet.geometry,
                                   slide_friction_n=uniform(self.rng, r["slide_friction_n"]))
        if "drawer_mass_kg" in r:
            spec = dataclasses.replace(spec, drawer_mass_kg=uniform(self.rng, r["drawer_mass_kg"]))
        # Optional cabinet yaw (randomization key cabinet_yaw_rad): CP places its cabinet at up to +-0.12 rad, and
        # a pull trained at yaw 0 pulled across the runners there (1 of 29 CP pulls succeeded against 4 of 10 here).
        yaw_rad = uniform(self.rng, r["cabinet_yaw_rad"]) if "cabinet_yaw_rad" in r else 0.0
        self.cabinet = objects.add_drawer_cabinet(self.world, spec, (uniform(self.rng, r["cabinet_x_m"]),
                                                                    uniform(self.rng, r["cabinet_y_m"])), yaw_rad)
        handle = self.cabinet.handle_pose(self.world)[:3, 3]
        base = self.cabinet.base_pose(self.world)
        front_rad = float(np.arctan2(-base[1, 0], -base[0, 0]))  # the cabinet front faces its -x
        # Learned reach: the TCP starts 10-20 cm from the handle, in front of and above it; with
        # tool_frame_observation its yaw is the cabinet's, as the executor's approach aligns it (align_yaw_to_handle).
        self.place_reach_start(handle, front_rad, yaw_rad if self._tool_frame_observation else 0.0)
        self.goal = {"opening_m": float(options.get("opening_m", uniform(self.rng, r["goal_opening_m"])))}
        self.last_opening_m = self.cabinet.opening_m(self.world)

    @property
    def _tool_frame_observation(self) -> bool:
        return bool(self.config.extra.get("tool_frame_observation", 0))

    def _observe_task(self) -> np.ndarray:
        handle = self.cabinet.handle_pose(self.world)[:3, 3]
        tcp = self.world.robot.tcp_matrix()
        to_handle_m = handle - tcp[:3, 3]
        if self._tool_frame_observation:
            # The actions are TCP-frame steps, so the handle seen from the TCP makes the policy the same at any
            # cabinet yaw (skill key tool_frame_observation).
            to_handle_m = tcp[:3, :3].T @ to_handle_m
        opening_m = self.cabinet.opening_m(self.world)
        return np.concatenate([to_handle_m * 10, [opening_m * 10, (self.goal["opening_m"] - opening_m) * 10]])

    def _evaluate(self) -> tuple[float, bool, bool]:
        weights = self.config.reward
        handle = self.cabinet.handle_pose(self.world)[:3, 3]
        handle_distance_m = float(np.linalg.norm(handle - self.world.robot.tcp_matrix()[:3, 3]))
        error_m = abs(self.goal["opening_m"] - self.cabinet.opening_m(self.world))
        in_contact = self.pads_in_contact()
        progress = (rewards.distance_term(error_m, weights["distance_scale_per_m"])
                    + 0.5 * rewards.distance_term(handle_distance_m, weights["distance_scale_per_m"])
                    + rewards.contact_reward(*in_contact, weights["contact"]))
        # Opening progress (reward key opening_progress_per_cm): paid per cm the drawer opened this step, taken
        # back for every cm it closes (a difference of potentials: opening and shutting again earns nothing).
        # The success bonus sits ~100 steps after the pinch (50 x 0.95^100 = 0.3), and without this term SAC
        # learned to hold the pinched stem without pulling (runs of 40k steps, 0 successes).
        opening_now_m = self.cabinet.opening_m(self.world)
        last_opening_m = getattr(self, "last_opening_m", opening_now_m)   # a bound executor env starts here
        progress += weights.get("opening_progress_per_cm", 0.0) * (opening_now_m - last_opening_m) / 0.01
        self.last_opening_m = opening_now_m
        if "premature_closure" in weights:
            # PC_p, as grasp: closing below the stem's width while the TCP (between the pads) is still away from
            # the stem; a cloned policy closed 4-6 cm above it and landed the closed fingers on the stem.
            progress += rewards.premature_closure_penalty(
                self.world.robot.target_gripper_width_m(), self.cabinet.spec.handle_size_m[1], handle_distance_m,
                weights["near_m"], weights["premature_closure"])
        achieved = error_m < self.config.extra["success_tolerance_m"]
        return progress, achieved, False
