"""Whole-hand contact accounting and the protective stop (sim_bridge/contacts.py, SimWorld.step_physics)."""

import numpy as np
import pybullet as p
import pytest

from sim_bridge.config import ConfigError
from sim_bridge.contacts import ProtectiveStopLimits, load_protective_stop_limits
from sim_bridge.transforms import tcp_down_rotation
from sim_bridge.world import SimWorld


@pytest.fixture(scope="module")
def world():
    with SimWorld(seed=0) as sim:
        yield sim


def _place_tcp(world: SimWorld, position: list[float]) -> None:
    target = np.eye(4)
    target[:3, :3] = tcp_down_rotation(0.0)
    target[:3, 3] = position
    q, error_m = world.robot.move_tcp_to(target)
    assert error_m < 1e-3
    world.robot.reset(q, world.config.robot.gripper.width_max_m)
    world.clear_protective_stop()


def test_fingertip_pushed_into_the_table_is_measured_and_trips_the_stop(world):
    world.reset(seed=0)
    # Fingertips ~1 cm above the table top (z = 0): TCP 15 mm above the tips.
    _place_tcp(world, [0.45, 0.0, 0.025])
    limit_n = world.protective_stop_limits.max_environment_force_n
    assert limit_n == pytest.approx(150.0)  # the configured default
    for _ in range(20):
        result = world.step(np.array([0, 0, 0.01, 0, 0, 0, 0]))  # tool z points down: +az pushes down
        if result.protective_stop:
            break
    assert result.protective_stop and world.protective_stop
    event = world.protective_stop_event
    assert event.reason == "environment_force" and event.force_n > limit_n
    assert event.link is not None and "finger" in event.link
    assert result.contacts.max_environment_force_n >= event.force_n  # the step's accounting has the peak
    assert result.contacts.max_hand_object_force_n == 0.0  # the table is environment, not an object
    # Latched: commands are no longer executed, the arm holds.
    z_before = world.robot.tcp_matrix()[2, 3]
    for _ in range(5):
        held = world.step(np.array([0, 0, 0.01, 0, 0, 0, 0]))
        assert held.protective_stop and not held.executed_action.any()
    assert world.robot.tcp_matrix()[2, 3] == pytest.approx(z_before, abs=1e-3)
    world.reset(seed=0)
    assert not world.protective_stop


def test_finger_only_contact_is_unsensed_not_pad_force(world):
    world.reset(seed=0)
    # A free block under the left fingertip only (gripper open: the fingers are ~9 cm apart).
    left_tip_y = float(world.robot.link_pose("left_finger")[0][1])
    block = world.add_box([0.03, 0.02, 0.03], [0.45, left_tip_y, 0.015], mass_kg=0.2)
    world.task_bodies.append(block)
    _place_tcp(world, [0.45, 0.0, 0.03 + 0.015 + 0.004])  # tips 4 mm above the block's top
    unsensed, pad = [], []
    for _ in range(4):
        result = world.step(np.array([0, 0, 0.003, 0, 0, 0, 0]))
        unsensed.append(result.contacts.max_unsensed_force_n)
        pad.append(result.contacts.max_pad_force_n)
    assert max(unsensed) > 1.0
    assert max(pad) == 0.0
    assert all(r.normal_force_n == 0.0 for r in world.read_tactile())  # the GelSight sees none of it
    assert "finger" in result.contacts.unsensed_link


def test_crush_limit_stops_the_squeeze_and_the_finger_force_stops_growing():
    limits = ProtectiveStopLimits(max_environment_force_n=150.0, max_hand_object_force_n=8.0)
    with SimWorld(seed=0, protective_stop=limits) as world:
        world.reset(seed=0)
        tcp = world.robot.tcp_matrix()[:3, 3]
        block = world.add_box([0.04, 0.04, 0.04], [tcp[0], tcp[1], 0.02], mass_kg=0.2)
        world.task_bodies.append(block)
        _place_tcp(world, [tcp[0], tcp[1], 0.02])
        for _ in range(30):
            result = world.step(np.array([0, 0, 0, 0, 0, 0, -0.005]))
            if result.protective_stop:
                break
        assert world.protective_stop_event.reason == "hand_object_force"
        assert world.protective_stop_event.force_n > 8.0
        at_stop = sum(r.normal_force_n for r in world.read_tactile())
        for _ in range(10):
            world.step(np.array([0, 0, 0, 0, 0, 0, -0.005]))  # keeps asking to close: not executed
        after = sum(r.normal_force_n for r in world.read_tactile())
        assert after <= at_stop * 1.05 + 0.05
        assert after > 0.5  # still holding, not released


