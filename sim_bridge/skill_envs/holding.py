"""Skills that start with an object already held: Move, Rotate, Lateral move.

Their initial state (object in the closed gripper) is set up in reset by closing the compliant fingers
on a randomized block; the skill then has to keep the grasp while doing its own objective.
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from sim_bridge import objects
from sim_bridge.skill_envs import families, rewards
from sim_bridge.skill_envs.base import SkillEnv, uniform
from sim_bridge.transforms import quat_to_matrix, tcp_down_rotation


class HeldObjectSkillEnv(SkillEnv):
    lift_before_start_m = 0.0
    setup_lift_step_m = 0.005      # a gentle set-up lift; a full-speed jerk slides heavy blocks down the pads
    max_setup_offset_m = 0.004     # a block further than this from its hold point has slid in the grip
    # Where the block's centre is held, in the tool frame (x along the pads, z down): zero = the pads' centre
    # (the TCP). Opt-in randomization keys hold_offset_x_m / hold_offset_z_m draw it per episode (_draw_hold).
    hold_offset_tool_m = np.zeros(3)

    def _settle(self) -> None:
        """Let a set-up (or restored) grip come to rest: a few hold steps, then read the pads."""
        for _ in range(3):
            self.world.hold()
        self.read_forces()

    def _holds_cup_with_ball(self) -> bool:
        """A cup start stands: both pads hold it, its ball is in, and nothing tripped the protective stop."""
        return bool(self.grasped() and self.block.ball_in_cup(self.world) and not self.world.protective_stop)

    def _draw_hold(self, size_m: float) -> tuple[float, np.ndarray]:
        """(TCP yaw in rad, the block centre's hold offset in the tool frame in m) of a held-block start.

        Opt-in randomization keys, to match the hold that Grasp hands over in a plan (measured on OS with the
        F_p Grasp, seeds 0-19: TCP yaw -0.45..0.56 rad, the block centre 4-27 mm below the pads' centre and
        -7..5 mm along the pads):
          hold_yaw_rad: [low, high]       TCP yaw about base z (the block is spawned at the same yaw)
          hold_offset_x_m: [low, high]    the block centre along the pads (tool x) from the TCP
          hold_offset_z_m: [low, high]    the block centre below the TCP (tool z points down); at most half the
                                          block's height, so the pads always overlap the block
        Absent keys draw nothing (the episode's random stream is unchanged) and mean 0.
        """
        r = self.config.randomization
        yaw_rad = uniform(self.rng, r["hold_yaw_rad"]) if "hold_yaw_rad" in r else 0.0
        offset_x_m = uniform(self.rng, r["hold_offset_x_m"]) if "hold_offset_x_m" in r else 0.0
        offset_z_m = min(uniform(self.rng, r["hold_offset_z_m"]), size_m / 2) if "hold_offset_z_m" in r else 0.0
        return yaw_rad, np.array([offset_x_m, 0.0, offset_z_m])

    def _spawn_held_block(self, max_draws: int = 3, squeeze_attempts: int = 4) -> None:
        """Randomized block, closed in the gripper (and lifted), seated between the pads.

        The squeeze is at least what the block's weight needs with the grip's measured efficiency (the
        soft gel holds about a third of the Coulomb estimate), so the skill starts from a real grasp. A
        heavy block can still slide down the pads while it is lifted and end up hanging from their edge,
        which is a nearly-dropped start, not a grasp: then the same block is set up again with a firmer
        squeeze, so the mass distribution is not skewed towards light blocks.
        """
        r = self.config.randomization
        gravity = self.world.config.sensors.world.gravity_m_s2
        stiffness = self.world.config.robot.gripper.finger_stiffness_n_m
        for _ in range(max_draws):
            size_m = uniform(self.rng, r["object_size_m"])
            mass_kg, friction = uniform(self.rng, r["object_mass_kg"]), uniform(self.rng, r["object_friction"])
            xy_m = (uniform(self.rng, [0.40, 0.50]), uniform(self.rng, [-0.06, 0.06]))
            squeeze_m = uniform(self.rng, r["initial_squeeze_m"])
            yaw_rad, self.hold_offset_tool_m = self._draw_hold(size_m)
            for attempt in range(squeeze_attempts):
                self.world.remove_task_bodies()
                self.block = objects.add_block(self.world, (size_m, size_m, size_m), mass_kg, friction,
                                               (*xy_m, 0.0), yaw_rad=yaw_rad)
                centre = self.block.position(self.world)
                tcp_m = centre - tcp_down_rotation(yaw_rad) @ self.hold_offset_tool_m
                self.place_tcp(tcp_m, yaw_rad=yaw_rad, width_m=min(size_m + 0.012, 0.085))
                needed_per_pad_n = 3.0 * (1.5 ** attempt) * mass_kg * gravity / (2.0 * friction)
                min_squeeze_m = 2.0 * needed_per_pad_n / stiffness
                self.squeeze_to(max(size_m - max(squeeze_m, min_squeeze_m), 0.0))
                for _ in range(int(round(self.lift_before_start_m / self.setup_lift_step_m))):
                    self.world.step(np.array([0, 0, -self.setup_lift_step_m, 0, 0, 0, 0]))  # tool z down: -az lifts
                self._settle()
                # a set-up squeeze that tripped the protective stop (crush limit) is not a start either
                if (self.grasped() and self.seated_offset_m() <= self.max_setup_offset_m
                        and not self.world.protective_stop):
                    self.no_contact_steps = 0
                    return
        self.no_contact_steps = 0  # rare: the last attempt stands; the episode then starts near failure

    # ---- object families (opt-in: family_weight_<block|cup> keys; sim_bridge/skill_envs/families.py) -----
    supported_families: tuple[str, ...] = ("block", "cup")

    def family_weights(self) -> dict[str, float] | None:
        """Normalized family weights of this skill's config, None in the default block-only mode."""
        weights = families.family_weights(self.config.extra, f"skill_training.yaml: skills.{self.skill_name}")
        families.check_families(weights, self.supported_families, self.skill_name)
        return weights

    def _spawn_held_object(self, options: dict) -> None:
        """Default: a held block (_spawn_held_block). Family mode: a block or the PB cup with its ball, drawn
        by weight (options["object_family"] forces one); the family goes to env.object_family.

        Opt-in ``lift_before_start_m`` (skill key) replaces the skill's set-up lift: a pour-angle rotation
        (1.7-1.8 rad) of an object lifted only 8 cm puts wrist_2_link into the table (measured: 400 N).
        """
        if "lift_before_start_m" in self.config.extra:
            self.lift_before_start_m = float(self.config.extra["lift_before_start_m"])
        weights = self.family_weights()
        if weights is None:
            self._spawn_held_block()
            return
        family = str(options.get("object_family") or families.draw_family(self.rng, weights))
        if family not in weights:
            raise ValueError(f"object_family {family!r} is not one of this env's families {sorted(weights)}")
        self.object_family = family
        if family == "cup":
            if not (self._from_start_bank() and self._restore_bank_start()):
                self._spawn_held_cup()
        else:
            self._spawn_held_block()

    def _restore_bank_start(self) -> bool:
        """A recorded hand-over drawn from the start bank, settled; False (the caller sets up instead) when the
        restored grip no longer holds the cup with its ball."""
        from sim_bridge.skill_envs.handovers import load_bank, restore_cup_handover

        entries = [e for e in load_bank(self.config.extra["start_bank"]) if e.get("family", "cup") == "cup"]
        if not entries:
            raise ValueError(f"start bank {self.config.extra['start_bank']} has no cup hand-overs")
        entry = entries[int(self.rng.integers(len(entries)))]
        self.block = families.CupTarget(restore_cup_handover(self.world, entry))
        self._settle()
        self.no_contact_steps = 0
        return self._holds_cup_with_ball()

    def _with_family(self, task: np.ndarray) -> np.ndarray:
        """Family mode: the family (one-hot) is part of the observation."""
        if self.family_weights() is None:
            return task
        return np.concatenate([task, families.one_hot(self.object_family)])

    max_cup_slide_m = 0.005   # a light set-up grip that let the cup slide further down the pads is set up firmer

    def cup_slid_m(self) -> float:
        """How far the held cup has slid down the pads from its pinch height (m, positive: down)."""
        tcp = self.world.robot.tcp_matrix()
        below_m = float(tcp[:3, 2] @ (self.block.cup.pose(self.world)[:3, 3] - tcp[:3, 3]))  # tool z points down
        return below_m - self.block.grasp_height_m()

    def _spawn_held_cup(self, max_draws: int = 3, squeeze_attempts: int = 4) -> None:
        """The PB cup with its ball, pinched at 0.6 of its height (as the PB reference) and lifted gently.

        Per-finger force: what holds cup + ball (privileged true masses and friction, GENTLE_GRIP_SAFETY) plus
        PB_GRIP_EXTRA_N against turning in the pinch, at most cup_grip_max_n (default 12 N: both pads stay well
        below the 40 N crush limit). Lift: ``cup_lift_before_start_m`` (default: the skill's own lift), so a
        pour-angle rotation keeps the wrist above the table.

        Opt-in randomization keys, for a Rotate that takes the cup over from the F_p Grasp and Move in PB:
          cup_grip_n: [low, high]        the per-finger force instead: the F_p Grasp hands the cup over with 3-5 N
                                         per pad, where a pour-angle turn slipped it in the pinch (22 deg mean at
                                         3.7 N, 3 deg at 5 N and more), so Rotate must learn to tighten first
          cup_xy_m: [[x0, x1], [y0, y1]] where the cup stands (default 0.40-0.50 x -0.06..0.06 m); PB hands over
                                         above the bowl, at y 0.12-0.13 m
          cup_lift_m: [low, high]        the lift instead of the fixed one (PB: the TCP 15-16 cm high)
        With cup_grip_n, a grip that lets the cup slide more than max_cup_slide_m (skill key ``cup_max_slide_m``)
        down the pads while it is lifted is a nearly-dropped start: the same scene is set up again 1.5x firmer (as
        a heavy block). PB's Grasp and Move hand the cup over pinched up to 12 mm above the set-up's pinch height.
        """
        from sim_bridge.tasks.reference import GENTLE_GRIP_SAFETY, PB_GRIP_EXTRA_N, grip_force_n, squeeze_width_m
        from sim_bridge.transforms import wrap_symmetric

        lift_m = float(self.config.extra.get("cup_lift_before_start_m", self.lift_before_start_m))
        max_force_n = float(self.config.extra.get("cup_grip_max_n", 12.0))
        robot_config = self.world.config.robot
        r = self.config.randomization
        light_grips = "cup_grip_n" in r   # opt-in: drawn light grips, set up firmer only where the cup slid
        max_slide_m = float(self.config.extra.get("cup_max_slide_m", self.max_cup_slide_m))
        for _ in range(max_draws):
            xy_m = None
            if light_grips:
                drawn_force_n = uniform(self.rng, r["cup_grip_n"])
            for attempt in range(squeeze_attempts):
                self.world.remove_task_bodies()
                # home and open first: a retry must not drop the new cup (which settles for a few substeps) onto
                # the fingers of the last attempt
                self.world.robot.reset(np.asarray(robot_config.ur5.home_joint_positions_rad),
                                       robot_config.gripper.width_max_m)
                if xy_m is None:   # a firmer attempt sets up the same scene again (same draws)
                    x_range, y_range = r.get("cup_xy_m", [[0.40, 0.50], [-0.06, 0.06]])
                    xy_m = (uniform(self.rng, x_range), uniform(self.rng, y_range))
                    if "cup_lift_m" in r:
                        lift_m = uniform(self.rng, r["cup_lift_m"])
                    scene_state = self.rng.bit_generator.state
                self.rng.bit_generator.state = scene_state
                self.block = families.add_cup_scene(self.world, self.rng, xy_m)
                cup = self.block.cup
                pose = cup.pose(self.world)
                yaw = wrap_symmetric(float(np.arctan2(pose[1, 0], pose[0, 0])), families.YAW_SYMMETRY_RAD["cup"])
                self.place_tcp(pose[:3, 3] + np.array([0.0, 0.0, self.block.grasp_height_m()]), yaw_rad=yaw,
                               width_m=min(self.block.size_m[1] + 0.012, 0.085))
                ball_kg = p.getDynamicsInfo(cup.ball_id, -1, physicsClientId=self.world.client)[0]
                if light_grips:
                    force_n = min(drawn_force_n * 1.5 ** attempt, max_force_n)
                else:
                    force_n = min(grip_force_n(self.world, cup.cup_id, ball_kg, GENTLE_GRIP_SAFETY) + PB_GRIP_EXTRA_N,
                                  max_force_n)
                self.squeeze_to(squeeze_width_m(self.block.size_m[1], self.world, force_n))
                for _ in range(int(round(lift_m / self.setup_lift_step_m))):
                    self.world.step(np.array([0, 0, -self.setup_lift_step_m, 0, 0, 0, 0]))  # tool z down: -az lifts
                self._settle()
                if self._holds_cup_with_ball():
                    if not light_grips or self.cup_slid_m() <= max_slide_m:
                        self.no_contact_steps = 0
                        return
                elif not light_grips:
                    break   # the default set-up draws a new scene, not a firmer grip
        self.no_contact_steps = 0

    def ball_in_cup(self) -> bool:
        """Family mode with a cup: its ball is still inside (always True for a block)."""
        return not isinstance(self.block, families.CupTarget) or self.block.ball_in_cup(self.world)

    def seated_offset_m(self) -> float:
        """Distance of the held block's centre from its hold point (the TCP, the pads' centre, unless the
        hold_offset_* keys moved it)."""
        tcp = self.world.robot.tcp_matrix()
        hold_point = tcp[:3, 3] + tcp[:3, :3] @ self.hold_offset_tool_m
        return float(np.linalg.norm(self.block.position(self.world) - hold_point))

    def _dropped(self) -> bool:
        self.no_contact_steps = 0 if any(self.pads_in_contact()) else self.no_contact_steps + 1
        return self.no_contact_steps >= 3

    def _held_object_offset(self) -> np.ndarray:
        return (self.block.position(self.world) - self.world.robot.tcp_matrix()[:3, 3]) * 10


class MoveEnv(HeldObjectSkillEnv):
    """Move: carry the held object to a target position (normal + shear + torque on the pads)."""

    skill_name = "move"
    lift_before_start_m = 0.03

    def _setup_scene(self, options: dict) -> None:
        self._spawn_held_object(options)
        r = self.config.randomization
        start = self.block.position(self.world)
        offset = np.array([uniform(self.rng, r["goal_offset_xy_m"]), uniform(self.rng, r["goal_offset_xy_m"]),
                           uniform(self.rng, r["goal_offset_z_m"])])
        self.goal = {"target_position_m": np.asarray(options.get("target_position_m", start + offset), float)}

    def _yaw_frame(self) -> np.ndarray | None:
        """Opt-in (skill key ``yaw_frame_observation: 1``): the base frame turned about base z by the TCP's yaw,
        in which the Move observation's vectors are given; None when the key is absent (base frame).

        The translation command acts in the tool frame, so in the base frame the map from goal error to action
        turns with the TCP's yaw: a policy trained at yaw 0 (the held set-up's) steers wrong at the yaw a Grasp
        hands over (OS: -0.45..0.56 rad). In the yaw frame the map is the same at every yaw, and at yaw 0 the
        observation equals the base-frame one.
        """
        if not self.config.extra.get("yaw_frame_observation"):
            return None
        x_axis = self.world.robot.tcp_matrix()[:3, 0]
        yaw_rad = float(np.arctan2(x_axis[1], x_axis[0]))
        c, s = np.cos(yaw_rad), np.sin(yaw_rad)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def robot_observation(self) -> np.ndarray:
        observation = super().robot_observation()
        frame = self._yaw_frame()
        if frame is not None:
            observation[3:6] = frame.T @ observation[3:6]   # the tool x axis in the yaw frame
        return observation

    def _observe_task(self) -> np.ndarray:
        position = self.block.position(self.world)
        velocity = objects.body_velocity(self.world, self.block.body_id)[0]
        vectors = [(self.goal["target_position_m"] - position) * 10, self._held_object_offset(), velocity]
        frame = self._yaw_frame()
        if frame is not None:
            vectors = [frame.T @ v for v in vectors]
        return self._with_family(np.concatenate(vectors))

    def _evaluate(self) -> tuple[float, bool, bool]:
        weights = self.config.reward
        distance_m = float(np.linalg.norm(self.goal["target_position_m"] - self.block.position(self.world)))
        in_contact = self.pads_in_contact()
        progress = (rewards.distance_term(distance_m, weights["distance_scale_per_m"])
                    + rewards.contact_reward(*in_contact, weights["contact"]))
        achieved = distance_m < self.config.extra["success_radius_m"] and self.grasped()
        # a cup is carried with its ball: spilling it is a failure, and no success (always in for a block)
        ball_in = self.ball_in_cup()
        return progress, achieved and ball_in, self._dropped() or not ball_in


class RotateEnv(HeldObjectSkillEnv):
    """Rotate: turn the held object about a tool axis by a goal angle (torque + shear on the pads).

    The axis is the rotation its action_axes name: ``arx`` (tool x, across the pinch: the object tips towards a
    pad) or ``ary`` (tool y, the pinch axis through both pads: the object turns in the pinch, held by the gel's
    torsional friction, as a cup is tilted to pour).
    """

    skill_name = "rotate"
    lift_before_start_m = 0.08

    ROTATION_AXES = {"arx": 0, "ary": 1}   # action axis -> tool-frame column it rotates about

    @property
    def rotation_axis_name(self) -> str:
        """``arx`` or ``ary``: the one rotation among this env's action_axes."""
        axes = self.config.action_axes
        named = [name for name in self.ROTATION_AXES if name in axes]
        if len(named) != 1:
            raise ValueError(f"rotate action_axes {axes}: name exactly one of arx, ary (the rotation axis)")
        return named[0]

    @property
    def rotation_axis_column(self) -> int:
        """0 (tool x) or 1 (tool y): the tool axis this env rotates about."""
        return self.ROTATION_AXES[self.rotation_axis_name]

    setup_rotation_step_rad = 0.03   # the set-up tilt turns at 60% of the per-step rotation bound

    def _setup_scene(self, options: dict) -> None:
        self._spawn_held_object(options)
        r = self.config.randomization
        # drawn even when options give the angle, as before (the episode's random stream is unchanged)
        drawn_rad = (uniform_union(self.rng, r["goal_angle_ranges_rad"], r.get("goal_angle_range_weights"))
                     if "goal_angle_ranges_rad" in r
                     else uniform(self.rng, r["goal_angle_rad"]))
        goal_rad = float(options.get("angle_rad", drawn_rad))
        if "start_tilt_ranges_rad" in r:
            # Opt-in: a share of the starts is tilted by a scripted set-up turn, with the goal of turning back
            # upright (PB tilts the cup by +1.6 rad to pour, then turns it back by -1.6). Trained from upright starts
            # only, the F_p policy loosened its grip at the start of every turn, where an upright object's
            # gravity torque is small, and dropped the tilted cup in 5-9 steps (PB, 17 of 20 episodes).
            tilted = self.rng.uniform() < float(self.config.extra.get("start_tilt_fraction", 0.5))
            drawn_tilt_rad = uniform_union(self.rng, r["start_tilt_ranges_rad"])
            tilt_rad = float(options.get("start_tilt_rad", drawn_tilt_rad if tilted else 0.0))
            if tilt_rad != 0.0:
                self._tilt_held_object(tilt_rad)
                goal_rad = float(options.get("angle_rad", -tilt_rad))
        self.goal = {"angle_rad": goal_rad}
        tcp = self.world.robot.tcp_matrix()
        self.axis_base = tcp[:3, self.rotation_axis_column].copy()
        self.object_rotation_start = self.block.pose(self.world)[:3, :3].copy()
        self.tcp_rotation_start = tcp[:3, :3].copy()
        self.slip_rad = 0.0   # |gripper turn - object turn| since the start (reward key slip_per_rad)

    def _tilt_held_object(self, tilt_rad: float) -> None:
        """Set-up helper: turn the TCP about the rotation axis by tilt_rad, the grip held, then settle."""
        steps = int(np.ceil(abs(tilt_rad) / self.setup_rotation_step_rad))
        command = np.zeros(7)
        command[3 + self.rotation_axis_column] = tilt_rad / steps
        for _ in range(steps):
            self.world.step(command)
        self._settle()
        self.no_contact_steps = 0

    def tcp_tilt_rad(self) -> float:
        """Signed angle of the tool z axis from straight down, about the rotation axis: 0 for a top-down grip,
        whatever the episode's start (the angles above are relative to the start)."""
        tool_z = self.world.robot.tcp_matrix()[:3, 2]
        down = np.array([0.0, 0.0, -1.0])
        return float(np.arctan2(np.cross(down, tool_z) @ self.axis_base, down @ tool_z))

    def _angle_about_axis(self, rotation: np.ndarray, start: np.ndarray) -> float:
        relative = rotation @ start.T
        from scipy.spatial.transform import Rotation

        return float(Rotation.from_matrix(relative).as_rotvec() @ self.axis_base)

    def object_angle_rad(self) -> float:
        return self._angle_about_axis(self.block.pose(self.world)[:3, :3], self.object_rotation_start)

    WRIST_LINKS = ("wrist_1_link", "wrist_2_link", "wrist_3_link")

    def wrist_clearance_m(self) -> float:
        """Height of the lowest point of the wrist links above the table top (z = 0), from forward kinematics and
        the links' collision boxes: what a pour-angle turn uses up (PB: wrist_2_link met the table at 181-310 N)."""
        robot = self.world.robot
        lowest_m = min(p.getAABB(robot.body_id, robot.link_index[name], physicsClientId=self.world.client)[0][2]
                       for name in self.WRIST_LINKS)
        return float(lowest_m)

    def command(self, action: np.ndarray) -> np.ndarray:
        """Opt-in ``max_overturn_rad``: the turn stops (that component only) once the grip is this far past the
        goal angle in the goal's direction; a cup lagging in the pinch then times out instead of the wrist
        meeting the table."""
        full = super().command(action)
        limit_rad = self.config.extra.get("max_overturn_rad")
        if limit_rad is not None and self.goal:
            goal_rad = float(self.goal["angle_rad"])
            column = 3 + self.rotation_axis_column
            past_rad = np.sign(goal_rad) * (self.gripper_angle_rad() - goal_rad)
            if past_rad > float(limit_rad) and np.sign(full[column]) == np.sign(goal_rad):
                full[column] = 0.0
        return full

    def gripper_angle_rad(self) -> float:
        """How far the grip has turned about the rotation axis since the start."""
        return self._angle_about_axis(self.world.robot.tcp_matrix()[:3, :3], self.tcp_rotation_start)

    def _observe_task(self) -> np.ndarray:
        object_angle = self.object_angle_rad()
        angles = [self.goal["angle_rad"] - object_angle, object_angle, self.gripper_angle_rad() - object_angle]
        if self.config.extra.get("tilt_observation"):   # opt-in: how far from upright the grip is now
            angles.append(self.tcp_tilt_rad())
        if self.config.extra.get("wrist_clearance_observation"):   # opt-in: how near the wrist is to the table
            angles.append(self.wrist_clearance_m())
        return self._with_family(np.concatenate([angles, self._held_object_offset()]))

    def _evaluate(self) -> tuple[float, bool, bool]:
        weights = self.config.reward
        error_rad = abs(self.goal["angle_rad"] - self.object_angle_rad())
        in_contact = self.pads_in_contact()
        progress = (rewards.distance_term(error_rad, 2.0) + rewards.contact_reward(*in_contact, weights["contact"]))
        achieved = error_rad < self.config.extra["success_tolerance_rad"] and self.grasped()
        if weights.get("slip_per_rad"):
            # Opt-in: the F_p policy turned the grip to the pour angle with the cup lagging 0.3-0.6 rad at
            # 3-4.5 N a pad (PB: 9 of 25 pours); a cost where the slip grows puts the credit on that step.
            gripper_rad = self.gripper_angle_rad()
            slip_rad = abs(gripper_rad - self.object_angle_rad())
            previous_rad = getattr(self, "slip_rad", slip_rad)   # a bound env (executor) starts at its first step
            progress += rewards.slip_penalty(slip_rad - previous_rad, weights["slip_per_rad"])
            self.slip_rad = slip_rad
        return progress, achieved, self._dropped()


class LateralMoveEnv(HeldObjectSkillEnv):
    """Lateral move: slide the held object along the table in a goal direction (grip + push force)."""

    skill_name = "lateral_move"

    supported_families = ("block",)

    def _setup_scene(self, options: dict) -> None:
        self.family_weights()   # family keys other than block are a clear error here, not ignored
        self._spawn_held_block()
        r = self.config.randomization
        heading_rad = float(options.get("heading_rad", self.rng.uniform(-np.pi, np.pi)))
        distance_m = float(options.get("distance_m", uniform(self.rng, r["goal_distance_m"])))
        direction = np.array([np.cos(heading_rad), np.sin(heading_rad)])
        start = self.block.position(self.world)[:2]
        self.goal = {"target_xy_m": start + direction * distance_m, "direction": direction}

    def _lift_m(self) -> float:
        return max(0.0, self.block.bottom_z_m(self.world))

    def _observe_task(self) -> np.ndarray:
        position = self.block.position(self.world)
        return np.concatenate([(self.goal["target_xy_m"] - position[:2]) * 10, [self._lift_m() * 100],
                               self._held_object_offset()])

    def _evaluate(self) -> tuple[float, bool, bool]:
        weights = self.config.reward
        distance_m = float(np.linalg.norm(self.goal["target_xy_m"] - self.block.position(self.world)[:2]))
        lift_m = self._lift_m()
        max_lift_m = self.config.extra["max_lift_m"]
        in_contact = self.pads_in_contact()
        progress = (rewards.distance_term(distance_m, weights["distance_scale_per_m"])
                    + rewards.contact_reward(*in_contact, weights["contact"])
                    - 0.5 * max(0.0, lift_m - max_lift_m) / max_lift_m)
        achieved = distance_m < self.config.extra["success_radius_m"] and lift_m <= max_lift_m and self.grasped()
        return progress, achieved, self._dropped()


def uniform_union(rng: np.random.Generator, ranges: list[list[float]], weights: list[float] | None = None) -> float:
    """Uniform over a union of [low, high] ranges (by length): Rotate's both-sign goal angles, e.g.
    goal_angle_ranges_rad: [[-1.8, -0.6], [0.6, 1.8]] (opt-in; without it goal_angle_rad is used).

    ``weights`` (one per range, > 0) multiply each range's length-share, so a range the tasks need most (PB's
    pour, -1.8 rad from upright) is drawn more often than its length alone would give."""
    lengths = np.array([high - low for low, high in ranges], dtype=float)
    if weights is not None:
        if len(weights) != len(ranges) or any(not np.isfinite(w) or w <= 0 for w in weights):
            raise ValueError(f"range weights {weights}: expected {len(ranges)} positive numbers, one per range "
                             f"of {ranges}")
        lengths = lengths * np.asarray(weights, dtype=float)
    if lengths.sum() <= 0:
        return float(ranges[int(rng.integers(len(ranges)))][0])
    index = int(rng.choice(len(ranges), p=lengths / lengths.sum()))
    return uniform(rng, ranges[index])


def object_tilt_rad(rotation_quat_xyzw: np.ndarray) -> float:
    """Angle between the object's z axis and the vertical."""
    return float(np.arccos(np.clip(quat_to_matrix(rotation_quat_xyzw)[2, 2], -1.0, 1.0)))
