"""The simulated cell: one PyBullet world with the UR5 + tactile gripper, a table and a D415.

Tasks add their objects through `add_body`/`load_urdf`; the camera and tactile sensors see every
body in the world. Physics runs at `physics_hz`; one `step` is one control period.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from sim_bridge.camera import CameraFrame, D415Sim
from sim_bridge.config import CellConfig, load_cell_config
from sim_bridge.contacts import (
    ContactAccounting,
    ContactMonitor,
    ProtectiveStopEvent,
    ProtectiveStopLimits,
    SubstepContacts,
    check_protective_stop,
    load_protective_stop_limits,
    windowed_mean,
)
from sim_bridge.robot import OBJECT_COLLISION_GROUP, CommandResult, UR5TactileGripper
from sim_bridge.tactile import GelSightMiniSim, TactileReading

TABLE_RGBA = (0.55, 0.42, 0.3, 1.0)


@dataclass
class StepResult(CommandResult):
    sim_time_s: float = 0.0
    contacts: ContactAccounting = field(default_factory=ContactAccounting)  # whole-hand forces of this step
    protective_stop: bool = False  # the stop is latched (tripped in this step or before; cleared by reset)


class SimWorld:
    def __init__(self, config: CellConfig | None = None, seed: int = 0,
                 protective_stop: ProtectiveStopLimits | None = None) -> None:
        self.config = config or load_cell_config()
        self.protective_stop_limits = protective_stop or load_protective_stop_limits()
        self.rng = np.random.default_rng(seed)
        self.client = p.connect(p.DIRECT)
        control = self.config.robot.control
        self.physics_dt_s = 1.0 / control.physics_hz
        self.control_dt_s = 1.0 / control.control_hz
        self.substeps = control.physics_hz // control.control_hz
        p.setTimeStep(self.physics_dt_s, physicsClientId=self.client)
        p.setPhysicsEngineParameter(numSolverIterations=60, physicsClientId=self.client)
        p.setGravity(0, 0, -self.config.sensors.world.gravity_m_s2, physicsClientId=self.client)
        self.table_id = self._add_table()
        self.robot = UR5TactileGripper(self.client, self.config.robot, self.config.sensors.gelsight_mini)
        self.tactile = GelSightMiniSim(self.client, self.robot.body_id, self.robot.pad_links,
                                       self.config.sensors.gelsight_mini)
        self.camera = D415Sim(self.client, self.config.sensors.d415, self.rng)
        self.contact_monitor = ContactMonitor(self.client, self.robot.body_id, self.robot.pad_links,
                                              self.robot.link_names)
        self.protective_stop_event: ProtectiveStopEvent | None = None
        # window_substeps 1 (default): any single substep over a limit stops; > 1: their moving mean
        self._stop_window: deque[SubstepContacts] = deque(maxlen=self.protective_stop_limits.window_substeps)
        self.last_contacts = ContactAccounting()
        self._substep_contacts: list[SubstepContacts] = []
        self.sim_time_s = 0.0
        self.task_bodies: list[int] = []

    # ---- scene ---------------------------------------------------------------------------------
    def _add_table(self) -> int:
        world = self.config.sensors.world
        half = np.asarray(world.table_size_m) / 2
        center = [world.table_center_xy_m[0], world.table_center_xy_m[1], -half[2]]
        return self.add_box(half * 2, center, mass_kg=0.0, rgba=TABLE_RGBA, friction=0.8)

    def add_box(self, size_m: np.ndarray, position: list[float], mass_kg: float,
                rgba: tuple[float, ...] = (0.8, 0.2, 0.2, 1.0), friction: float = 0.8,
                orientation: list[float] | None = None) -> int:
        half = (np.asarray(size_m, float) / 2).tolist()
        collision = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=self.client)
        visual = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=self.client)
        return self._finish_body(p.createMultiBody(mass_kg, collision, visual, position,
                                                   orientation or [0, 0, 0, 1], physicsClientId=self.client),
                                 friction)

    def add_sphere(self, radius_m: float, position: list[float], mass_kg: float,
                   rgba: tuple[float, ...] = (0.2, 0.4, 0.9, 1.0), friction: float = 0.8) -> int:
        collision = p.createCollisionShape(p.GEOM_SPHERE, radius=radius_m, physicsClientId=self.client)
        visual = p.createVisualShape(p.GEOM_SPHERE, radius=radius_m, rgbaColor=rgba, physicsClientId=self.client)
        return self._finish_body(p.createMultiBody(mass_kg, collision, visual, position,
                                                   physicsClientId=self.client), friction)

    def load_urdf(self, path: str, position: list[float], orientation: list[float] | None = None,
                  fixed: bool = False) -> int:
        body = p.loadURDF(path, position, orientation or [0, 0, 0, 1], useFixedBase=fixed,
                          physicsClientId=self.client)
        return self._finish_body(body, None)

    def _finish_body(self, body: int, friction: float | None) -> int:
        for link in range(-1, p.getNumJoints(body, physicsClientId=self.client)):
            p.setCollisionFilterGroupMask(body, link, OBJECT_COLLISION_GROUP, 0xFFFF, physicsClientId=self.client)
            if friction is not None:
                p.changeDynamics(body, link, lateralFriction=friction, physicsClientId=self.client)
        return body

    def remove_task_bodies(self) -> None:
        for body in self.task_bodies:
            p.removeBody(body, physicsClientId=self.client)
        self.task_bodies = []
        self.contact_monitor.forget_bodies()
        self.camera.invalidate()

    def reset(self, task: str | None = None, seed: int = 0) -> None:
        """Home the robot, clear task objects; a task name loads that task (sim_bridge.tasks)."""
        self.rng = np.random.default_rng(seed)
        self.camera.rng = self.rng
        self.remove_task_bodies()
        self.robot.reset(np.asarray(self.config.robot.ur5.home_joint_positions_rad),
                         self.config.robot.gripper.width_max_m)
        self.clear_protective_stop()
        self.tactile.reset_compliance()
        self.sim_time_s = 0.0
        if task is not None:
            from sim_bridge.tasks import make_task  # tasks build on the world, not the other way round

            self.task = make_task(task, self, seed=seed)

    # ---- stepping ------------------------------------------------------------------------------
    def step(self, action: np.ndarray) -> StepResult:
        """One control period of the 7-D relative TCP command (clipped to the configured bounds).

        After a protective stop the command is validated but not executed (the robot holds) until reset.
        """
        result = self.robot.apply_action(np.asarray(action), self.control_dt_s)  # a no-op while stopped
        self._substep_contacts = []
        self.step_physics(self.substeps)
        return StepResult(result.executed_action, result.clipped, result.clipped_axes, self.sim_time_s,
                          self.last_contacts, self.protective_stop)

    def step_physics(self, n_steps: int) -> None:
        """Physics steps; after each, the whole-hand contacts are measured and the protective stop checked.

        Every `substeps` measured substeps form one control step's ContactAccounting (`last_contacts`).
        """
        for _ in range(n_steps):
            self.robot.apply_finger_forces()
            p.stepSimulation(physicsClientId=self.client)
            self.sim_time_s += self.physics_dt_s
            contacts = self.contact_monitor.measure()
            self._substep_contacts.append(contacts)
            self._stop_window.append(contacts)
            if self.protective_stop_event is None:
                checked = contacts if len(self._stop_window) == 1 else windowed_mean(list(self._stop_window))
                event = check_protective_stop(checked, self.protective_stop_limits, self.sim_time_s)
                if event is not None:
                    self.protective_stop_event = event
                    self.robot.protective_hold()
            if len(self._substep_contacts) >= self.substeps:
                self.last_contacts = ContactAccounting.from_substeps(self._substep_contacts)
                self._substep_contacts = []
                self.tactile.update_compliance()

    @property
    def protective_stop(self) -> bool:
        """True once a protective stop has tripped (latched until reset / clear_protective_stop)."""
        return self.protective_stop_event is not None

    def clear_protective_stop(self) -> None:
        """Re-enable motion (a reset of the robot: world.reset, or a skill env re-placing the arm)."""
        self.protective_stop_event = None
        self.robot.clear_protective_hold()
        self._stop_window.clear()
        self._substep_contacts = []
        self.last_contacts = ContactAccounting()

    def hold(self) -> StepResult:
        """One control period holding the current targets (no new command)."""
        return self.step(np.zeros(7))

    # ---- sensors -------------------------------------------------------------------------------
    def read_tactile(self) -> list[TactileReading]:
        return self.tactile.read()

    def capture_camera(self) -> CameraFrame:
        return self.camera.capture()

    def close(self) -> None:
        if p.isConnected(self.client):
            p.disconnect(self.client)

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
