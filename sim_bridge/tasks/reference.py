"""Scripted, privileged reference solutions of the four tasks.

These exist to prove that each task is solvable in the simulated cell and to serve as a test oracle
(`vtdp tasks check`). They read the simulator's ground truth (object poses, joint positions), which no
deployable policy has; they are not skills. The product's demonstrations come from the VLM-planned RL
skills; recorded reference episodes are only the labelled "oracle_demos" baseline (vtdp_ros/policy/oracle.py).

They must be gentle enough for the cell's protective stop (config/safety.yaml, checked every physics
substep over every robot link): the pulls go through the gel pads, never a rigid finger against an object,
and no arm link comes near the table.

They drive the robot through the same 7-D relative TCP command as everything else (`world.step`),
so the per-step bounds, the compliant gripper and the contact physics all apply.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from sim_bridge.contacts import ForceStatistics
from sim_bridge.objects import DrawerCabinet
from sim_bridge.tasks.base import Task, yaw_rad
from sim_bridge.transforms import invert, pose_to_matrix, wrap_symmetric
from sim_bridge.world import SimWorld

DOWN = np.diag([1.0, -1.0, -1.0])   # TCP orientation at home: tool z down, tool x = +x, tool y = -y
GRIP_FORCE_N = 8.0                  # per finger, for handles: firm but gentle (the drive saturates at 25 N)
# With the soft gel contacts the grip holds only about a third of what Coulomb friction would predict
# (measured: 0.24 kg at mu 0.57 slips under 7 N per pad), hence the large safety factor.
GRIP_SAFETY = 8.0
# Just enough squeeze where it suffices: OS and PB solve 50 of 50 seeds at 6. OP (3 of seeds 0-4) and CP
# (6 of seeds 0-49: the object slips out in transit) drop the object at 6, so they keep GRIP_SAFETY.
GENTLE_GRIP_SAFETY = 6.0
GRIP_FORCE_RANGE_N = (6.0, 20.0)
OPEN_WIDTH_M = 0.085


class BudgetExceeded(RuntimeError):
    """The script used up the task's max_steps."""


class ProtectiveStopped(RuntimeError):
    """The cell's protective stop tripped (the robot holds until reset): the script cannot go on."""


def _rot_z(angle_rad: float) -> np.ndarray:
    return Rotation.from_euler("z", angle_rad).as_matrix()


def down_pose(position_m: np.ndarray, gripper_yaw_rad: float = 0.0) -> np.ndarray:
    """TCP pose pointing straight down, rotated about world z by gripper_yaw_rad."""
    transform = np.eye(4)
    transform[:3, :3] = _rot_z(gripper_yaw_rad) @ DOWN
    transform[:3, 3] = position_m
    return transform


