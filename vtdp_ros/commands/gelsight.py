"""`vtdp gelsight calibrate`: a GelSight Mini's colour -> gradient lookup table from presses of a ball of known
radius."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vtdp_ros import arguments

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
REFERENCE_NAMES = ("reference", "ref")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("gelsight", help="GelSight Mini: calibrate the depth reconstruction")
    sub = parser.add_subparsers(dest="gelsight_command", required=True)
    cal = sub.add_parser("calibrate", help="lookup table from ball presses (one image per press + a no-contact one)")
    cal.add_argument("--frames", type=arguments.existing_dir, required=True,
                     help="folder of press images (png/jpg); the no-contact image is reference.png (or --reference)")
    cal.add_argument("--ball-radius-mm", type=arguments.positive_float, required=True, help="radius of the ball")
    cal.add_argument("--reference", type=arguments.existing_file, default=None, help="no-contact image")
    cal.add_argument("--out", type=arguments.output_file, default=Path("config/calibration/gelsight_lut.npz"),
                     help="lookup table file (gelsight_node parameter lut)")
    cal.add_argument("--width", type=arguments.positive_int, default=320, help="processing width (px)")
    cal.add_argument("--height", type=arguments.positive_int, default=240, help="processing height (px)")
    cal.add_argument("--border-fraction", type=arguments.nonnegative_float, default=0.0,
                     help="image border cut off on each side (fraction), as the node will do")
    cal.add_argument("--bins", type=arguments.positive_int, default=64, help="bins per colour channel")
    cal.add_argument("--threshold", type=arguments.positive_float, default=12.0,
                     help="colour change (0-255, L2 over RGB) that counts as contact when fitting circles")
    cal.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    cal.set_defaults(func=_calibrate)


def _read(path: Path, size: tuple[int, int], border: float):  # noqa: ANN202
    import cv2

    from vtdp_ros.real.gelsight_depth import preprocess

    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise arguments.usage_error(f"--frames: cannot read {path} as an image")
    return preprocess(image, size, border)


def _calibrate(args: argparse.Namespace) -> int:
    from vtdp_ros.real.gelsight_depth import calibrate, pad_geometry_from_config

    if args.border_fraction >= 0.5:
        raise arguments.usage_error(f"--border-fraction: expected a number below 0.5, got {args.border_fraction}")
    images = sorted(p for p in args.frames.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    reference = args.reference
    if reference is None:
        named = [p for p in images if p.stem.lower() in REFERENCE_NAMES]
        if not named:
            raise arguments.usage_error(f"--frames: no reference.png in {args.frames} (or pass --reference)")
        reference = named[0]
    presses = [p for p in images if p.resolve() != Path(reference).resolve()]
    if not presses:
        raise arguments.usage_error(f"--frames: no press images in {args.frames} besides the reference")
    size = (args.width, args.height)
    frames = [_read(p, size, args.border_fraction) for p in presses]
    lut, fits = calibrate(frames, _read(Path(reference), size, args.border_fraction), args.ball_radius_mm / 1000.0,
                          pad_geometry_from_config(), bins=args.bins, threshold=args.threshold,
                          names=[p.name for p in presses])
    lut.meta["border_fraction"] = float(args.border_fraction)
    lut.save(args.out)
    rows = [{"image": p.name, "contact_radius_mm": round(f.contact_radius_m * 1e3, 3),
             "press_depth_mm": round(f.press_depth_m * 1e3, 3)} for p, f in zip(presses, fits, strict=True)]
    summary = {"out": str(args.out), "frames": len(presses), "filled_bins": lut.meta["filled_bins"], "presses": rows}
    if args.json:
        print(json.dumps(summary))
    else:
        for row in summary["presses"]:
            print(f"{row['image']}: contact radius {row['contact_radius_mm']:.3f} mm, "
                  f"depth {row['press_depth_mm']:.3f} mm")
        print(f"wrote {args.out} ({len(presses)} presses, {lut.meta['filled_bins']} calibrated colour bins)")
    return 0
