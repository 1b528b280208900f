"""Success and sub-goal predicates: true on a constructed success state, false on a near miss.

Pure checks edit a real privileged state dict (the predicates are functions of that dict); the
`*_in_sim` checks build the state physically (teleported objects, set joints) and let it settle.
"""

import copy

import numpy as np
import pybullet as p
import pytest
from scipy.spatial.transform import Rotation

from sim_bridge import objects
from sim_bridge.tasks.cabinet_place import cp_success, drawer_open, object_inside_drawer
from sim_bridge.tasks.cabinet_place import object_lifted as cp_object_lifted
from sim_bridge.tasks.object_stack import block_above_platform, block_lifted, block_on_platform, os_success
from sim_bridge.tasks.open_place import lid_open, object_inside_box, op_success
from sim_bridge.tasks.pour_ball import ball_in_bowl, ball_in_cup, cup_above_bowl, cup_lifted, pb_success
from sim_bridge.transforms import pose_to_matrix
from sim_bridge.world import SimWorld

UPRIGHT = np.array([0.0, 0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def world():
    with SimWorld(seed=0) as sim:
        yield sim


@pytest.fixture(scope="module")
def initial(world):
    """One initial privileged state and success config per task."""
    out = {}
    for name in ("OS", "OP", "CP", "PB"):
        world.reset(task=name, seed=0)
        out[name] = (world.task.privileged_state(), world.task.config.success)
    return out


def edited(state, **changes):
    new = copy.deepcopy(state)
    new.update({k: (np.asarray(v, float) if isinstance(v, (list, tuple)) else v) for k, v in changes.items()})
    return new


def in_frame(position, quat, local):
    return pose_to_matrix(np.asarray(position), np.asarray(quat)) @ np.append(local, 1.0)


def tilted(angle_rad):
    return Rotation.from_euler("x", angle_rad).as_quat()


# ---- OS -------------------------------------------------------------------------------------------
def os_stacked(state):
    top = state["platform_position_m"][2] + state["platform_size_m"][2] / 2
    position = np.array([*state["platform_position_m"][:2], top + state["block_size_m"][2] / 2])
    return edited(state, block_position_m=position, block_quat_xyzw=UPRIGHT, block_speed_m_s=0.0,
                  block_touched=False, block_grasped=False)


def test_os_success_state_and_near_misses(initial):
    state, s = initial["OS"]
    good = os_stacked(state)
    assert block_above_platform(good, s) and block_on_platform(good, s) and os_success(good, s)
    assert not os_success(state, s)                                              # initial scene
    hover = edited(good, block_position_m=good["block_position_m"] + [0, 0, 2 * s.z_tolerance_m])
    assert block_above_platform(hover, s) and not block_on_platform(hover, s) and not os_success(hover, s)
    edge = in_frame(state["platform_position_m"], state["platform_quat_xyzw"],
                    [state["platform_size_m"][0] / 2 + 0.005, 0, state["platform_size_m"][2] / 2
                     + state["block_size_m"][2] / 2 - state["platform_position_m"][2]])
    off = edited(good, block_position_m=edge[:3])
    assert not block_above_platform(off, s) and not os_success(off, s)           # 5 mm past the edge
    assert not os_success(edited(good, block_touched=True), s)                   # still held
    assert not os_success(edited(good, block_speed_m_s=2 * s.rest_speed_m_s), s)  # still moving
    assert not os_success(edited(good, block_quat_xyzw=tilted(s.max_tilt_rad + 0.1)), s)


def test_os_block_lifted(initial):
    state, s = initial["OS"]
    half = state["block_size_m"][2] / 2
    up = edited(state, block_position_m=state["block_position_m"] * [1, 1, 0] + [0, 0, half + s.lift_height_m + 0.002],
                block_grasped=True)
    assert block_lifted(up, s)
    low = edited(up, block_position_m=up["block_position_m"] - [0, 0, 0.004])
    assert not block_lifted(low, s)                                              # 2 mm short of the height
    assert not block_lifted(edited(up, block_grasped=False), s)                  # flying, not held


# ---- OP -------------------------------------------------------------------------------------------
def op_placed(state):
    centre = (state["box_inner_low_m"] + state["box_inner_high_m"]) / 2
    centre[2] = state["box_inner_low_m"][2] + state["object_size_m"][2] / 2
    position = in_frame(state["box_position_m"], state["box_quat_xyzw"], centre)[:3]
    return edited(state, object_position_m=position, object_quat_xyzw=state["box_quat_xyzw"], object_speed_m_s=0.0,
                  object_touched=False, object_grasped=False, lid_angle_rad=1.4)


def test_op_success_state_and_near_misses(initial):
    state, s = initial["OP"]
    good = op_placed(state)
    assert lid_open(good, s) and object_inside_box(good, s) and op_success(good, s)
    assert not op_success(state, s)
    assert not lid_open(edited(good, lid_angle_rad=s.lid_open_rad - 0.05), s)
    assert not op_success(edited(good, lid_angle_rad=s.lid_open_rad - 0.05), s)
    outside_local = np.array([0.0, state["box_inner_high_m"][1] + 0.012, state["box_inner_low_m"][2] + 0.02])
    outside = in_frame(state["box_position_m"], state["box_quat_xyzw"], outside_local)[:3]
    assert not object_inside_box(edited(good, object_position_m=outside), s)     # just beyond the side wall
    above_local = np.array([0.0, 0.0, state["box_inner_high_m"][2] + 0.02])
    above = in_frame(state["box_position_m"], state["box_quat_xyzw"], above_local)[:3]
    assert not object_inside_box(edited(good, object_position_m=above), s)       # above the rim, not in
    assert not op_success(edited(good, object_touched=True), s)


# ---- CP -------------------------------------------------------------------------------------------
def cp_state_with_opening(state, opening_m):
    """Move the drawer frame out by opening_m along the cabinet's -x."""
    cabinet_x = Rotation.from_quat(state["cabinet_quat_xyzw"]).as_matrix()[:, 0]
    drawer = state["cabinet_position_m"] - cabinet_x * opening_m
    return edited(state, drawer_position_m=drawer, drawer_quat_xyzw=state["cabinet_quat_xyzw"],
                  drawer_opening_m=opening_m)


def test_cp_success_state_and_near_misses(initial):
    state, s = initial["CP"]
    opened = cp_state_with_opening(state, 0.13)
    low = opened["drawer_inner_low_m"]
    local = np.array([low[0] + 0.04, 0.0, low[2] + opened["object_size_m"][2] / 2])
    inside = in_frame(opened["drawer_position_m"], opened["drawer_quat_xyzw"], local)[:3]
    good = edited(opened, object_position_m=inside, object_quat_xyzw=opened["drawer_quat_xyzw"], object_speed_m_s=0.0,
                  object_touched=False, object_grasped=False)
    assert drawer_open(good, s) and object_inside_drawer(good, s) and cp_success(good, s)
    assert not cp_success(state, s)
    assert not drawer_open(cp_state_with_opening(state, s.drawer_open_m - 0.01), s)   # 1 cm short
    front = np.array([low[0] - 0.015, 0.0, low[2]])                                 # just in front of the drawer
    outside = in_frame(opened["drawer_position_m"], opened["drawer_quat_xyzw"], front)[:3]
    assert not object_inside_drawer(edited(good, object_position_m=outside), s)
    assert not cp_success(edited(good, object_speed_m_s=0.5), s)


def test_cp_object_lifted(initial):
    state, s = initial["CP"]
    half = state["object_size_m"][2] / 2
    lifted_position = state["object_position_m"] * [1, 1, 0] + [0, 0, half + s.lift_height_m + 0.003]
    up = edited(state, object_position_m=lifted_position, object_grasped=True)
    assert cp_object_lifted(up, s)
    assert not cp_object_lifted(edited(up, object_position_m=up["object_position_m"] - [0, 0, 0.006]), s)


# ---- PB -------------------------------------------------------------------------------------------
def test_pb_cup_lifted_and_above_bowl(initial):
    state, s = initial["PB"]
    above_z = state["bowl_rim_z_m"] + s.above_bowl_clearance_m + 0.005
    over = edited(state, cup_position_m=[*state["bowl_position_m"][:2], above_z], cup_quat_xyzw=UPRIGHT,
                  cup_grasped=True)
    assert cup_lifted(over, s) and cup_above_bowl(over, s)
    assert not cup_above_bowl(edited(over, cup_position_m=over["cup_position_m"] - [0, 0, 0.01]), s)  # under rim
    beside = over["cup_position_m"] + [s.above_bowl_radius_m + 0.01, 0, 0]
    assert not cup_above_bowl(edited(over, cup_position_m=beside), s)
    assert not cup_lifted(edited(over, cup_grasped=False), s)
    assert not cup_lifted(edited(state, cup_grasped=True), s)                  # held but still on the table


def test_pb_ball_in_bowl_and_near_misses(initial):
    state, s = initial["PB"]
    assert ball_in_cup(state) and not ball_in_bowl(state, s)
    resting = state["bowl_position_m"] + [0.02, -0.01, 0.006 + state["ball_radius_m"]]
    good = edited(state, ball_position_m=resting, ball_speed_m_s=0.0, cup_touches_bowl=False)
    assert ball_in_bowl(good, s) and pb_success(good, s)
    outside = state["bowl_position_m"] + [state["bowl_inner_radius_m"] + 0.01, 0, state["ball_radius_m"]]
    assert not ball_in_bowl(edited(good, ball_position_m=outside), s)          # on the table beside the bowl
    assert not ball_in_bowl(edited(good, ball_speed_m_s=2 * s.ball_rest_speed_m_s), s)  # still rolling/bouncing
    in_cup = edited(good, cup_position_m=state["bowl_position_m"] + [0.02, -0.01, 0.001], cup_quat_xyzw=UPRIGHT)
    assert ball_in_cup(in_cup) and not pb_success(in_cup, s)                   # the cup was dropped in with it
    assert not pb_success(edited(good, cup_touches_bowl=True), s)


# ---- the same predicates on physically constructed states ------------------------------------------
def settle(world, steps=25):
    for _ in range(steps):
        world.hold()


def test_os_constructed_in_sim(world):
    world.reset(task="OS", seed=1)
    task = world.task
    top = task.platform.pose(world)[2, 3] + task.platform.size_m[2] / 2
    xy = task.platform.position(world)[:2]
    p.resetBasePositionAndOrientation(task.block.body_id, [*xy, top + task.block.size_m[2] / 2 + 0.001],
                                      [0, 0, 0, 1], physicsClientId=world.client)
    settle(world)
    assert task.success() and task.subgoals()["block_on_platform"]
    edge = task.platform.pose(world) @ np.array([task.platform.size_m[0] / 2 + 0.03, 0, 0, 1])
    p.resetBasePositionAndOrientation(task.block.body_id, [edge[0], edge[1], task.block.size_m[2] / 2],
                                      [0, 0, 0, 1], physicsClientId=world.client)
    settle(world)
    assert not task.success() and not task.subgoals()["block_on_platform"]      # next to the platform


def test_op_constructed_in_sim(world):
    world.reset(task="OP", seed=1)
    task = world.task
    low, high = task.box.inner_bounds_local_m()
    inside = task.box.base_pose(world) @ np.array([0.01, 0.0, low[2] + task.object.size_m[2] / 2 + 0.002, 1])
    objects.set_joint_position(world, task.box.body_id, task.box.lid_joint, 1.4)
    p.resetBasePositionAndOrientation(task.object.body_id, inside[:3], list(Rotation.from_matrix(
        task.box.base_pose(world)[:3, :3]).as_quat()), physicsClientId=world.client)
    settle(world)
    assert task.subgoals()["lid_open"] and task.subgoals()["object_inside"] and task.success()
    objects.set_joint_position(world, task.box.body_id, task.box.lid_joint, task.config.success.lid_open_rad - 0.1)
    settle(world, 5)
    assert not task.success()                                                    # lid not open far enough


def test_cp_constructed_in_sim(world):
    world.reset(task="CP", seed=1)
    task = world.task
    objects.set_joint_position(world, task.cabinet.body_id, task.cabinet.drawer_joint, 0.13)
    low, _ = task.cabinet.drawer_inner_bounds_local_m()
    drawer = task.cabinet.drawer_pose(world)
    inside = drawer @ np.array([low[0] + 0.04, 0.0, low[2] + task.object.size_m[2] / 2 + 0.002, 1])
    quat = list(Rotation.from_matrix(drawer[:3, :3]).as_quat())
    p.resetBasePositionAndOrientation(task.object.body_id, inside[:3], quat, physicsClientId=world.client)
    settle(world)
    goals = task.subgoals()
    assert goals["drawer_open"] and goals["object_inside"] and task.success()
    # Near miss: the drawer pulled out only 9 cm; the object on the table in front of it.
    world.reset(task="CP", seed=1)
    task = world.task
    objects.set_joint_position(world, task.cabinet.body_id, task.cabinet.drawer_joint, 0.09)
    drawer = task.cabinet.drawer_pose(world)
    front = drawer @ np.array([low[0] - 0.06, 0.0, task.object.size_m[2] / 2 - drawer[2, 3], 1])
    p.resetBasePositionAndOrientation(task.object.body_id, front[:3], quat, physicsClientId=world.client)
    settle(world)
    goals = task.subgoals()
    assert not goals["drawer_open"] and not goals["object_inside"] and not task.success()


def test_pb_constructed_in_sim(world):
    world.reset(task="PB", seed=1)
    task = world.task
    bowl = task.bowl.position(world)
    p.resetBasePositionAndOrientation(task.cup.ball_id, [bowl[0] + 0.02, bowl[1], 0.03], [0, 0, 0, 1],
                                      physicsClientId=world.client)
    settle(world, 40)
    assert task.subgoals()["ball_in_bowl"] and not task.subgoals()["ball_in_cup"] and task.success()
    outside = bowl + [0, task.bowl.spec.inner_radius_m + task.bowl.spec.wall_m + 0.03, 0]
    p.resetBasePositionAndOrientation(task.cup.ball_id, [outside[0], outside[1], 0.013], [0, 0, 0, 1],
                                      physicsClientId=world.client)
    p.resetBaseVelocity(task.cup.ball_id, [0, 0, 0], [0, 0, 0], physicsClientId=world.client)
    settle(world, 5)
    assert not task.subgoals()["ball_in_bowl"] and not task.success()          # ball spilled next to the bowl
