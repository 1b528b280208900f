"""Non-learned motions: the Open primitive and the scripted approach helper (recorded as such)."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from sim_bridge.transforms import tcp_down_rotation
from vtdp_ros.skills.executor.config import APPROACH
from vtdp_ros.skills.executor.metering import StepMeter
from vtdp_ros.skills.executor.results import StepRecord
from vtdp_ros.skills.library import open_primitive


class PrimitiveRunners:
    """PlanExecutor's non-learned steps (a mixin)."""

    world: Any
    config: Any
    held: Any

    def _run_open(self, index: int, params: dict[str, Any], meter: StepMeter) -> StepRecord:
        """The Open primitive (open the gripper, retreat); nothing is held afterwards."""
        open_primitive(self.world, float(params.get("retreat_m", 0.05)))
        self.held = None
        steps, forces = meter.take()
        outcome = "protective_stop" if self.world.protective_stop else "success"
        return StepRecord(index, "open", "primitive", outcome, steps, contact_forces_n=forces,
                          hand_forces=meter.taken_hand)

    def _release_in_place(self) -> str:
        """Before the approach moves: if the hand still touches an object (a failed pull leaves the fingers
        clamped on the handle, and the replanned pull's approach starts there), open without moving until the
        contact ends or the gripper is fully open. Rising while clamped dragged the handle into the pads: 8 crush
        stops in 20 CP episodes with the no-F_p skills (`vtdp vask run --task CP --no-force-penalty`)."""
        robot = self.world.robot
        width_max_m = float(self.world.config.robot.gripper.width_max_m)
        open_delta_m = self.world.config.robot.control.max_gripper_delta_m
        for _ in range(int(self.config.approach.get("release_max_steps", 20))):
            if not self.world.last_contacts.hand_contact or robot.target_gripper_width_m() >= width_max_m - 1e-6:
                break
            self.world.step(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, open_delta_m]))
            if self.world.protective_stop:
                return "protective_stop"
        return "success"

    def _approach(self, index: int, target_object: str, position: np.ndarray, yaw_rad: float,
                  meter: StepMeter) -> StepRecord | None:
        """Scripted helper (NOT a learned skill): Cartesian P-control of the TCP to a learned skill's start pose.

        Open in place while the hand touches an object, then rise to safe_height_m, travel across, descend; TCP
        pointing down at ``yaw_rad``; gripper opened. Every command goes through world.step and its clipping.
        """
        cfg = self.config.approach
        meter.take()
        if not cfg["enabled"]:
            return None
        outcome, segments = self._release_in_place(), 0
        if outcome == "success":
            current = self.world.robot.tcp_matrix()[:3, 3]  # after the release (opening nudges the TCP slightly)
            safe = max(float(cfg["safe_height_m"]), float(current[2]))
            waypoints = [np.array([current[0], current[1], safe]), np.array([position[0], position[1], safe]),
                         np.asarray(position, float)]
            outcome, segments = self._follow_waypoints(waypoints, tcp_down_rotation(yaw_rad)), len(waypoints)
        steps, forces = meter.take()
        return StepRecord(index, APPROACH, "scripted helper", outcome, steps, target_object,
                          {"tcp_position_m": np.asarray(position, float), "tcp_yaw_rad": yaw_rad}, segments,
                          forces, meter.taken_hand)

    def _follow_waypoints(self, waypoints: list[np.ndarray], rotation: np.ndarray) -> str:
        """P-control through each waypoint at ``rotation``, opening as it goes: success, protective_stop or
        unreachable (a waypoint not reached within max_steps_per_waypoint)."""
        cfg, robot = self.config.approach, self.world.robot
        control = self.world.config.robot.control
        for waypoint in waypoints:
            reached = False
            for _ in range(int(cfg["max_steps_per_waypoint"])):
                tcp = robot.tcp_matrix()
                error = waypoint - tcp[:3, 3]
                rotation_error = Rotation.from_matrix(tcp[:3, :3].T @ rotation).as_rotvec()
                if np.linalg.norm(error) < cfg["tolerance_m"] and np.linalg.norm(rotation_error) < cfg["tolerance_rad"]:
                    reached = True
                    break
                command = np.zeros(7)
                command[:3] = tcp[:3, :3].T @ (float(cfg["gain"]) * error)
                command[3:6] = float(cfg["gain"]) * rotation_error
                command[6] = control.max_gripper_delta_m  # open (bounded by the gripper's width limit)
                self.world.step(command)
                if self.world.protective_stop:
                    return "protective_stop"
            if not reached:
                return "unreachable"
        return "success"


