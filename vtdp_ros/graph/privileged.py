"""SIM ONLY, PRIVILEGED ground truth of the simulated cell, and a twin world that mirrors it (ROS-free).

``privileged_state(world)`` is what sim_robot publishes on ``/sim/privileged/state`` (msgs_py.topics
PRIVILEGED_STATE) after every step when ``publish_privileged`` is on: every body's base pose and velocity and
joint states, the gripper's target width, the pads' contact forces (``GelSightMiniSim.read_forces``), the
step's whole-hand contact accounting, the protective stop and the task's own success predicate. JSON carries
float64 exactly (``repr`` round trip), so a mirror sees the same numbers as the simulator.

:class:`TwinWorld` is a SimWorld rebuilt with the same task and seed and kept in sync from those messages: the
trained skills read their observations from it (they were trained on privileged state), and its ``step`` sends
the command to the real cell through a callable and waits for the state that step produced, instead of
stepping its own physics. A real cell has no privileged topic; this is for the sim graph only.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from typing import Any

import numpy as np
import pybullet as p

from sim_bridge.contacts import ContactAccounting, ProtectiveStopEvent
from sim_bridge.world import SimWorld, StepResult

KIND = "sim_privileged_state"


def privileged_state(world: Any) -> dict[str, Any]:
    """The simulator's ground truth now (see the module docstring)."""
    client = world.client
    bodies: dict[str, Any] = {}
    for index in range(p.getNumBodies(physicsClientId=client)):
        body = p.getBodyUniqueId(index, physicsClientId=client)
        position, orientation = p.getBasePositionAndOrientation(body, physicsClientId=client)
        linear, angular = p.getBaseVelocity(body, physicsClientId=client)
        joints = p.getJointStates(body, list(range(p.getNumJoints(body, physicsClientId=client))),
                                  physicsClientId=client) or []
        bodies[str(body)] = {"pos": list(position), "orn": list(orientation), "lin": list(linear),
                             "ang": list(angular), "q": [j[0] for j in joints], "qd": [j[1] for j in joints]}
    forces = {pad: [float(n), [float(v) for v in shear], float(torque)]
              for pad, (n, shear, torque) in world.tactile.read_forces().items()}
    event = world.protective_stop_event
    task = getattr(world, "task", None)
    return {"kind": KIND, "sim_time_s": float(world.sim_time_s), "bodies": bodies,
            # in creation order: a world reset several times reuses freed body ids in another order, so a
            # mirror matches the task's bodies by this order, not by id
            "task_bodies": [int(b) for b in world.task_bodies],
            "target_gripper_width_m": float(world.robot.target_gripper_width_m()), "pad_forces": forces,
            "contacts": dataclasses.asdict(world.last_contacts),
            "protective_stop": None if event is None else dataclasses.asdict(event),
            "task": getattr(task, "name", ""), "task_success": bool(task.success()) if task is not None else False}


def encode(state: dict[str, Any]) -> str:
    return json.dumps(state, allow_nan=False)


def decode(text: str) -> dict[str, Any]:
    """The state dict; ValueError naming the problem for a message that is not one."""
    def finite(value: str) -> float:
        number = float(value)
        if not np.isfinite(number):
            raise ValueError(f"non-finite number {value}")
        return number

    def constant(name: str) -> float:
        raise ValueError(f"non-finite number {name}")

    try:
        state = json.loads(text, parse_float=finite, parse_constant=constant)
    except ValueError as error:
        raise ValueError(f"privileged state: not JSON with finite numbers ({error})") from None
    if not isinstance(state, dict) or state.get("kind") != KIND:
        raise ValueError(f"privileged state: expected an object with kind {KIND!r}")
    for key in ("sim_time_s", "bodies", "target_gripper_width_m", "pad_forces", "contacts", "task_success"):
        if key not in state:
            raise ValueError(f"privileged state: missing {key!r}")
    return state


