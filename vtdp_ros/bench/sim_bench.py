"""`vtdp bench sim`: physics rate, control step, camera and tactile cost, and the sensor-frame rate.

One sensor frame = one control step (IK + physics substeps) + one depth/RGB/cloud capture + both
tactile pads, the work the sim graph does per published camera frame.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from vtdp_ros import arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=arguments.positive_int, default=60, help="sensor frames to time")


def _timed(function, repeats: int) -> float:
    start = time.perf_counter()
    for _ in range(repeats):
        function()
    return (time.perf_counter() - start) / repeats


def run(args: argparse.Namespace) -> dict:
    frames = getattr(args, "frames", 60)
    from sim_bridge.world import SimWorld  # on use: `vtdp` parses its arguments without loading PyBullet

    with SimWorld(seed=0) as world:
        tcp = world.robot.tcp_matrix()[:3, 3]
        world.task_bodies.append(world.add_box([0.04, 0.04, 0.04], [tcp[0], tcp[1], 0.02], mass_kg=0.1))
        physics_s = _timed(lambda: world.step_physics(1), 2400)
        actions = [np.array([0.002 * np.sin(i / 5), 0.002 * np.cos(i / 5), 0, 0, 0, 0.01, 0]) for i in range(frames)]
        iterator = iter(actions * 3)
        control_s = _timed(lambda: world.step(next(iterator)), frames)
        camera_s = _timed(world.capture_camera, frames)
        tactile_s = _timed(world.read_tactile, frames)

        def sensor_frame() -> None:
            world.step(next(iterator))
            world.capture_camera()
            world.read_tactile()

        frame_s = _timed(sensor_frame, frames)
        profile = world.config.sensors.d415.profile
        return {
            "physics_steps_per_s": round(1.0 / physics_s, 1),
            "control_step_ms": round(control_s * 1e3, 3),
            "camera_ms": round(camera_s * 1e3, 3),
            "tactile_ms": round(tactile_s * 1e3, 3),
            "sensor_frame_hz": round(1.0 / frame_s, 2),
            "renderer": world.config.sensors.d415.renderer,
            "profile": f"{profile['width']}x{profile['height']}@{profile['fps']}",
            "taxels_per_pad": int(np.prod(world.config.sensors.gelsight_mini.taxel_grid)),
        }
