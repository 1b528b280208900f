"""`vtdp calibrate {camera,proprio}`: the real cell's camera-to-base transform and the real -> sim proprioception
alignment (GelSight: `vtdp gelsight calibrate`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vtdp_ros import arguments


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("calibrate", help="real cell: camera-to-base and proprioception alignment")
    sub = parser.add_subparsers(dest="calibrate_command", required=True)
    camera = sub.add_parser("camera", help="T_base_camera by a rigid (Kabsch) fit of marker points")
    camera.add_argument("--points", type=arguments.existing_file, required=True,
                        help="YAML: pairs: [{camera_m: [x, y, z], base_m: [x, y, z]}, ...] (a marker on the TCP seen "
                             "in camera_depth_optical_frame, and the TCP position the robot reports)")
    camera.add_argument("--out", type=arguments.output_file, default=Path("config/calibration/camera.yaml"),
                        help="calibration file (twin_merger parameter camera_calibration)")
    camera.add_argument("--max-rms-mm", type=arguments.positive_float, default=5.0,
                        help="refuse a fit whose RMS residual is larger (bad pairs)")
    camera.add_argument("--json", action="store_true")
    camera.set_defaults(func=_camera)
    proprio = sub.add_parser("proprio", help="per-dimension scale + offset of real -> sim proprioception")
    proprio.add_argument("--pairs", type=arguments.existing_file, required=True,
                         help=".npz with arrays real and sim, (N, 22) each in STATE_NAMES order, paired in time")
    proprio.add_argument("--out", type=arguments.output_file,
                         default=Path("config/calibration/proprio_alignment.yaml"),
                         help="alignment file (policy_node parameter proprio_alignment)")
    proprio.add_argument("--json", action="store_true")
    proprio.set_defaults(func=_proprio)


def _camera(args: argparse.Namespace) -> int:
    from vtdp_ros.real.twin import kabsch, read_point_pairs, write_camera_calibration

    camera_m, base_m = read_point_pairs(args.points)
    transform, rms_m = kabsch(camera_m, base_m)
    if rms_m * 1000.0 > args.max_rms_mm:
        raise arguments.usage_error(f"--points: the rigid fit leaves {rms_m * 1000:.2f} mm RMS (> --max-rms-mm "
                                    f"{args.max_rms_mm:g}): pairs out of order or a marker mis-detected")
    write_camera_calibration(args.out, transform, rms_m, len(camera_m))
    summary = {"out": str(args.out), "pairs": len(camera_m), "rms_residual_mm": round(rms_m * 1000.0, 3),
               "position_m": [round(float(v), 4) for v in transform[:3, 3]]}
    print(json.dumps(summary) if args.json else
          f"wrote {args.out}: {len(camera_m)} pairs, RMS residual {rms_m * 1000:.2f} mm, camera at "
          f"{summary['position_m']} m in base")
    return 0


def _proprio(args: argparse.Namespace) -> int:
    import numpy as np

    from vtdp_ros.real.alignment import ProprioAlignment

    try:
        with np.load(args.pairs, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError) as error:
        raise arguments.usage_error(f"--pairs: {args.pairs} is not an .npz file ({error})") from None
    if "real" not in arrays or "sim" not in arrays:
        raise arguments.usage_error(f"--pairs: {args.pairs} needs arrays 'real' and 'sim' (has {sorted(arrays)})")
    real, sim = arrays["real"], arrays["sim"]
    from vtdp_ros.policy.dataset import STATE_NAMES

    if real.ndim != 2 or real.shape[1] != len(STATE_NAMES):
        raise arguments.usage_error(f"--pairs: expected (N, {len(STATE_NAMES)}) arrays, got real {real.shape}")
    alignment, residual = ProprioAlignment.fit(real, sim)
    alignment.save(args.out, residual, len(real))
    summary = {"out": str(args.out), "samples": int(len(real)), "max_rms_residual": round(float(residual.max()), 6)}
    print(json.dumps(summary) if args.json else
          f"wrote {args.out}: {len(real)} paired samples, largest per-dimension RMS residual {residual.max():.4g}")
    return 0