Link = Callable[[np.ndarray], dict[str, Any]]  # action7 -> the privileged state after the cell ran that step


class TwinWorld(SimWorld):
    """A SimWorld that mirrors the cell: ``sync`` writes a privileged state into it; ``step`` goes through
    ``link`` (the graph) and syncs with the answer, so skill envs and the executor run on it unchanged."""

    def __init__(self, seed: int = 0) -> None:
        super().__init__(seed=seed)
        self.link: Link | None = None
        self.state: dict[str, Any] | None = None
        self._building = False
        self.tactile.read_forces = self._read_forces  # type: ignore[method-assign]  # the cell's pad forces

    def reset_like(self, task: str, seed: int, state: dict[str, Any]) -> None:
        """Build the same task scene (same seed: the same bodies) and take the cell's state."""
        self._building = True  # the task's own build settles with physics, as in the cell; then the cell's state
        try:
            super().reset(task=task, seed=seed)
        finally:
            self._building = False
        self.task.success = lambda: bool(self.state is not None and self.state["task_success"])  # the cell's predicate
        self.sync(state)

    def sync(self, state: dict[str, Any]) -> None:
        client = self.client
        own_task = getattr(getattr(self, "task", None), "name", "")
        if state.get("task", "") != own_task:
            raise ValueError(f"privileged state: the cell is at task {state.get('task')!r}, the twin at {own_task!r} "
                             "(bodies do not match the twin's)")
        cell_tasks, own_tasks = [int(b) for b in state.get("task_bodies", [])], [int(b) for b in self.task_bodies]
        known = {p.getBodyUniqueId(i, physicsClientId=client) for i in range(p.getNumBodies(physicsClientId=client))}
        fixed = known - set(own_tasks)  # table, robot: created once with the world, the same ids in both
        mapping = {b: b for b in fixed} | dict(zip(cell_tasks, own_tasks, strict=False))
        if len(cell_tasks) != len(own_tasks) or {int(k) for k in state["bodies"]} != set(mapping):
            raise ValueError(f"privileged state: bodies {sorted(state['bodies'])} (task bodies {cell_tasks}) do not "
                             f"match the twin's {sorted(known)} (task bodies {own_tasks}): a different task or seed?")
        for key, body in state["bodies"].items():
            uid = mapping[int(key)]
            if len(body["q"]) != p.getNumJoints(uid, physicsClientId=client):
                raise ValueError(f"privileged state: body {key} has {len(body['q'])} joints, the twin's body {uid} "
                                 f"{p.getNumJoints(uid, physicsClientId=client)} (bodies do not match the twin's)")
            p.resetBasePositionAndOrientation(uid, body["pos"], body["orn"], physicsClientId=client)
            p.resetBaseVelocity(uid, body["lin"], body["ang"], physicsClientId=client)
            for joint, (q, qd) in enumerate(zip(body["q"], body["qd"], strict=True)):
                p.resetJointState(uid, joint, q, qd, physicsClientId=client)
        self.robot._target_width_m = float(state["target_gripper_width_m"])
        self.sim_time_s = float(state["sim_time_s"])
        self.last_contacts = ContactAccounting(**state["contacts"])
        stop = state.get("protective_stop")
        self.protective_stop_event = None if stop is None else ProtectiveStopEvent(**stop)
        self.state = state

    def _read_forces(self) -> dict[str, tuple[float, np.ndarray, float]]:
        assert self.state is not None, "twin not synced"
        return {pad: (float(n), np.asarray(shear, float), float(torque))
                for pad, (n, shear, torque) in self.state["pad_forces"].items()}

    def step(self, action: np.ndarray) -> StepResult:
        if self._building:
            return super().step(action)
        if self.link is None:
            raise RuntimeError("TwinWorld.step without a link to the cell")
        action = np.asarray(action, float)
        self.sync(self.link(action))
        return StepResult(action, False, [], self.sim_time_s, self.last_contacts, self.protective_stop)