@dataclass
class Servo:
    """Relative-command servo towards absolute TCP poses, counting control steps against a budget."""

    world: SimWorld
    budget: int
    steps: int = 0
    observer: Callable[[], None] | None = None   # called after every control step (tests, tracing)
    # True: raise ProtectiveStopped once the stop trips (run_reference); False: keep commanding (the robot
    # holds), as the oracle demo recorder expects.
    raise_on_protective_stop: bool = False
    max_translation_m: float = 0.01
    max_rotation_rad: float = 0.05
    max_gripper_delta_m: float = 0.005

    def __post_init__(self) -> None:
        control = self.world.config.robot.control
        self.max_translation_m = control.max_translation_m
        self.max_rotation_rad = control.max_rotation_rad
        self.max_gripper_delta_m = control.max_gripper_delta_m
        self.width_m = self.world.robot.target_gripper_width_m()
        self.forces = ForceStatistics()   # whole-hand contact forces of every control step of this script

    def commanded(self) -> np.ndarray:
        # The robot integrates relative commands onto its commanded pose (re-anchored to the measured one
        # when blocked); servoing that pose, not the lagging measured one, avoids winding up an error.
        return self.world.robot.target_tcp_matrix()

    def step(self, target: np.ndarray | None = None, width_m: float | None = None,
             speed_scale: float = 1.0) -> None:
        if self.steps >= self.budget:
            raise BudgetExceeded(f"reference used all {self.budget} steps")
        action = np.zeros(7)
        if target is not None:
            delta = invert(self.commanded()) @ target
            translation = delta[:3, 3]
            limit = self.max_translation_m * speed_scale
            norm = np.linalg.norm(translation)
            action[:3] = translation if norm <= limit else translation * limit / norm
            rotvec = Rotation.from_matrix(delta[:3, :3]).as_rotvec()
            angle = np.linalg.norm(rotvec)
            rot_limit = self.max_rotation_rad * speed_scale
            action[3:6] = rotvec if angle <= rot_limit else rotvec * rot_limit / angle
        if width_m is not None:
            self.width_m = width_m
        current_width = self.world.robot.target_gripper_width_m()
        action[6] = np.clip(self.width_m - current_width, -self.max_gripper_delta_m, self.max_gripper_delta_m)
        self.world.step(action)
        self.steps += 1
        self.forces.add(self.world.last_contacts)
        if self.observer is not None:
            self.observer()
        if self.raise_on_protective_stop and self.world.protective_stop:
            event = self.world.protective_stop_event
            raise ProtectiveStopped(f"protective stop after {self.steps} steps: {event.to_dict() if event else ''}")

    def move(self, target: np.ndarray, width_m: float | None = None, tolerance_m: float = 0.003,
             tolerance_rad: float = 0.03, max_steps: int = 150, speed_scale: float = 1.0) -> bool:
        """Servo until the measured TCP is within tolerance of target (or max_steps pass)."""
        for _ in range(max_steps):
            self.step(target, width_m, speed_scale)
            measured = self.world.robot.tcp_matrix()
            error = invert(measured) @ target
            if (np.linalg.norm(error[:3, 3]) < tolerance_m
                    and np.linalg.norm(Rotation.from_matrix(error[:3, :3]).as_rotvec()) < tolerance_rad
                    and abs(self.world.robot.target_gripper_width_m() - self.width_m) < 1e-6):
                return True
        return False

    def gripper(self, width_m: float, settle_steps: int = 6) -> None:
        """Change the gripper width in place, then let the fingers settle."""
        hold = self.commanded()
        while abs(self.world.robot.target_gripper_width_m() - width_m) > 1e-6:
            self.step(hold, width_m)
        for _ in range(settle_steps):
            self.step(hold, width_m)

    def hold(self, steps: int) -> None:
        for _ in range(steps):
            self.step(None)


def grip_force_n(world: SimWorld, body: int, extra_mass_kg: float = 0.0, safety: float = GRIP_SAFETY) -> float:
    """Per-finger force that holds `body` (+ extra_mass_kg it carries; privileged: true mass and friction)."""
    dynamics = p.getDynamicsInfo(body, -1, physicsClientId=world.client)
    mass_kg, friction = dynamics[0] + extra_mass_kg, dynamics[1]
    pad_friction = world.config.sensors.gelsight_mini.friction
    weight_n = mass_kg * world.config.sensors.world.gravity_m_s2
    return float(np.clip(safety * weight_n / (2 * friction * pad_friction), *GRIP_FORCE_RANGE_N))


def squeeze_width_m(object_width_m: float, world: SimWorld, force_n: float = GRIP_FORCE_N) -> float:
    """Commanded width that squeezes an object of this width with ~force_n per finger (compliant drive)."""
    gripper = world.config.robot.gripper
    return float(max(gripper.width_min_m, object_width_m - 2.0 * force_n / gripper.finger_stiffness_n_m))


def pick(servo: Servo, position_m: np.ndarray, yaw: float, object_width_m: float, grasp_z_m: float,
         lift_z_m: float, force_n: float = GRIP_FORCE_N, approach_m: float = 0.06) -> None:
    """Top-down pick: rise, travel at lift height, descend open, squeeze, lift straight up."""
    travel(servo, position_m, lift_z_m, yaw)
    above = down_pose(np.array([position_m[0], position_m[1], grasp_z_m + approach_m]), yaw)
    servo.move(above, OPEN_WIDTH_M)
    servo.move(down_pose(np.array([position_m[0], position_m[1], grasp_z_m]), yaw), OPEN_WIDTH_M,
               tolerance_m=0.002)
    servo.gripper(squeeze_width_m(object_width_m, servo.world, force_n))
    servo.move(down_pose(np.array([position_m[0], position_m[1], lift_z_m]), yaw), tolerance_m=0.01)


