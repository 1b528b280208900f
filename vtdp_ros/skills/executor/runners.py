"""Skill runners: each plan step bound to the scene and run until its transition (success, failure, time-out).

A learned skill runs in its own env class bound to the task's world, so its observation and its transition
judgment (the env's success / failure condition, or its step limit) are the code the policy was trained with.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from msgs_py.semantic import SkillStep
from sim_bridge.contacts import ForceStatistics
from sim_bridge.skill_envs import families
from sim_bridge.skill_envs.base import SkillEnv
from vtdp_ros.skills.executor.config import GRASP_KINDS, MOVE_TARGET_KINDS, PlanBindingError
from vtdp_ros.skills.executor.metering import StepMeter
from vtdp_ros.skills.executor.results import StepRecord, _yaw_of
from vtdp_ros.skills.executor.targets import Binder, bound_skill_env


def body_top_z_m(world: Any, body_id: int) -> float:
    """The highest point of a body, every link included (an opened lid), from PyBullet's AABBs (m)."""
    import pybullet as p

    links = range(-1, p.getNumJoints(body_id, physicsClientId=world.client))
    return max(float(p.getAABB(body_id, link, physicsClientId=world.client)[1][2]) for link in links)


def bind_family(env: SkillEnv, target: Any) -> None:
    """A family-trained skill (family_weight_* keys on) sees the object's family as in training: its one-hot
    in the observation and, for the PB cup, the family rules (the ball must stay in: a Grasp or Move that spills
    it has failed). A block-only skill keeps the object as bound; so does a family-trained skill without the cup
    family, for which the cup is a block (its one-hot never seen in training would be out of distribution)."""
    weights = env.family_weights()
    if weights is None:
        return
    if isinstance(target, families.CupBody) and "cup" in weights:
        env.block = target if isinstance(target, families.CupTarget) else families.CupTarget(target.cup)
        env.object_family = "cup"
    else:
        env.object_family = "block"


