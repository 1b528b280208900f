"""The UR5 + tactile gripper in a PyBullet world: 7-D relative TCP command -> IK -> joint targets."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from sim_bridge.assets import build_robot_urdf
from sim_bridge.config import GelSightConfig, RobotConfig
from sim_bridge.kinematics import DHParameters, forward_kinematics, solve_ik, translation_matrix
from sim_bridge.transforms import matrix_to_pose, rotvec_to_matrix

ACTION_NAMES = ("ax", "ay", "az", "arx", "ary", "arz", "ac")
ROBOT_COLLISION_GROUP = 0b10   # robot links; tactile rays skip this group
OBJECT_COLLISION_GROUP = 0b01  # everything else


@dataclass
class CommandResult:
    """What the robot actually executed for one 7-D command, after clipping to the configured bounds."""

    executed_action: np.ndarray
    clipped: bool
    clipped_axes: list[str] = field(default_factory=list)


def validate_action(action: np.ndarray | list[float]) -> np.ndarray:
    """Check a 7-D action; raise ValueError naming the problem (shape, NaN, inf)."""
    array = np.asarray(action, dtype=float)
    if array.shape != (7,):
        raise ValueError(f"action must have 7 components {ACTION_NAMES}, got shape {array.shape}")
    bad = [ACTION_NAMES[i] for i in np.flatnonzero(~np.isfinite(array))]
    if bad:
        raise ValueError(f"action has non-finite (NaN or inf) component(s): {', '.join(bad)}")
    return array


class UR5TactileGripper:
    def __init__(self, client: int, robot: RobotConfig, gelsight: GelSightConfig) -> None:
        self.client = client
        self.config = robot
        self.dh = DHParameters.from_lists(robot.ur5.dh_d_m, robot.ur5.dh_a_m, robot.ur5.dh_alpha_rad)
        self.tcp_offset = translation_matrix(np.array([0.0, 0.0, robot.gripper.tcp_offset_from_tool0_m]))
        self.joint_names = list(robot.ur5.joint_names)
        self.lower = np.asarray(robot.ur5.joint_lower_rad)
        self.upper = np.asarray(robot.ur5.joint_upper_rad)
        urdf_path = build_robot_urdf(robot.gripper, gelsight)
        # base_link is rotated by pi about z from the UR "base" frame, which is our world frame.
        self.body_id = p.loadURDF(str(urdf_path), basePosition=[0, 0, 0],
                                  baseOrientation=p.getQuaternionFromEuler([0, 0, np.pi]),
                                  useFixedBase=True, physicsClientId=client)
        self.link_index: dict[str, int] = {}
        joint_index: dict[str, int] = {}
        for j in range(p.getNumJoints(self.body_id, physicsClientId=client)):
            info = p.getJointInfo(self.body_id, j, physicsClientId=client)
            joint_index[info[1].decode()] = j
            self.link_index[info[12].decode()] = j
        self.arm_joints = [joint_index[name] for name in self.joint_names]
        self.pad_names = list(gelsight.pad_names)
        self.finger_joints = [joint_index[f"{pad}_finger_joint"] for pad in self.pad_names]
        self.pad_links = {pad: self.link_index[f"{pad}_gelsight_pad"] for pad in self.pad_names}
        for j in range(-1, p.getNumJoints(self.body_id, physicsClientId=client)):
            p.setCollisionFilterGroupMask(self.body_id, j, ROBOT_COLLISION_GROUP, 0xFFFF, physicsClientId=client)
        for pad_link in self.pad_links.values():
            # Compliant gel: contacts on the pad become springs, so objects sink in ~ force / stiffness.
            p.changeDynamics(self.body_id, pad_link, contactStiffness=gelsight.contact_stiffness_n_m,
                             contactDamping=gelsight.contact_damping_n_s_m,
                             lateralFriction=gelsight.friction, physicsClientId=client)
        self.ft_joint = joint_index["wrist_3_link-tool0_fixed_joint"]
        p.enableJointForceTorqueSensor(self.body_id, self.ft_joint, True, physicsClientId=client)
        for joint in self.finger_joints:
            # Disable the default velocity motor so that the PD force law alone drives the fingers.
            p.setJointMotorControl2(self.body_id, joint, p.VELOCITY_CONTROL, force=0.0, physicsClientId=client)
        self._finger_target_m = robot.gripper.width_max_m / 2.0
        self._finger_half_length_m: dict[int, float] = {}
        self._finger_force_cap_n: list[float] | None = None  # set by a protective stop: forces may not grow
        self.stopped = False  # protective stop: commands are not executed until reset / clear_protective_hold
        self.link_names = {index: name for name, index in self.link_index.items()}
        self.link_names[-1] = "base_link"
        self._target_tcp = np.eye(4)
        self._target_width_m = robot.gripper.width_max_m
        self.reset(np.asarray(robot.ur5.home_joint_positions_rad), robot.gripper.width_max_m)

    # ---- state ---------------------------------------------------------------------------------
    def joint_positions(self) -> np.ndarray:
        states = p.getJointStates(self.body_id, self.arm_joints, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def joint_velocities(self) -> np.ndarray:
        states = p.getJointStates(self.body_id, self.arm_joints, physicsClientId=self.client)
        return np.array([s[1] for s in states])

    def gripper_width_m(self) -> float:
        states = p.getJointStates(self.body_id, self.finger_joints, physicsClientId=self.client)
        return float(sum(s[0] for s in states))

    def target_gripper_width_m(self) -> float:
        return self._target_width_m

    def link_pose(self, link_name: str) -> tuple[np.ndarray, np.ndarray]:
        state = p.getLinkState(self.body_id, self.link_index[link_name], computeForwardKinematics=True,
                               physicsClientId=self.client)
        return np.asarray(state[4]), np.asarray(state[5])

    def fingertip_pinch_point(self) -> np.ndarray:
        """Midpoint of the two fingertips' end faces (base frame, m): where a pinch between the tips closes.

        The TCP sits between the pad centres, ~15 mm above the tips; a grasp distance measured from the TCP
        rewards pushing the tips past the object (into the table under a small block).
        """
        tips = []
        for pad in self.pad_names:
            link = self.link_index[f"{pad}_finger"]
            state = p.getLinkState(self.body_id, link, computeForwardKinematics=True, physicsClientId=self.client)
            if link not in self._finger_half_length_m:
                shape = p.getCollisionShapeData(self.body_id, link, physicsClientId=self.client)[0]
                self._finger_half_length_m[link] = float(shape[3][2]) / 2.0  # box z extent, centred on the COM
            axis_z = np.asarray(p.getMatrixFromQuaternion(state[1])).reshape(3, 3)[:, 2]
            tips.append(np.asarray(state[0]) + axis_z * self._finger_half_length_m[link])
        return np.mean(tips, axis=0)

    def tcp_matrix(self) -> np.ndarray:
        return forward_kinematics(self.joint_positions(), self.dh, self.tcp_offset)

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP position and quaternion (x, y, z, w) in the base frame."""
        return matrix_to_pose(self.tcp_matrix())

    def tool0_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return matrix_to_pose(forward_kinematics(self.joint_positions(), self.dh))

    def tcp_velocity(self) -> np.ndarray:
        state = p.getLinkState(self.body_id, self.link_index["tcp"], computeLinkVelocity=True,
                               physicsClientId=self.client)
        return np.concatenate([state[6], state[7]])

    def wrench_at_tool0(self) -> tuple[np.ndarray, np.ndarray]:
        """Force (N) and torque (N m) measured in the flange joint, expressed in tool0."""
        reaction = p.getJointState(self.body_id, self.ft_joint, physicsClientId=self.client)[2]
        return np.asarray(reaction[:3]), np.asarray(reaction[3:])

    # ---- control -------------------------------------------------------------------------------
    def reset(self, joint_positions: np.ndarray, width_m: float) -> None:
        for joint, value in zip(self.arm_joints, joint_positions, strict=True):
            p.resetJointState(self.body_id, joint, float(value), 0.0, physicsClientId=self.client)
        for joint in self.finger_joints:
            p.resetJointState(self.body_id, joint, width_m / 2.0, 0.0, physicsClientId=self.client)
        self._target_tcp = self.tcp_matrix()
        self._target_width_m = width_m
        self.clear_protective_hold()
        self._drive(np.asarray(joint_positions, float), width_m)

    def finger_positions(self) -> np.ndarray:
        """Each finger joint's position (m), in finger_joints order (the width is their sum)."""
        states = p.getJointStates(self.body_id, self.finger_joints, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def restore(self, joint_positions: np.ndarray, finger_positions: np.ndarray, target_width_m: float) -> None:
        """Put the robot in a recorded state (a hand-over): the arm and each finger where they were, at rest,
        with the recorded commanded width, which lies inside a held object's width (the compliant grip)."""
        self.reset(joint_positions, float(np.sum(finger_positions)))
        for joint, value in zip(self.finger_joints, finger_positions, strict=True):
            p.resetJointState(self.body_id, joint, float(value), 0.0, physicsClientId=self.client)
        self._target_width_m = float(target_width_m)
        self._drive(np.asarray(joint_positions, float), float(target_width_m))

    def protective_hold(self) -> None:
        """Protective stop: hold the arm where it is and cap each finger's force at its present value.

        The fingers keep (not release) what they hold, but squeeze no harder; the arm's position targets
        become the measured joint positions, so it stops pushing into whatever tripped the stop.
        """
        q_now = self.joint_positions()
        self._target_tcp = self.tcp_matrix()
        p.setJointMotorControlArray(
            self.body_id, self.arm_joints, p.POSITION_CONTROL, targetPositions=list(q_now),
            targetVelocities=[0.0] * 6, forces=list(self.config.ur5.joint_max_torque_nm),
            positionGains=[0.3] * 6, physicsClientId=self.client)
        self._finger_force_cap_n = [abs(f) for f in self._finger_drive_forces()]
        self.stopped = True

    def clear_protective_hold(self) -> None:
        self._finger_force_cap_n = None
        self.stopped = False

    def move_tcp_to(self, target_tcp: np.ndarray) -> tuple[np.ndarray, float]:
        """Joint-space IK solution for a TCP pose (no motion); returns (q, position_error_m)."""
        return solve_ik(target_tcp, self.joint_positions(), self.dh, self.tcp_offset, iterations=100,
                        damping=self.config.control.ik_damping, lower=self.lower, upper=self.upper)

    def clip_action(self, action: np.ndarray) -> CommandResult:
        """Bound each component of the 7-D command per control step; report what was clipped."""
        control = self.config.control
        executed = action.copy()
        clipped_axes: list[str] = []
        translation_norm = np.linalg.norm(action[:3])
        if translation_norm > control.max_translation_m:
            executed[:3] *= control.max_translation_m / translation_norm
            clipped_axes += [n for n, v in zip(ACTION_NAMES[:3], action[:3], strict=True) if v != 0]
        rotation_norm = np.linalg.norm(action[3:6])
        if rotation_norm > control.max_rotation_rad:
            executed[3:6] *= control.max_rotation_rad / rotation_norm
            clipped_axes += [n for n, v in zip(ACTION_NAMES[3:6], action[3:6], strict=True) if v != 0]
        if abs(action[6]) > control.max_gripper_delta_m:
            executed[6] = np.sign(action[6]) * control.max_gripper_delta_m
            clipped_axes.append("ac")
        # The gripper width itself is bounded too: report the delta that can actually happen.
        gripper = self.config.gripper
        new_width = np.clip(self._target_width_m + executed[6], gripper.width_min_m, gripper.width_max_m)
        if abs((new_width - self._target_width_m) - executed[6]) > 1e-12:
            executed[6] = new_width - self._target_width_m
            if "ac" not in clipped_axes:
                clipped_axes.append("ac")
        return CommandResult(executed, bool(clipped_axes), clipped_axes)

    def apply_action(self, action: np.ndarray, dt_s: float) -> CommandResult:
        """Set joint targets for one control step of the relative TCP-frame command.

        After a protective stop the command is validated but not executed (every caller: SimWorld.step and
        the sim cell's substep path alike) until reset.
        """
        action = validate_action(action)
        if self.stopped:
            return CommandResult(np.zeros(7), False, [])
        result = self.clip_action(action)
        delta = np.eye(4)
        delta[:3, :3] = rotvec_to_matrix(result.executed_action[3:6])
        delta[:3, 3] = result.executed_action[:3]
        measured = self.tcp_matrix()
        if np.linalg.norm(self._target_tcp[:3, 3] - measured[:3, 3]) > self.config.control.reanchor_error_m:
            self._target_tcp = measured  # blocked (contact) or disturbed: do not wind up a large error
        self._target_tcp = self._target_tcp @ delta
        q_now = self.joint_positions()
        q_target, _ = solve_ik(self._target_tcp, q_now, self.dh, self.tcp_offset,
                               iterations=self.config.control.ik_iterations,
                               damping=self.config.control.ik_damping, lower=self.lower, upper=self.upper)
        max_step = self.config.ur5.joint_velocity_limit_rad_s * dt_s
        q_target = q_now + np.clip(q_target - q_now, -max_step, max_step)
        self._target_width_m += result.executed_action[6]
        self._drive(q_target, self._target_width_m)
        return result

    def target_tcp_matrix(self) -> np.ndarray:
        """The commanded TCP pose (what the last command asked for; the measured one may lag)."""
        return self._target_tcp.copy()

    def set_tcp_target(self, target_tcp: np.ndarray) -> None:
        """Replace the commanded TCP pose (used by resets and scripted references)."""
        self._target_tcp = target_tcp.copy()

    def _drive(self, q_target: np.ndarray, width_m: float) -> None:
        p.setJointMotorControlArray(
            self.body_id, self.arm_joints, p.POSITION_CONTROL, targetPositions=list(q_target),
            forces=list(self.config.ur5.joint_max_torque_nm), positionGains=[0.3] * 6,
            physicsClientId=self.client)
        self._finger_target_m = width_m / 2.0

    def apply_finger_forces(self) -> None:
        """Compliant finger drive, called every physics step: F = kp (target - q) - kd qdot, clipped.

        A position servo would squeeze with its full force limit whatever the target; the PD law makes
        the grip force grow with how far the commanded width lies inside the object, as a
        force-controlled gripper does.
        """
        forces = self._finger_drive_forces()
        if self._finger_force_cap_n is not None:
            forces = [float(np.clip(f, -cap, cap)) for f, cap in zip(forces, self._finger_force_cap_n, strict=True)]
        p.setJointMotorControlArray(self.body_id, self.finger_joints, p.TORQUE_CONTROL, forces=forces,
                                    physicsClientId=self.client)

    def _finger_drive_forces(self) -> list[float]:
        gripper = self.config.gripper
        states = p.getJointStates(self.body_id, self.finger_joints, physicsClientId=self.client)
        return [float(np.clip(gripper.finger_stiffness_n_m * (self._finger_target_m - s[0])
                              - gripper.finger_damping_n_s_m * s[1],
                              -gripper.max_grip_force_n, gripper.max_grip_force_n)) for s in states]