def travel(servo: Servo, position_m: np.ndarray, transit_z_m: float, yaw: float) -> None:
    """Rise vertically to transit height, then move across at that height (never sweep low obstacles)."""
    here = servo.world.robot.tcp_matrix()[:3, 3]
    if here[2] < transit_z_m - 0.01:
        servo.move(down_pose(np.array([here[0], here[1], transit_z_m]), yaw), tolerance_m=0.01, tolerance_rad=0.1)
    servo.move(down_pose(np.array([position_m[0], position_m[1], transit_z_m]), yaw), tolerance_m=0.008)


def release_and_retreat(servo: Servo, up_m: float = 0.08) -> None:
    servo.gripper(OPEN_WIDTH_M, settle_steps=4)
    retreat = servo.commanded()
    retreat[2, 3] += up_m
    servo.move(retreat, tolerance_m=0.01, max_steps=30)


def object_grasp_z_m(position_m: np.ndarray, height_m: float) -> float:
    """TCP height for a top-down grasp: pads centred on the object, fingertips clear of the table."""
    finger_below_tcp_m = 0.015
    return float(max(position_m[2] + 0.1 * height_m, finger_below_tcp_m + 0.004))


# ---- the four scripts ---------------------------------------------------------------------------------
def solve_os(task: Task, servo: Servo) -> None:
    state = task.privileged_state()
    block, size = state["block_position_m"], state["block_size_m"]
    yaw = wrap_symmetric(yaw_rad(state["block_quat_xyzw"]), np.pi / 2)
    platform_top = state["platform_position_m"][2] + state["platform_size_m"][2] / 2
    transit_z = platform_top + size[2] + 0.06
    pick(servo, block, yaw, float(size[1]), object_grasp_z_m(block, size[2]), transit_z,
         grip_force_n(servo.world, task.block.body_id, safety=GENTLE_GRIP_SAFETY))
    # Keep the grasp offset: the block sits where it was pinched, not necessarily centred on the TCP.
    offset_z = task.privileged_state()["block_position_m"][2] - servo.world.robot.tcp_matrix()[2, 3]
    target = state["platform_position_m"].copy()
    travel(servo, target, transit_z, yaw)
    place_z = platform_top + size[2] / 2 + 0.004 - offset_z
    servo.move(down_pose(np.array([target[0], target[1], place_z]), yaw), tolerance_m=0.003, speed_scale=0.5)
    release_and_retreat(servo)


