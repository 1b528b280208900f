"""Open lid: with the lid's knob pinched, swing the hinged lid open along its arc to a goal angle.

The OP task's box (config/tasks/OP.yaml: geometry, lid mass, hinge friction, placement) with the lid closed;
the episode starts with the knob pinched between the pads (the state a Grasp on the knob ends in). The
goal is a lid angle (goal_angle_rad, e.g. 1.2-1.5 rad: OP counts the lid open from 1.2 rad). The pivot
is part of the goal: the observation holds the hinge point and axis relative to the TCP, as a Lateral
move with a pivot goal would, so one policy serves any box pose.

Action axes (config/skill_training.yaml): tool x and z (the arc lies in the tool x-z plane: the hinge
axis is parallel to the pinch axis, tool y), rotation about tool y (the wrist turns with the lid, so
the pinch is not twisted) and the gripper. Rewards as the other skills: -tanh of the angle error, C_r,
F_p on the whole-hand force (base class), success bonus; losing the knob ends the episode as a failure.
"""

from __future__ import annotations

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from sim_bridge.skill_envs import families, rewards
from sim_bridge.skill_envs.base import SkillEnv, uniform
from sim_bridge.transforms import invert


class LidOpenEnv(SkillEnv):
    skill_name = "open_lid"
    object_family = "knob"
    max_setup_draws = 3

    def _setup_scene(self, options: dict) -> None:
        from sim_bridge.tasks.reference import down_pose, squeeze_width_m

        r = self.config.randomization
        if self._from_start_bank() and self._restore_bank_start():
            self.bind_lid(self.box, float(options.get("lid_angle_rad", uniform(self.rng, r["goal_angle_rad"]))))
            return
        for _ in range(self.max_setup_draws):
            self.world.remove_task_bodies()
            self.block = families.add_knob_scene(self.world, self.rng)
            self.box = self.block.box
            yaw = families.grasp_yaw_rad(self.block, self.world)
            knob = self.block.position(self.world)
            grasp = down_pose(knob + np.array([0.0, 0.0, 0.004]), yaw)
            if "start_knob_in_tool_m" in r:
                # Where the knob sits between the pads at the start (tool frame, m): a Grasp on the knob in OP
                # hands over an off-centre pinch (knob 5.6-9.6 mm along tool x, 1-1.5 mm along y, 6-9 mm below
                # the TCP; README "Open lid from OP hand-overs"), which the centred set-up (0, 0, 4 mm) never
                # showed: `open_lid` then lost the knob in 8 of 20 OP episodes.
                knob_in_tool = np.array([uniform(self.rng, axis) for axis in r["start_knob_in_tool_m"]])
                grasp[:3, 3] = knob - grasp[:3, :3] @ knob_in_tool
            self.place_tcp(grasp[:3, 3], yaw_rad=yaw)
            grip_n = uniform(self.rng, r["initial_grip_n"])
            self.squeeze_to(squeeze_width_m(self.block.size_m[1], self.world, grip_n))
            self.read_forces()
            if self.grasped() and not self.world.protective_stop:
                break
        self.bind_lid(self.box, float(options.get("lid_angle_rad", uniform(self.rng, r["goal_angle_rad"]))))

    def _restore_bank_start(self) -> bool:
        """A recorded hand-over from the bank, settled; False (the caller sets up instead) when the restored pinch
        no longer holds the knob or a stop tripped."""
        from sim_bridge.skill_envs.handovers import load_bank, restore_knob_handover

        entries = [e for e in load_bank(self.config.extra["start_bank"]) if e.get("family") == "knob"]
        if not entries:
            raise ValueError(f"start bank {self.config.extra['start_bank']} has no knob hand-overs")
        entry = entries[int(self.rng.integers(len(entries)))]
        self.box = restore_knob_handover(self.world, entry)
        self.block = families.KnobTarget(self.box)
        for _ in range(3):
            self.world.hold()
        self.read_forces()
        return bool(self.grasped() and not self.world.protective_stop)

    def bind_lid(self, box, goal_rad: float) -> None:
        """Bind to a lidded box in the world whose knob the pads hold (also a chained or executor start: a
        Grasp on the knob ends in this state). The hinge pose is taken now, with the lid where it is."""
        if not 0.0 <= goal_rad <= box.spec.lid_max_rad:
            raise ValueError(f"lid_angle_rad {goal_rad} outside the hinge's range [0, {box.spec.lid_max_rad}]")
        self.box = box
        self.block = families.KnobTarget(box)
        self.no_contact_steps = 0
        # The lid frame at angle 0: the arc is about this frame's joint axis (what the OP reference follows).
        hinge = box.hinge_pose(self.world)
        joint_axis = np.asarray(p.getJointInfo(box.body_id, box.lid_joint, physicsClientId=self.world.client)[13],
                                dtype=float)
        self.hinge_axis_local = joint_axis / np.linalg.norm(joint_axis)
        opened = np.eye(4)
        opened[:3, :3] = Rotation.from_rotvec(self.hinge_axis_local * box.lid_angle_rad(self.world)).as_matrix()
        self.hinge_start = hinge @ invert(opened)
        self.hinge_axis = self.hinge_start[:3, :3] @ self.hinge_axis_local   # base frame
        self.goal = {"lid_angle_rad": float(goal_rad)}
        self.last_lid_angle_rad = box.lid_angle_rad(self.world)

    def lid_angle_rad(self) -> float:
        return self.box.lid_angle_rad(self.world)

    def _observe_task(self) -> np.ndarray:
        tcp = self.world.robot.tcp_matrix()
        angle = self.lid_angle_rad()
        knob = self.block.position(self.world)
        return np.concatenate([[angle, self.goal["lid_angle_rad"] - angle],
                               (self.hinge_start[:3, 3] - tcp[:3, 3]) * 10, self.hinge_axis,
                               (knob - tcp[:3, 3]) * 10,
                               # the knob in the tool frame: how the pinch sits (slip along the pads shows here)
                               (invert(tcp) @ np.append(knob, 1.0))[:3] * 10])

    def _dropped(self) -> bool:
        self.no_contact_steps = 0 if any(self.pads_in_contact()) else self.no_contact_steps + 1
        return self.no_contact_steps >= 3

    def _evaluate(self) -> tuple[float, bool, bool]:
        weights = self.config.reward
        error_rad = abs(self.goal["lid_angle_rad"] - self.lid_angle_rad())
        in_contact = self.pads_in_contact()
        progress = (rewards.distance_term(error_rad, weights.get("angle_scale_per_rad", 2.0))
                    + rewards.contact_reward(*in_contact, weights["contact"]))
        # Angle progress (reward key angle_progress_per_rad): paid per rad the lid moved toward the goal this
        # step, taken back per rad it moved away (a difference of potentials: swinging there and back earns
        # nothing). The bonus sits ~100 steps after the start (50 x 0.95^100 = 0.3), and opening costs more F_p
        # than holding still (solver: about 1.2 vs 0.6 per step), so without it holding still, or letting go,
        # was worth more than opening at gamma 0.95 (solver episodes: discounted return -39 vs -27 holding).
        angle_rad = self.lid_angle_rad()
        last_error_rad = abs(self.goal["lid_angle_rad"] - getattr(self, "last_lid_angle_rad", angle_rad))
        progress += weights.get("angle_progress_per_rad", 0.0) * (last_error_rad - error_rad)
        self.last_lid_angle_rad = angle_rad
        achieved = error_rad < self.config.extra["success_tolerance_rad"] and self.grasped()
        return progress, achieved, self._dropped()