def test_pad_force_splits_into_normal_and_shear(world):
    world.reset(seed=0)
    tcp = world.robot.tcp_matrix()[:3, 3]
    block = world.add_box([0.04, 0.04, 0.04], [tcp[0], tcp[1], tcp[2]], mass_kg=0.0)
    world.task_bodies.append(block)
    for _ in range(12):
        world.step(np.array([0, 0, 0, 0, 0, 0, -0.005]))
    squeezed = world.hold().contacts
    for _ in range(4):  # drag the pads along the static block: shear appears
        result = world.step(np.array([0, 0, -0.004, 0, 0, 0, 0]))
    # A static (mass 0) block is environment: the pads' contact with it is not hand-object force.
    assert squeezed.max_pad_force_n == 0.0 and squeezed.max_environment_force_n > 1.0
    world.reset(seed=0)
    block = world.add_box([0.04, 0.04, 0.04], [tcp[0], tcp[1], 0.02], mass_kg=0.2)
    world.task_bodies.append(block)
    _place_tcp(world, [tcp[0], tcp[1], 0.02])
    for _ in range(11):  # 85 mm -> 30 mm commanded: ~3 N per finger into the 40 mm block
        world.step(np.array([0, 0, 0, 0, 0, 0, -0.005]))
    for _ in range(4):
        result = world.hold()
    contacts = result.contacts
    assert contacts.max_pad_force_n > 1.0 and contacts.max_unsensed_force_n == 0.0
    assert contacts.max_pad_normal_force_n == pytest.approx(contacts.max_pad_force_n, rel=0.2)
    assert contacts.max_pad_shear_force_n < contacts.max_pad_normal_force_n
    normal = sum(r.normal_force_n for r in world.read_tactile())
    assert normal == pytest.approx(contacts.max_pad_normal_force_n, rel=0.2)


def test_protective_stop_limits_load_and_reject_bad_values(tmp_path):
    assert load_protective_stop_limits() == ProtectiveStopLimits(150.0, 40.0, 1)
    (tmp_path / "safety.yaml").write_text("protective_stop: {max_environment_force_n: -1}\n")
    with pytest.raises(ConfigError, match="max_environment_force_n"):
        load_protective_stop_limits(tmp_path)
    (tmp_path / "safety.yaml").write_text("protective_stop: {max_env_force: 10}\n")
    with pytest.raises(ConfigError, match="unknown"):
        load_protective_stop_limits(tmp_path)


def test_movable_and_fixed_links_are_classified(world):
    from sim_bridge import objects

    world.reset(seed=0)
    cabinet = objects.add_drawer_cabinet(world, objects.CabinetSpec(), (0.65, 0.0))
    monitor = world.contact_monitor
    assert not monitor.is_movable(world.table_id, -1)
    assert not monitor.is_movable(cabinet.body_id, -1)            # the carcass is fixed
    assert monitor.is_movable(cabinet.body_id, cabinet.drawer_link)   # behind the prismatic joint
    assert monitor.is_movable(cabinet.body_id, cabinet.handle_link)   # fixed to the drawer
    assert p.getNumJoints(cabinet.body_id, physicsClientId=world.client) == 2


def test_sim_cell_command_path_latches_and_reports_the_stop(world):
    # The sim graph's command path (SimCellCore + the latch sim_robot_node keeps): a twist driving the
    # fingertips into the table trips the world's stop; the latch then holds every command and reports it.
    from vtdp_ros.graph.cell import SimCellCore
    from vtdp_ros.graph.config import load_safety
    from vtdp_ros.graph.safety import ProtectiveStopLatch

    world.reset(seed=0)
    _place_tcp(world, [0.45, 0.0, 0.025])
    core = SimCellCore(world, load_safety(), "lockstep")
    latch = ProtectiveStopLatch()
    down_tool0 = np.array([0.0, 0.0, 0.15])  # tool0 z points down: 0.15 m/s into the table
    for _ in range(20):
        linear, angular = latch.hold_if_latched(down_tool0, np.zeros(3))
        core.step_command(linear, angular)
        event = world.protective_stop_event
        if latch.update(None if event is None else event.to_dict()):
            break
    assert latch.latched and latch.event["reason"] == "environment_force"
    name, level, message, values = latch.diagnostic_status()
    assert name == "protective_stop" and level == "error" and "PROTECTIVE STOP" in message
    assert float(values["force_n"]) > 150.0
    linear, angular = latch.hold_if_latched(down_tool0, np.zeros(3))
    assert not linear.any() and not angular.any()
    z_before = world.robot.tcp_matrix()[2, 3]
    report = core.step_command(down_tool0, np.zeros(3))  # even a command that bypassed the latch: the world holds
    assert not np.asarray(report.executed).any()
    assert world.robot.tcp_matrix()[2, 3] == pytest.approx(z_before, abs=1e-3)
    core.reset(None, 0)
    latch.reset()
    assert not world.protective_stop and not latch.latched


def test_protective_stop_window_checks_the_moving_mean(tmp_path):
    from sim_bridge.contacts import SubstepContacts, check_protective_stop, windowed_mean

    (tmp_path / "safety.yaml").write_text("protective_stop: {window_substeps: 3}\n")
    limits = load_protective_stop_limits(tmp_path)
    assert limits.window_substeps == 3 and limits.max_hand_object_force_n == 40.0
    spike = [SubstepContacts(pad_force_n=5.0), SubstepContacts(pad_force_n=5.0), SubstepContacts(pad_force_n=60.0)]
    assert check_protective_stop(spike[-1], limits, 0.0).reason == "hand_object_force"  # one substep alone trips
    assert check_protective_stop(windowed_mean(spike), limits, 0.0) is None  # mean 23.3 N: no stop
    (tmp_path / "safety.yaml").write_text("protective_stop: {window_substeps: 1.5}\n")
    with pytest.raises(ConfigError, match="window_substeps"):
        load_protective_stop_limits(tmp_path)
