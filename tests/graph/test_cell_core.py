"""SimCellCore with the real PyBullet cell (no ROS): the safety filter in the command path."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim_bridge.world import SimWorld
from vtdp_ros.graph.cell import SimCellCore
from vtdp_ros.graph.config import load_safety


@pytest.fixture(scope="module")
def world() -> SimWorld:
    with SimWorld(seed=0) as w:
        yield w


def _squeeze(world: SimWorld, limit_n: float, steps: int = 30) -> tuple[float, list[str]]:
    """Close the gripper on a fixed block between the pads; max pad normal force and the flags."""
    world.reset(seed=0)
    position, _ = world.robot.tcp_pose()
    world.task_bodies.append(world.add_box(np.array([0.03, 0.05, 0.03]), list(position), mass_kg=0.0))
    limits = dataclasses.replace(load_safety(), max_pad_normal_force_n=limit_n)
    core = SimCellCore(world, limits, "lockstep")
    core.set_gripper_target(0.0)  # squeeze as hard as the drive can
    peak, flags = 0.0, []
    for _ in range(steps):
        report = core.step_command(np.zeros(3), np.zeros(3))
        flags += report.flags
        peak = max(peak, *(r.normal_force_n for r in core.tactile()))
    return peak, flags


def test_contact_force_limit_stops_the_gripper_closing(world: SimWorld) -> None:
    free_peak, free_flags = _squeeze(world, limit_n=1e6)
    limited_peak, limited_flags = _squeeze(world, limit_n=6.0)
    assert not any(f.startswith("contact_limit") for f in free_flags)
    assert {"contact_limit_left", "contact_limit_right"} & set(limited_flags)
    assert free_peak > 12.0  # the compliant drive alone squeezes about twice as hard
    assert limited_peak < 6.0 + 1.5  # the limit plus at most one control step of force build-up


def test_stale_command_holds_in_realtime_mode(world: SimWorld) -> None:
    world.reset(seed=0)
    core = SimCellCore(world, load_safety(), "realtime")
    core.feed_realtime(np.array([0.0, 0.0, 0.1]), np.zeros(3), now_s=100.0)
    moving = core.step_realtime(now_s=100.05)
    assert moving.executed[2] == pytest.approx(0.1 * core.control_dt_s)
    held = core.step_realtime(now_s=100.0 + 2 * load_safety().stale_command_ms / 1000.0)
    assert "stale_command_hold" in held.flags and not held.executed[:6].any()


def test_velocity_bound_applies_to_twist_commands(world: SimWorld) -> None:
    world.reset(seed=0)
    core = SimCellCore(world, load_safety(), "lockstep")
    report = core.step_command(np.array([5.0, 0.0, 0.0]), np.zeros(3))  # 5 m/s requested
    assert "linear_speed" in report.flags
    assert np.linalg.norm(report.executed[:3]) <= load_safety().max_linear_speed_m_s * core.control_dt_s + 1e-9
