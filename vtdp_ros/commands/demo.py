"""`vtdp demo`: bring the simulated cell up, move, grasp a block gently, and write sensor figures."""

from __future__ import annotations

import argparse
import json

import numpy as np

from vtdp_ros import arguments


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("demo", help="simulated cell: commanded motion + tactile grasp, with figures")
    # a string default goes through `type` too, so the default folder is checked like a given one
    parser.add_argument("--out", type=arguments.output_dir, default="demo_out",
                        help="output folder for PNGs and JSON")
    parser.add_argument("--seed", type=arguments.seed, default=0)
    parser.set_defaults(func=run)


def _drive(world, action: list[float], steps: int) -> None:
    for _ in range(steps):
        world.step(np.asarray(action, dtype=float))


def run(args: argparse.Namespace) -> int:
    import cv2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from tqdm import tqdm

    from sim_bridge.world import SimWorld

    args.out.mkdir(parents=True, exist_ok=True)
    with SimWorld(seed=args.seed) as world:
        home = world.robot.tcp_matrix()[:3, 3]
        block_size_m = 0.04
        block = world.add_box([block_size_m] * 3, [home[0], home[1], block_size_m / 2], mass_kg=0.1,
                              rgba=(0.85, 0.2, 0.2, 1.0))
        world.task_bodies.append(block)
        # Tool frame at home: x = base x, y = base -y, z = base -z (pointing down).
        phases = [
            ("square: +x", [0.008, 0, 0, 0, 0, 0, 0], 8), ("square: +y", [0, 0.008, 0, 0, 0, 0, 0], 8),
            ("square: -x", [-0.008, 0, 0, 0, 0, 0, 0], 8), ("square: -y", [0, -0.008, 0, 0, 0, 0, 0], 8),
            ("descend", [0, 0, 0.009, 0, 0, 0, 0], 25),
            ("close to contact", [0, 0, 0, 0, 0, 0, -0.004], 11),
            ("gentle squeeze", [0, 0, 0, 0, 0, 0, -0.001], 12),
            ("lift", [0, 0, -0.008, 0, 0, 0, 0], 12),
            ("hold", [0, 0, 0, 0, 0, 0, 0], 10),
        ]
        for _name, action, steps in tqdm(phases, desc="demo motion", unit="phase"):
            _drive(world, action, steps)
        frame = world.capture_camera()
        readings = world.read_tactile()
        block_z = world_block_height(world, block)

    depth_vis = cv2.applyColorMap(cv2.convertScaleAbs(frame.depth_mm, alpha=255.0 / max(1, frame.depth_mm.max())),
                                  cv2.COLORMAP_TURBO)
    cv2.imwrite(str(args.out / "camera_view.png"), np.hstack([frame.rgb[:, :, ::-1], depth_vis]))
    fig, axes = plt.subplots(1, 2, figsize=(9, 4), constrained_layout=True)
    for axis, reading in zip(axes, readings, strict=True):
        image = axis.imshow(reading.depth_image * 1e3, cmap="viridis", origin="lower")
        axis.set_title(f"{reading.pad_name} pad: {reading.points_pad.shape[0]} pts, {reading.normal_force_n:.2f} N")
        axis.set_xlabel("pad y taxel")
        axis.set_ylabel("pad x taxel")
        fig.colorbar(image, ax=axis, label="penetration depth (mm)")
    fig.savefig(args.out / "tactile_clouds.png", dpi=120)
    plt.close(fig)
    summary = {
        "block_lifted_m": round(block_z - block_size_m / 2, 4),
        "pads": {r.pad_name: {"normal_force_n": round(r.normal_force_n, 3),
                              "shear_force_n": [round(float(v), 3) for v in r.shear_force_n],
                              "torque_nm": round(r.torque_nm, 5), "tactile_points": int(r.points_pad.shape[0]),
                              "max_depth_mm": round(float(r.depth_m.max() * 1e3) if len(r.depth_m) else 0.0, 3)}
                 for r in readings},
        "camera_points": int(frame.points_camera.shape[0]),
        "files": [str(args.out / "camera_view.png"), str(args.out / "tactile_clouds.png")],
    }
    (args.out / "demo_summary.json").write_text(json.dumps(summary, indent=2))
    for pad, values in summary["pads"].items():
        print(f"{pad:>5} pad: normal {values['normal_force_n']:.2f} N, shear {values['shear_force_n']} N, "
              f"torque {values['torque_nm']:.4f} N m, {values['tactile_points']} tactile points")
    print(f"block lifted by {summary['block_lifted_m'] * 100:.1f} cm; figures in {args.out}/")
    return 0


def world_block_height(world, block: int) -> float:
    import pybullet as p

    return float(p.getBasePositionAndOrientation(block, physicsClientId=world.client)[0][2])