class SkillRunners:
    """PlanExecutor's per-step runners (a mixin: it uses the executor's world, config, resolve and policies)."""

    world: Any
    config: Any
    held: Any

    def _run_step(self, index: int, step: SkillStep, meter: StepMeter) -> list[StepRecord]:
        params = dict(step.params or {})
        where = f"plan step {index} ({step.skill})"
        if step.skill == "open":
            return [self._run_open(index, params, meter)]
        if step.skill == "grasp":
            name, target, kind = self.resolve(params["target_object"], GRASP_KINDS, where)
            approach = self._approach(index, name, target.position(self.world)
                                      + np.array([0, 0, float(self.config.approach["grasp_height_m"])]), 0.0, meter)
            helpers = [approach] if approach is not None else []
            if approach is not None and approach.outcome != "success":
                return helpers
            period = self.config.cup_symmetry_rad if kind == "cup" else math.pi / 2
            lift = float(params.get("target_lift_m", self.skill_config("grasp").extra["target_lift_m"]))
            lift = max(lift, self.config.min_target_lift_m)  # the grasp env's height reward divides by it

            def bind(env: SkillEnv) -> None:
                env.block = target
                if kind == "lid_handle" and env.family_weights() is not None:
                    # a family-trained Grasp: the knob's own rule (a gentle still pinch, nothing lifted) and
                    # its one-hot in the observation, as in training
                    env.block = families.KnobTarget(target.box)
                    env.object_family = "knob"
                    env.articulation_start = env.block.articulation(env.world)
                else:
                    bind_family(env, target)
                env.block_start = target.position(env.world).copy()
                env.goal = {"target_lift_m": lift}

            record = self._run_policy(index, "grasp", bind, meter, name, {"target_lift_m": lift}, period)
            if record.outcome == "success":
                self.held = target
            return [*helpers, record]
        if step.skill == "horizontal_pull":
            name = params.get("target_object") or self._default_of_kind("drawer_handle", where)
            name, cabinet, _ = self.resolve(name, ("drawer_handle",), where)
            handle = cabinet.handle_pose(self.world)
            yaw = _yaw_of(cabinet.base_pose(self.world)) if self.config.approach["align_yaw_to_handle"] else 0.0
            # handle_offset_m is in the cabinet's frame (its front faces -x), as the pull env samples its starts
            offset = cabinet.base_pose(self.world)[:3, :3] @ np.asarray(self.config.approach["handle_offset_m"], float)
            approach = self._approach(index, name, handle[:3, 3] + offset, yaw, meter)
            helpers = [approach] if approach is not None else []
            if approach is not None and approach.outcome != "success":
                return helpers
            opening = float(params["opening_m"])

            def bind(env: SkillEnv) -> None:
                env.cabinet = cabinet
                env.goal = {"opening_m": opening}

            record = self._run_policy(index, "horizontal_pull", bind, meter, name, {"opening_m": opening})
            self.held = None  # clamping a fixed handle: nothing free is held
            return [*helpers, record]
        if step.skill == "open_lid":
            return [self._open_lid(index, params, meter, where)]
        if self.held is None:
            return [StepRecord(index, step.skill, "learned (SAC)", "nothing_held")]
        held = self.held
        if step.skill == "move":
            return [self._move(index, params, held, meter, where)]
        if step.skill == "rotate":
            angle = float(params["angle_rad"])

            def bind(env: SkillEnv) -> None:
                env.block = held
                bind_family(env, held)
                env.no_contact_steps = 0
                env.goal = {"angle_rad": angle}
                tcp = env.world.robot.tcp_matrix()
                env.axis_base = tcp[:3, env.rotation_axis_column].copy()
                env.object_rotation_start = held.pose(env.world)[:3, :3].copy()
                env.tcp_rotation_start = tcp[:3, :3].copy()

            record = self._run_policy(index, "rotate", bind, meter, None, {"angle_rad": angle})
            return [record, *self._pour_dwell(index, record, meter)]
        if step.skill == "lateral_move":
            heading, distance = float(params["heading_rad"]), float(params["distance_m"])

            def bind(env: SkillEnv) -> None:
                env.block = held
                env.no_contact_steps = 0
                direction = np.array([math.cos(heading), math.sin(heading)])
                env.goal = {"target_xy_m": held.position(env.world)[:2] + direction * distance,
                            "direction": direction}

            return [self._run_policy(index, "lateral_move", bind, meter, None,
                                     {"heading_rad": heading, "distance_m": distance})]
        raise PlanBindingError(f"{where}: unknown skill {step.skill!r}")

    def _run_policy(self, index: int, skill: str, bind: Binder, meter: StepMeter, target_object: str | None,
                    goal: dict[str, Any], yaw_period_rad: float = math.pi / 2) -> StepRecord:
        """One learned skill until its own success / failure condition or its max_steps."""
        env = bound_skill_env(skill, self.world, bind, self.skill_config(skill), yaw_period_rad)
        model = self.policy(skill)
        meter.take()
        observation = env._observation()
        info: dict[str, Any] = {}
        terminated = False
        # the transition: the env's own success / failure condition, or the configured time-out (null: the
        # env's training max_steps, where its truncation fires)
        limit = self.config.transitions.timeout_steps.get(skill) or int(env.config.max_steps)
        while not terminated and env.steps < limit:
            action, _ = model.predict(observation, deterministic=self.config.deterministic)
            observation, _, terminated, _, info = env.step(action)
        if info.get("protective_stop") or self.world.protective_stop:
            outcome = "protective_stop"  # the plan is aborted there (execute stops at the first non-success)
        elif info.get("is_success"):
            outcome = "success"
        elif info.get("failed"):
            outcome = "knocked_away" if skill == "grasp" else "dropped"
        else:
            outcome = "timeout"
        steps, forces = meter.take()
        return StepRecord(index, skill, "learned (SAC)", outcome, steps, target_object, goal, 1, forces,
                          meter.taken_hand)

    def tool_tilt_rad(self) -> float:
        """The tool z axis's angle from straight down (0: a top-down grip), unsigned."""
        tool_z = self.world.robot.tcp_matrix()[:3, 2]
        return float(np.arccos(np.clip(-tool_z[2], -1.0, 1.0)))

    def _pour_dwell(self, index: int, rotate: StepRecord, meter: StepMeter) -> list[StepRecord]:
        """After a Rotate that tilted the grip past pour_dwell_min_tilt_rad, hold still pour_dwell_steps control
        steps: a Rotate ends as soon as the angle is reached, and at a pour angle (1.8 rad) the PB ball needs about a
        second to roll out of the cup (README "A pour (PB)"). Not the plan's: a zero-command hold, counted as a
        primitive. Off in the committed executor.yaml (steps 0)."""
        steps = self.config.pour_dwell_steps
        if rotate.outcome != "success" or steps <= 0 or self.tool_tilt_rad() < self.config.pour_dwell_min_tilt_rad:
            return []
        for _ in range(steps):
            if self.world.protective_stop:
                break
            self.world.hold()
        taken, forces = meter.take()
        outcome = "protective_stop" if self.world.protective_stop else "success"
        return [StepRecord(index, "dwell[hold]", "primitive", outcome, taken, None, {"steps": steps}, 1, forces,
                           meter.taken_hand)]

    def _open_lid(self, index: int, params: dict[str, Any], meter: StepMeter, where: str) -> StepRecord:
        """Open lid on the task's box: the env bound to the box in the world (LidOpenEnv.bind_lid: the hinge
        pose taken now, with the lid where it is), its goal the plan's lid_angle_rad. The knob must be held
        (a Grasp on it succeeded); the knob stays held afterwards (Open releases it)."""
        name = params.get("target_object") or self._default_of_kind("lid_handle", where)
        name, knob, _ = self.resolve(name, ("lid_handle",), where)
        goal = self.lid_goal_rad(params, where)
        held = self.held
        if held is None or getattr(held, "box", None) is not knob.box:
            return StepRecord(index, "open_lid", "learned (SAC)", "nothing_held", target_object=name,
                              goal={"lid_angle_rad": goal})

        def bind(env: SkillEnv) -> None:
            env.bind_lid(knob.box, goal)

        return self._run_policy(index, "open_lid", bind, meter, name, {"lid_angle_rad": goal})

    def _move(self, index: int, params: dict[str, Any], held: Any, meter: StepMeter, where: str) -> StepRecord:
        name, body, kind = None, None, None
        if "target_position_m" in params:
            goal = np.asarray(params["target_position_m"], float)
        else:
            name, body, kind = self.resolve(params["target_object"], MOVE_TARGET_KINDS, where)
            goal = self.place_point(body, kind, held)
        start = held.position(self.world)
        travel_min_z = self.travel_min_z(body, kind, held) if name is not None else None
        waypoints = self.move_waypoints(start, goal, travel_min_z)
        if name is not None and kind in ("drawer", "box") and self.config.lower_into_container_m is not None:
            # Below the rim, onto lower_into_container_m above the cavity floor, before Open releases it.
            floor = self.container_floor_z(body, kind)
            lowered = np.array([goal[0], goal[1], floor + self.config.lower_into_container_m
                                + float(start[2] - held.bottom_z_m(self.world))])
            if lowered[2] < goal[2]:
                waypoints.append(lowered)
        total_steps, forces = 0, {pad: [] for pad in self.world.robot.pad_names}
        hand = ForceStatistics()
        outcome = "success"
        for waypoint in waypoints:
            def bind(env: SkillEnv, point: np.ndarray = waypoint) -> None:
                env.block = held
                bind_family(env, held)
                env.no_contact_steps = 0
                env.goal = {"target_position_m": point}

            record = self._run_policy(index, "move", bind, meter, name, {})
            total_steps += record.steps
            hand.extend(record.hand_forces)
            for pad, values in record.contact_forces_n.items():
                forces[pad].extend(values)
            if record.outcome != "success":
                outcome = record.outcome
                break
        return StepRecord(index, "move", "learned (SAC)", outcome, total_steps, name, {"target_position_m": goal},
                          len(waypoints), forces, hand)

    def travel_min_z(self, body: Any, kind: str, held: Any) -> float | None:
        """The lowest carry height (of the held object's centre, m) on the way to a container, None elsewhere:
        its bottom clear above the container's highest point.
        - box: an opened lid stands up to a lid length over the rim (the hinge is at the front, the lid leans
          towards the robot), as the scripted OP reference travels. Through the lid, wrist_3_link met it at 822 N
          (OP seed 1000).
        - drawer: above the whole cabinet (carcass top), then down into the pulled-out part. Level with the
          drawer's rim, the fingers met the drawer's walls: 5 of 20 CP episodes ended in a crush stop through a
          finger 18-33 steps into the carry (`vtdp vask run --task CP --seed 100`)."""
        if kind not in ("box", "drawer"):
            return None
        hang_m = float(held.position(self.world)[2] - held.bottom_z_m(self.world))
        return body_top_z_m(self.world, body.body_id) + self.config.place_clearance_m + hang_m

    def move_waypoints(self, start: np.ndarray, goal: np.ndarray,
                       travel_min_z: float | None = None) -> list[np.ndarray]:
        """Up to the travel height first (at least travel_min_z, m), then across, then to the goal; legs split
        at move_max_segment_m."""
        segment = self.config.move_max_segment_m
        if segment is None:
            return [goal]
        travel_z = max(start[2], goal[2], -math.inf if travel_min_z is None else travel_min_z)
        corners = [start, np.array([start[0], start[1], travel_z]), np.array([goal[0], goal[1], travel_z]), goal]
        min_leg = self.config.move_min_leg_m
        if min_leg is not None:
            # A corner this close to the last kept point is dropped (the next leg covers it): a rise of a few mm
            # is a goal already inside Move's success radius, far outside the goals it was trained on.
            kept = [start]
            for corner in corners[1:-1]:
                if float(np.linalg.norm(corner - kept[-1])) >= min_leg:
                    kept.append(corner)
            corners = [*kept, goal]
        points: list[np.ndarray] = []
        for a, b in zip(corners[:-1], corners[1:], strict=True):
            length = float(np.linalg.norm(b - a))
            if length < 1e-4:
                continue
            n = max(1, math.ceil(length / segment))
            points += [a + (b - a) * k / n for k in range(1, n + 1)]
        return points or [goal]

    def container_floor_z(self, body: Any, kind: str) -> float:
        if kind == "drawer":
            low, _ = body.drawer_inner_bounds_local_m()
            return float((body.drawer_pose(self.world) @ np.array([0.0, 0.0, low[2], 1.0]))[2])
        low, _ = body.inner_bounds_local_m()
        return float((body.base_pose(self.world) @ np.array([0.0, 0.0, low[2], 1.0]))[2])

    def place_point(self, body: Any, kind: str, held: Any) -> np.ndarray:
        """Where a Move to target_object puts the held object's centre: above the target's top / rim."""
        world, clearance = self.world, self.config.place_clearance_m
        held_position = held.position(world)
        half_height = float(held_position[2] - held.bottom_z_m(world))
        if kind in ("rigid", "platform"):
            xy = body.position(world)[:2]
            top = body.top_z_m(world)
        elif kind == "drawer":
            low, high = body.drawer_inner_bounds_local_m()
            front_local_x = -body.spec.outer_size_m[0] / 2 + body.opening_m(world)
            exposed_high = min(high[0], front_local_x)
            local = np.array([(low[0] + exposed_high) / 2, 0.0, high[2], 1.0])
            point = body.drawer_pose(world) @ local
            xy, top = point[:2], float(point[2])
        elif kind == "box":
            low, high = body.inner_bounds_local_m()
            centre_x = (low[0] + high[0]) / 2 + self.config.box_place_offset_m   # away from the opened lid
            point = body.base_pose(world) @ np.array([centre_x, (low[1] + high[1]) / 2, high[2], 1.0])
            xy, top = point[:2], float(point[2])
        elif kind == "bowl":
            # Pouring works from any height above the rim; the Move policy was trained on goals level with
            # or above the held object only (goal_offset_z_m 0..0.10), so the carry height is not lowered.
            xy, top = body.position(world)[:2], body.rim_z_m(world)
            z = max(top + self.config.bowl_clearance_m + half_height, float(held_position[2]))
            return np.array([xy[0], xy[1], z])
        else:
            raise PlanBindingError(f"a {kind} is not a Move target")
        return np.array([xy[0], xy[1], top + clearance + half_height])