def solve_op(task: Task, servo: Servo) -> None:
    world = task.world
    box = task.box
    handle = box.handle_pose(world)
    base = box.base_pose(world)
    box_yaw = float(np.arctan2(base[1, 0], base[0, 0]))
    grasp = down_pose(handle[:3, 3] + np.array([0, 0, 0.004]), box_yaw)
    above = grasp.copy()
    above[2, 3] += 0.06
    servo.move(above, OPEN_WIDTH_M)
    servo.move(grasp, OPEN_WIDTH_M, tolerance_m=0.002)
    servo.gripper(squeeze_width_m(box.spec.handle_size_m[1], world))
    # Follow the handle's arc about the hinge: the grip turns about the pinch axis with the lid.
    hinge = box.hinge_pose(world)
    axis = np.asarray(p.getJointInfo(box.body_id, box.lid_joint, physicsClientId=world.client)[13])
    grip_in_hinge = invert(hinge) @ servo.commanded()
    # The compliant pinch lets the lid lag the commanded arc a little: command beyond the goal and stop once
    # the lid itself is far enough open (its hinge friction then holds it there).
    goal_rad = task.config.success.lid_open_rad + 0.15
    angle = box.lid_angle_rad(world)
    rotation = np.eye(4)
    while box.lid_angle_rad(world) < goal_rad and angle < goal_rad + 0.5:
        angle += 0.02 if angle < 0.8 else 0.01   # slower where the wrist turns past ~45 deg
        rotation[:3, :3] = Rotation.from_rotvec(axis * angle).as_matrix()
        servo.step(hinge @ rotation @ grip_in_hinge)
    # Release, back off along the tool axis (away from the handle), then come up and about.
    servo.gripper(OPEN_WIDTH_M, settle_steps=3)
    back = servo.commanded() @ _translation(np.array([0.0, 0.0, -0.06]))
    servo.move(back, tolerance_m=0.01, max_steps=30)
    up = down_pose(back[:3, 3] + np.array([-0.05, 0.0, 0.05]), 0.0)
    servo.move(up, tolerance_m=0.01, tolerance_rad=0.1)
    state = task.privileged_state()
    obj, size = state["object_position_m"], state["object_size_m"]
    yaw = wrap_symmetric(yaw_rad(state["object_quat_xyzw"]), np.pi / 2)
    rim_z = state["box_position_m"][2] + state["box_inner_high_m"][2]
    # Travel above the opened lid (standing up to a lid length over the rim), never through it.
    transit_z = rim_z + box.spec.outer_size_m[0] + size[2] + 0.02
    servo.move(down_pose(np.array([obj[0], obj[1], transit_z]), yaw), tolerance_m=0.01)
    pick(servo, obj, yaw, float(size[1]), object_grasp_z_m(obj, size[2]), transit_z,
         grip_force_n(world, task.object.body_id))
    offset_z = task.privileged_state()["object_position_m"][2] - world.robot.tcp_matrix()[2, 3]
    # Aim a little behind the cavity's centre, away from the opened lid standing over the front wall.
    centre_local = (state["box_inner_low_m"] + state["box_inner_high_m"]) / 2 + np.array([0.01, 0.0, 0.0])
    centre = box.base_pose(world) @ np.append(centre_local, 1.0)
    travel(servo, centre, transit_z, box_yaw)
    floor_z = state["box_position_m"][2] + state["box_inner_low_m"][2]
    servo.move(down_pose(np.array([centre[0], centre[1], floor_z + size[2] / 2 + 0.01 - offset_z]), box_yaw),
               tolerance_m=0.004, speed_scale=0.5)
    release_and_retreat(servo)


# CP pull: the pads pinch the 60 mm stem a little towards the panel, so that the rigid fingers (22 mm along
# the stem) clear both the panel (16 mm) and the cap (22 mm). A finger that touches the cap, even at a few
# mm/s, spikes to 40-60 N in one substep (rigid-rigid contact): the pull must go through the gel alone.
CP_STEM_INSET_M = 0.003
CP_PULL_BEYOND_M = 0.02           # pull this far past the success opening (the drawer coasts back a little)
# The gel pinch creeps along the stem faster the faster it pulls (measured at seeds 0-1: 1 mm of slip over
# 12 cm at 0.8 mm/step, 4-11 mm at 1.2 mm/step): speed (fraction of the 10 mm step) falls with the slip.
CP_PULL_SPEED = (0.05, 0.14)      # at regrasp slip, at no slip
CP_REGRASP_SLIP_M = 0.006         # re-pinch before the finger edge gets near the cap
CP_REGRASP_WIDTH_M = 0.032        # open just enough to slide along the 20 mm stem


def _pinch_stem(servo: Servo, cabinet: DrawerCabinet, yaw: float, approach_m: float) -> np.ndarray:
    """Descend onto the drawer's stem, pinch it; the measured TCP pose in the handle frame once pinched."""
    world = servo.world
    handle = cabinet.handle_pose(world)
    grasp = handle @ _translation(np.array([CP_STEM_INSET_M, 0.0, 0.0]))
    grasp[:3, :3] = down_pose(np.zeros(3), yaw)[:3, :3]
    width = servo.width_m
    if approach_m > 0:
        above = grasp.copy()
        above[2, 3] += approach_m
        servo.move(above, width)
    # The last centimetres slowly: the fingers pass 16 mm from the drawer front.
    servo.move(grasp, width, tolerance_m=0.0015, speed_scale=0.3)
    servo.gripper(squeeze_width_m(cabinet.spec.handle_size_m[1], world))
    return invert(cabinet.handle_pose(world)) @ world.robot.tcp_matrix()


