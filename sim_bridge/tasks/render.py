"""Scene figures of the tasks (README, VLM prompts): PyBullet TinyRenderer from a chosen vantage."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as p

from sim_bridge.world import SimWorld

# From the robot's right shoulder, elevated: sees the handles (they face the robot) and into open containers.
VIEWS = {
    "overview": {"eye_m": (0.12, -0.78, 0.62), "target_m": (0.50, 0.02, 0.04), "fov_deg": 48.0},
    "front": {"eye_m": (1.15, 0.0, 0.55), "target_m": (0.45, 0.0, 0.05), "fov_deg": 40.0},
}


def render_view(world: SimWorld, view: str = "overview", width: int = 960, height: int = 640) -> np.ndarray:
    """RGB (H, W, 3) uint8 image of the current scene from a named vantage, or "d415" for the cell camera."""
    if view == "d415":
        return world.camera.render_rgb_tiny(width, height)
    if view not in VIEWS:
        raise ValueError(f"view: unknown view {view!r} (expected one of {', '.join([*VIEWS, 'd415'])})")
    spec = VIEWS[view]
    matrix = p.computeViewMatrix(list(spec["eye_m"]), list(spec["target_m"]), [0, 0, 1])
    projection = p.computeProjectionMatrixFOV(spec["fov_deg"], width / height, 0.05, 5.0)
    image = p.getCameraImage(width, height, matrix, projection, renderer=p.ER_TINY_RENDERER,
                             lightDirection=[0.4, -0.6, 1.0], shadow=1, physicsClientId=world.client)
    return np.asarray(image[2], dtype=np.uint8).reshape(height, width, 4)[:, :, :3]


PLANNER_RENDER_SCALE = 2  # the D415 profile (424x240) doubled: the VLM gets more pixels than the depth stream has


def world_rgb(world: SimWorld) -> np.ndarray:
    """The world's current scene through the simulated D415 (textured TinyRenderer view), RGB uint8: the
    planner's image."""
    intrinsics = world.camera.intrinsics
    return render_view(world, "d415", intrinsics.width * PLANNER_RENDER_SCALE,
                       intrinsics.height * PLANNER_RENDER_SCALE)


def render_task(task_name: str, out_path: Path, seed: int = 0, view: str = "overview", width: int = 960,
                height: int = 640, caption: bool = True, solved: bool = False) -> Path:
    """Reset a fresh world to (task, seed) and write the scene as a PNG (with the instruction as caption).

    solved=True renders the end state of the privileged reference solution instead of the initial scene."""
    import cv2

    with SimWorld(seed=seed) as world:
        world.reset(task=task_name, seed=seed)
        if solved:
            from sim_bridge.tasks.reference import run_reference

            run_reference(world, task_name, seed)
        rgb = render_view(world, view, width, height)
        bgr = np.ascontiguousarray(rgb[:, :, ::-1])
        if caption:
            text = f"{task_name}: {world.task.instruction}" + (" (reference end state)" if solved else "")
            cv2.rectangle(bgr, (0, 0), (width, 34), (255, 255, 255), thickness=-1)
            cv2.putText(bgr, text, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (20, 20, 20), 2, cv2.LINE_AA)
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out_path), bgr):
        raise ValueError(f"out: could not write an image to {out_path}")
    return out_path
