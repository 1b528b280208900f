"""Grasp: move the gripper to the object and grasp and lift it, with gentle normal force."""

from __future__ import annotations

import numpy as np

from sim_bridge import objects
from sim_bridge.skill_envs import families, rewards
from sim_bridge.skill_envs.base import SkillEnv, start_offset, uniform
from sim_bridge.tasks.reference import object_grasp_z_m
from sim_bridge.transforms import wrap_symmetric


class GraspEnv(SkillEnv):
    skill_name = "grasp"
    # The object looks the same every this many radians about z (a square block: 90 deg), so the relative
    # yaw the policy sees is folded into [-period/2, period/2).
    yaw_symmetry_rad = np.pi / 2

    def _add_random_block(self) -> objects.RigidObject:
        """A cube of randomized size, mass, friction, position and yaw on the table."""
        r = self.config.randomization
        size_m = uniform(self.rng, r["object_size_m"])
        (x_lo, x_hi), (y_lo, y_hi) = r["object_xy_m"]
        return objects.add_block(
            self.world, (size_m, size_m, size_m), uniform(self.rng, r["object_mass_kg"]),
            uniform(self.rng, r["object_friction"]),
            (uniform(self.rng, [x_lo, x_hi]), uniform(self.rng, [y_lo, y_hi]), 0.0),
            yaw_rad=uniform(self.rng, r["object_yaw_rad"]))

    def _setup_scene(self, options: dict) -> None:
        if self.family_weights() is not None:
            self._setup_family_scene(options)
            return
        self.block = self._add_random_block()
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
        task = np.concatenate([relative * 10, [self._relative_yaw(), self.block.size_m[1] * 10,
                                               (position[2] - self.block_start[2]) * 10], velocity])
        if self.family_weights() is not None:   # family mode: the family is part of the goal (one-hot)
            task = np.concatenate([task, families.one_hot(self.object_family)])
        return task

    def grasp_point(self) -> np.ndarray:
        """Where the fingertip pinch point belongs in a secure grasp: under the block centre by the TCP-to-tips
        offset, so that the pads (centred on the TCP) are centred on the block, the tips kept >= 4 mm above the
        table (sim_bridge.tasks.reference.object_grasp_z_m, the pose the task references and the solver use).

        With the block centre itself as the target the pads held only the top ~1.7 cm of a 4.5 cm block: the
        grasp lifted it, but Move then dropped it in 6 of 20 OS episodes (`vtdp vask run --task OS`)."""
        robot = self.world.robot
        centre = self.block.position(self.world)
        tips_below_tcp_m = float(robot.tcp_matrix()[2, 3] - robot.fingertip_pinch_point()[2])
        if self.object_family == "cup":
            # the pads at the cup's pinch height (0.6 of it: the PB reference, the solver's demos, Rotate's set-up).
            # The cup's centre as the tips' target put the pads 7 mm higher than the demos: the first cup expert
            # learned that grip, and its hand-overs tilted the cup in the pinch (PB: Rotate timed out in 20 of 20)
            bottom = self.block.cup.position(self.world)
            return np.array([centre[0], centre[1], bottom[2] + self.block.grasp_height_m() - tips_below_tcp_m])
        if self.object_family != "block":   # knob, handle: their own pinch geometry (families.py)
            return centre
        return np.array([centre[0], centre[1], object_grasp_z_m(centre, self.block.size_m[2]) - tips_below_tcp_m])

    def held_offset_m(self) -> float:
        """How far the block's centre hangs below the pads' centre (the TCP) along the tool z axis (m).

        Opt-in skill key ``max_held_offset_m``: success also needs the block seated within it. A light F_p grip
        lets the block slide down the pads while it is lifted: in OS (`vtdp vask run --task OS`, seeds 0-19) the
        committed Grasp handed blocks over 3.5-26 mm below the TCP (median 15.6), and Move, trained on blocks held
        at the pads' centre (0.98), kept 0.68 of them with holds drawn 0-28 mm below."""
        tcp = self.world.robot.tcp_matrix()
        return float(tcp[:3, 2] @ (self.block.position(self.world) - tcp[:3, 3]))

    def grasp_distance_m(self) -> float:
        """D_e: the fingertip pinch point (not the TCP, 15 mm above the tips: a TCP distance pays the policy for
        pushing the tips past a small block, into the table) to the grasp point."""
        return float(np.linalg.norm(self.grasp_point() - self.world.robot.fingertip_pinch_point()))

    def _evaluate(self) -> tuple[float, bool, bool]:
        family = self.object_family if self.family_weights() is not None else None
        if family in families.FIXED_FAMILIES:
            return self._evaluate_fixed()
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
        if family in (None, "block") and "max_held_offset_m" in self.config.extra:
            achieved = achieved and self.held_offset_m() <= float(self.config.extra["max_held_offset_m"])
        # Carrying the grasped block sideways is fine; pushing it away without holding it is a failure.
        knocked_away = (not grasped and float(np.linalg.norm(position[:2] - self.block_start[:2])) > 0.08) \
            or position[2] < -0.05
        if family == "cup":
            # the cup is lifted with its ball: a grasp that spills it or tips the cup over has failed
            ball_in = self.block.ball_in_cup(self.world)
            achieved = achieved and ball_in
            knocked_away = knocked_away or not ball_in or (not grasped and self.block.cup.tilt_rad(self.world) > 0.5)
        return progress, achieved, knocked_away

    # ---- object families (opt-in: family_weight_<family> keys; sim_bridge/skill_envs/families.py) ---------
    def family_weights(self) -> dict[str, float] | None:
        """Normalized family weights of this skill's config, None in the default block-only mode."""
        return families.family_weights(self.config.extra, f"skill_training.yaml: skills.{self.skill_name}")

    def _setup_family_scene(self, options: dict) -> None:
        """One family per episode, drawn by weight (options["object_family"] forces one); its task scene.

        The family is in env.object_family (evaluation reports success per family) and, one-hot, in the
        observation. The reach starts 10-20 cm from the object as for blocks; the drawer handle's start is
        drawn in front of the cabinet (azimuth about its front normal, as Horizontal pull), never above it.
        """
        weights = self.family_weights()
        family = str(options.get("object_family") or families.draw_family(self.rng, weights))
        if family not in weights:
            raise ValueError(f"object_family {family!r} is not one of this env's families {sorted(weights)}")
        self.object_family = family
        self.yaw_symmetry_rad = families.YAW_SYMMETRY_RAD[family]
        heading_rad, azimuth = 0.0, None
        if family == "block":
            self.block = self._add_random_block()
        elif family == "knob":
            self.block = families.add_knob_scene(self.world, self.rng)
        elif family == "handle":
            self.block = families.add_handle_scene(self.world, self.rng)
            base = self.block.cabinet.base_pose(self.world)
            heading_rad = float(np.arctan2(-base[1, 0], -base[0, 0]))  # the cabinet front faces its -x
            azimuth = [-0.8, 0.8]
        else:
            self.block = families.add_cup_scene(self.world, self.rng)
        self.block_start = self.block.position(self.world).copy()
        self.articulation_start = (self.block.articulation(self.world) if family in families.FIXED_FAMILIES
                                   else 0.0)
        self._place_family_reach_start(heading_rad, azimuth)
        lift_m = 0.0 if family in families.FIXED_FAMILIES else self.config.extra["target_lift_m"]
        self.goal = {"target_lift_m": float(options.get("target_lift_m", lift_m))}

    def _place_family_reach_start(self, heading_rad: float, azimuth_rad: list[float] | None) -> None:
        """As place_reach_start, with an optional azimuth range of the family's own (the drawer's front)."""
        r = dict(self.config.randomization)
        if azimuth_rad is not None:
            r["start_azimuth_rad"] = azimuth_rad
        clearance_m = float(self.config.extra.get("start_clearance_m", 0.02))
        for _ in range(30):
            self.place_tcp(self.block_start + start_offset(self.rng, r, heading_rad))
            if not self.hand_near_other_body(clearance_m):
                return
        raise RuntimeError(f"no {self.object_family} start pose {r['start_distance_m']} m from {self.block_start} "
                           f"keeps {clearance_m} m clear")

    def fixed_push_n(self) -> float:
        """How hard the robot pushes a knob down (onto its closed lid) or a stem into its cabinet (N, >= 0)."""
        force = families.robot_force_on_body_n(self.world, self.block.body_id)
        direction = (np.array([0.0, 0.0, -1.0]) if self.object_family == "knob"
                     else self.block.pose(self.world)[:3, 0])   # the stem's +x points into the cabinet
        return max(0.0, float(force @ direction))

    def _evaluate_fixed(self) -> tuple[float, bool, bool]:
        """Grasp of a knob or a drawer handle: nothing to lift, so success is a gentle, still pinch.

        Achieved (for hold_steps steps) when both pads press the object with a normal force between
        ``fixed_pinch_min_n`` (default 2 N: enough to lift the lid or pull the drawer) and ``fixed_pinch_max_n``
        (default 12 N), the whole robot pushes the object's body by at most
        ``fixed_push_limit_n`` (default 2 N) in the direction it must not be pushed (the knob: down onto the
        closed lid; the stem: into the cabinet, shutting the drawer), and the lid / drawer has not moved
        (<= 0.05 rad / 5 mm). Moving it by 6x that is a failure. H_r's weight pays for that gentle pinch, as it
        pays for the lift of a free object. (The push is the component of the net contact force, normal +
        friction, of every robot link on the body: a centred pinch cancels, a fingertip on the lid does not.)
        """
        weights = self.config.reward
        extra = self.config.extra
        distance_m = self.grasp_distance_m()
        grasped = self.grasped()
        in_contact = self.pads_in_contact()
        tolerance = 0.05 if self.object_family == "knob" else 0.005
        moved = abs(self.block.articulation(self.world) - self.articulation_start)
        push_n = self.fixed_push_n()
        pads_n = self.pad_normal_forces()
        gentle = (grasped and min(pads_n) >= float(extra.get("fixed_pinch_min_n", 2.0))
                  and max(pads_n) <= float(extra.get("fixed_pinch_max_n", 12.0))
                  and push_n <= float(extra.get("fixed_push_limit_n", 2.0)) and moved <= tolerance)
        progress = (rewards.distance_term(distance_m, weights["distance_scale_per_m"])
                    + rewards.premature_closure_penalty(self.world.robot.target_gripper_width_m(), self.block.size_m[1],
                                                        distance_m, weights["near_m"], weights["premature_closure"])
                    + weights["height"] * float(gentle)
                    + rewards.contact_reward(*in_contact, weights["contact"]))
        return progress, gentle, moved > 6 * tolerance