def pull_drawer(task: Task, servo: Servo, opening_m: float) -> None:
    """Pull the drawer out to opening_m through a pad pinch on the stem, never through the fingers on the cap."""
    world = servo.world
    cabinet = task.cabinet
    base = cabinet.base_pose(world)
    yaw = float(np.arctan2(base[1, 0], base[0, 0]))
    servo.width_m = OPEN_WIDTH_M
    grasp_in_handle = _pinch_stem(servo, cabinet, yaw, approach_m=0.06)
    ahead = _translation(np.array([-0.02, 0.0, 0.0]))   # the handle frame's -x is the drawer's way out
    while cabinet.opening_m(world) < opening_m:
        handle = cabinet.handle_pose(world)
        slip_m = grasp_in_handle[0, 3] - (invert(handle) @ world.robot.tcp_matrix())[0, 3]
        if slip_m > CP_REGRASP_SLIP_M:
            servo.gripper(CP_REGRASP_WIDTH_M, settle_steps=2)
            grasp_in_handle = _pinch_stem(servo, cabinet, yaw, approach_m=0.0)
            continue
        fraction = float(np.clip(slip_m / CP_REGRASP_SLIP_M, 0.0, 1.0))
        speed = CP_PULL_SPEED[1] + fraction * (CP_PULL_SPEED[0] - CP_PULL_SPEED[1])
        servo.step(handle @ grasp_in_handle @ ahead, speed_scale=speed)


def solve_cp(task: Task, servo: Servo) -> None:
    world = task.world
    cabinet = task.cabinet
    base = cabinet.base_pose(world)
    cab_yaw = float(np.arctan2(base[1, 0], base[0, 0]))
    pull_drawer(task, servo, task.config.success.drawer_open_m + CP_PULL_BEYOND_M)
    servo.gripper(OPEN_WIDTH_M, settle_steps=3)
    up = servo.commanded()
    up[2, 3] += 0.08
    servo.move(up, tolerance_m=0.01, max_steps=30)
    state = task.privileged_state()
    obj, size = state["object_position_m"], state["object_size_m"]
    yaw = wrap_symmetric(yaw_rad(state["object_quat_xyzw"]), np.pi / 2)
    top_z = base[2, 3] + cabinet.spec.outer_size_m[2]
    transit_z = top_z + size[2] + 0.05
    pick(servo, obj, yaw, float(size[1]), object_grasp_z_m(obj, size[2]), transit_z,
         grip_force_n(world, task.object.body_id))
    offset_z = task.privileged_state()["object_position_m"][2] - world.robot.tcp_matrix()[2, 3]
    # Target: the middle of the part of the drawer that is out of the carcass.
    state = task.privileged_state()
    drawer = pose_to_matrix(state["drawer_position_m"], state["drawer_quat_xyzw"])
    low, high = state["drawer_inner_low_m"], state["drawer_inner_high_m"]
    # The carcass front face, in the drawer frame (which has moved out by the opening along cabinet -x).
    front_face_x = -cabinet.spec.outer_size_m[0] / 2 + state["drawer_opening_m"]
    x_local = (low[0] + front_face_x) / 2
    target = drawer @ np.array([x_local, (low[1] + high[1]) / 2, 0.0, 1.0])
    travel(servo, target, transit_z, cab_yaw)
    floor_z = drawer[2, 3] + low[2]
    servo.move(down_pose(np.array([target[0], target[1], floor_z + size[2] / 2 + 0.01 - offset_z]), cab_yaw),
               tolerance_m=0.004, speed_scale=0.5)
    release_and_retreat(servo)


# PB pour: a tilt about the pinch axis past 90 deg puts the wrist below the TCP (by ~0.23 m x sin(tilt - 90 deg)).
# At 2.0 rad with the mouth 4 cm over the rim wrist_2_link struck the table at 280-1140 N; at 1.7 rad with the
# mouth 6 cm over the rim the wrist links stay >= 3.6 cm above it (AABB, seeds 4-13) and the ball still pours.
PB_TILT_RAD = 1.7
PB_MOUTH_ABOVE_RIM_M = 0.06
PB_GRIP_EXTRA_N = 1.0   # per finger: holds the cup against turning in the pinch as it tilts


def solve_pb(task: Task, servo: Servo) -> None:
    world = task.world
    state = task.privileged_state()
    cup = state["cup_position_m"]
    outer_r, height = state["cup_outer_radius_m"], state["cup_height_m"]
    yaw = wrap_symmetric(yaw_rad(state["cup_quat_xyzw"]), 2 * np.pi / task.cup.spec.segments)
    grasp_z = cup[2] + 0.6 * height
    bowl, rim_z = state["bowl_position_m"], state["bowl_rim_z_m"]
    lift_z = rim_z + 0.6 * height + 0.06
    # The cup carries the ball (its true mass); PB_GRIP_EXTRA_N holds the cup against turning as it tilts.
    ball_kg = p.getDynamicsInfo(task.cup.ball_id, -1, physicsClientId=world.client)[0]
    force_n = grip_force_n(world, task.cup.cup_id, ball_kg, GENTLE_GRIP_SAFETY) + PB_GRIP_EXTRA_N
    pick(servo, cup, yaw, 2 * outer_r, grasp_z, lift_z, force_n)
    # Where the cup mouth is relative to the TCP: pour so that the mouth ends up over the bowl centre.
    tcp = world.robot.tcp_matrix()
    cup_now = task.cup.pose(world)
    mouth_in_tcp = invert(tcp) @ cup_now @ np.array([0.0, 0.0, height, 1.0])
    tilt = np.eye(4)
    tilt[:3, :3] = Rotation.from_euler("y", -PB_TILT_RAD).as_matrix()  # about the pinch axis; mouth swings to +x
    tilted = tcp @ tilt
    mouth_world = tilted[:3, :3] @ mouth_in_tcp[:3]
    pour_mouth = np.array([bowl[0], bowl[1], rim_z + PB_MOUTH_ABOVE_RIM_M])
    pour = tilted.copy()
    pour[:3, 3] = pour_mouth - mouth_world
    pre = tcp.copy()
    pre[:3, 3] = [pour[0, 3], pour[1, 3], max(lift_z, pour[2, 3])]
    servo.move(pre, tolerance_m=0.006)
    servo.move(pour, tolerance_m=0.006, tolerance_rad=0.05, max_steps=80, speed_scale=0.8)
    for _ in range(60):
        servo.step(pour)
        if task.success():
            return


SOLVERS = {"OS": solve_os, "OP": solve_op, "CP": solve_cp, "PB": solve_pb}


def _translation(offset_m: np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, 3] = offset_m
    return transform


@dataclass
class ReferenceResult:
    task: str
    seed: int
    success: bool                       # the task predicate held and no protective stop tripped
    steps: int
    error: str = ""
    protective_stop: dict | None = None          # ProtectiveStopEvent.to_dict() when the stop tripped
    forces: ForceStatistics | None = None        # whole-hand contact forces over the episode

    @property
    def mean_hand_force_n(self) -> float:
        return self.forces.mean_hand_force_n if self.forces is not None else 0.0

    @property
    def max_hand_force_n(self) -> float:
        return self.forces.max_hand_force_n if self.forces is not None else 0.0

    @property
    def max_environment_force_n(self) -> float:
        return self.forces.max_environment_force_n if self.forces is not None else 0.0


def run_reference(world: SimWorld, task_name: str, seed: int, settle_steps: int = 20,
                  observer: Callable[[Task], None] | None = None) -> ReferenceResult:
    """Reset `world` to (task, seed), run the task's reference script, judge success.

    Success counts if the task's predicate holds at any step after the script (or during the pour)
    within the task's max_steps, and the protective stop never tripped (a stop ends the episode)."""
    world.reset(task=task_name, seed=seed)
    task = world.task
    servo = Servo(world, task.max_steps, observer=None if observer is None else (lambda: observer(task)),
                  raise_on_protective_stop=True)
    error = ""
    try:
        SOLVERS[task_name](task, servo)
        for _ in range(settle_steps):
            if task.success():
                break
            servo.step(None)
    except (BudgetExceeded, ProtectiveStopped) as exc:
        error = str(exc)
    event = world.protective_stop_event
    stop = event.to_dict() if event is not None else None
    return ReferenceResult(task_name, seed, bool(task.success()) and stop is None, servo.steps, error, stop,
                           servo.forces)
