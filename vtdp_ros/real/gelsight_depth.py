"""GelSight Mini depth by photometric stereo (ROS-free core of gelsight_node and `vtdp gelsight calibrate`).

The standard GelSight pipeline:

1. a no-contact **reference** frame is subtracted from each frame (the colour change is what contact causes);
2. a calibrated **lookup table** maps the colour change (dR, dG, dB), binned, to the surface gradient of the
   gel's penetration depth (gx, gy) = (dd/dx, dd/dy) (dimensionless, metres per metre);
3. the gradient field is **integrated** into depth by a fast Poisson solver (discrete sine transform, zero
   depth on the image border: the gel is not pressed at its edges);
4. the depth image is **resampled to the taxel grid** of the simulated pad (sensors.yaml: 18.6 x 14.3 mm,
   25 x 20 taxels) and turned into the tactile cloud exactly as the simulation lays it out (taxel centres, z =
   -depth in the pad frame, only taxels in contact), so a real pad and a simulated one look alike to the policy.

Calibration (:func:`calibrate`) uses presses of a ball of known radius R: in each frame the contact circle is
found (threshold on the colour change, largest blob, algebraic circle fit on its outline), the ball's known
gradient inside the circle (a sphere of radius R whose cap of contact radius a is pressed into the gel) is paired
with the observed colour change per pixel, pixels outside the circle pair with zero gradient, and each colour
bin stores the mean gradient of its samples. Bins without samples take their nearest filled bin's value.

Image axes: columns run along pad x (the 18.6 mm side), rows along pad y. One lookup table for the whole image
(the classic GelSight calibration; the illumination's position dependence is not modelled).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.fft import dstn, idstn
from scipy.spatial import cKDTree

LUT_FORMAT = "vtdp-gelsight-lut-1"


class CalibrationError(ValueError):
    """A calibration input cannot be used (no contact found, a circle larger than the ball, ...)."""


@dataclass(frozen=True)
class PadGeometry:
    """Sensing area (m) of one pad, along pad x and pad y, and the taxel grid (rows along x, cols along y)."""

    sensing_area_m: tuple[float, float] = (0.0186, 0.0143)
    taxel_grid: tuple[int, int] = (25, 20)

    def __post_init__(self) -> None:
        if len(self.sensing_area_m) != 2 or not all(np.isfinite(v) and v > 0 for v in self.sensing_area_m):
            raise ValueError(f"sensing_area_m: expected two finite numbers > 0, got {self.sensing_area_m}")
        if len(self.taxel_grid) != 2 or not all(int(n) >= 2 for n in self.taxel_grid):
            raise ValueError(f"taxel_grid: expected two integers >= 2, got {self.taxel_grid}")

    def pixel_size_m(self, image_shape: tuple[int, ...]) -> tuple[float, float]:
        """(along x = per column, along y = per row) for an image of ``image_shape`` (rows, cols, ...)."""
        rows, cols = int(image_shape[0]), int(image_shape[1])
        return self.sensing_area_m[0] / cols, self.sensing_area_m[1] / rows

    def taxel_xy_m(self) -> np.ndarray:
        """(rows * cols, 2) taxel centres in the pad frame, in sim_bridge.tactile's order (row-major, x by row)."""
        rows, cols = self.taxel_grid
        length_m, width_m = self.sensing_area_m
        xs = (np.arange(rows) + 0.5) / rows * length_m - length_m / 2
        ys = (np.arange(cols) + 0.5) / cols * width_m - width_m / 2
        grid_x, grid_y = np.meshgrid(xs, ys, indexing="ij")
        return np.stack([grid_x.ravel(), grid_y.ravel()], axis=1)


def pad_geometry_from_config() -> PadGeometry:
    """The simulated pad's geometry from config/sensors.yaml (gelsight_mini)."""
    from sim_bridge.config import load_cell_config

    gel = load_cell_config().sensors.gelsight_mini
    return PadGeometry(tuple(float(v) for v in gel.sensing_area_m), tuple(int(v) for v in gel.taxel_grid))


def preprocess(frame_bgr: np.ndarray, size_px: tuple[int, int] = (320, 240),
               border_fraction: float = 0.0) -> np.ndarray:
    """A camera frame (OpenCV's BGR) -> the processing image (RGB uint8, ``size_px`` = (width, height)): the
    image border (``border_fraction`` of each side: the gel's mount shows there) cut off, then area-resized.
    The calibration command and the node both use it, with the settings stored in the lookup table."""
    import cv2

    frame = np.asarray(frame_bgr)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 colour frame, got {frame.shape} {frame.dtype}")
    if not 0.0 <= border_fraction < 0.5:
        raise ValueError(f"border_fraction must be in [0, 0.5), got {border_fraction}")
    rows, cols = frame.shape[:2]
    dr, dc = int(round(rows * border_fraction)), int(round(cols * border_fraction))
    frame = frame[dr:rows - dr, dc:cols - dc]
    width, height = int(size_px[0]), int(size_px[1])
    if (frame.shape[1], frame.shape[0]) != (width, height):
        frame = cv2.resize(frame, (width, height), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)


# ---- the lookup table ------------------------------------------------------------------------------------
@dataclass
class GradientLUT:
    """(dR, dG, dB) colour change -> (gx, gy) depth gradient; ``bins`` per channel over [-diff_range, diff_range]."""

    gx: np.ndarray  # (bins, bins, bins) float32
    gy: np.ndarray
    diff_range: float
    counts: np.ndarray  # samples per bin at calibration (0: filled from the nearest calibrated bin)
    meta: dict

    @property
    def bins(self) -> int:
        return int(self.gx.shape[0])

    def bin_index(self, diff: np.ndarray) -> np.ndarray:
        """(..., 3) colour change -> (..., 3) integer bin indices (clipped to the table)."""
        scaled = (np.asarray(diff, np.float32) + self.diff_range) * (self.bins / (2.0 * self.diff_range))
        return np.clip(scaled.astype(np.int32), 0, self.bins - 1)

    def lookup(self, diff: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(H, W, 3) colour change -> gx, gy (H, W) float32."""
        index = self.bin_index(diff)
        i, j, k = index[..., 0], index[..., 1], index[..., 2]
        return self.gx[i, j, k], self.gy[i, j, k]

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {f"meta_{k}": np.asarray(v) for k, v in self.meta.items()}
        with path.open("wb") as handle:  # a file handle: np.savez would append .npz to any other name
            np.savez_compressed(handle, format=np.asarray(LUT_FORMAT), gx=self.gx, gy=self.gy,
                                diff_range=np.asarray(self.diff_range), counts=self.counts, **meta)
        return path

    @classmethod
    def load(cls, path: str | Path) -> GradientLUT:
        """A table written by :meth:`save`; anything else is a ValueError naming the file and the problem."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"GelSight lookup table not found: {path} (make one with `vtdp gelsight calibrate`)")
        try:
            with np.load(path, allow_pickle=False) as data:
                fields = {k: data[k] for k in data.files}
        except (OSError, ValueError, EOFError) as error:
            raise ValueError(f"{path}: not a GelSight lookup table ({error})") from None
        if str(fields.get("format", "")) != LUT_FORMAT:
            raise ValueError(f"{path}: not a GelSight lookup table (format {LUT_FORMAT!r} expected)")
        gx, gy, counts = fields.get("gx"), fields.get("gy"), fields.get("counts")
        shapes_ok = gx is not None and gx.ndim == 3 and len(set(gx.shape)) == 1
        if not shapes_ok or gy is None or gy.shape != gx.shape or counts is None or counts.shape != gx.shape:
            raise ValueError(f"{path}: gx, gy and counts must be equal (bins, bins, bins) tables")
        diff_range = float(fields["diff_range"])
        if not np.isfinite(diff_range) or diff_range <= 0 or not (np.isfinite(gx).all() and np.isfinite(gy).all()):
            raise ValueError(f"{path}: diff_range must be > 0 and the tables finite")
        meta = {k.removeprefix("meta_"): v.item() if v.ndim == 0 else v.tolist()
                for k, v in fields.items() if k.startswith("meta_")}
        return cls(gx.astype(np.float32), gy.astype(np.float32), diff_range, counts.astype(np.int64), meta)


# ---- Poisson integration ---------------------------------------------------------------------------------
def poisson_integrate(gx: np.ndarray, gy: np.ndarray, pixel_x_m: float, pixel_y_m: float) -> np.ndarray:
    """Depth (m) whose gradient best matches (gx, gy) (dimensionless), zero on the image border.

    Solves the discrete Poisson equation lap(d) = div(g) (5-point Laplacian with spacings pixel_x_m along
    columns and pixel_y_m along rows; backward-difference divergence of the gradient samples) by a type-I
    discrete sine transform, in O(N log N)."""
    gx = np.asarray(gx, np.float64)
    gy = np.asarray(gy, np.float64)
    if gx.shape != gy.shape or gx.ndim != 2 or min(gx.shape) < 3:
        raise ValueError(f"gradients must be two equal 2-D images of at least 3 x 3, got {gx.shape} / {gy.shape}")
    # central gradient samples -> divergence with central differences (second-order, no half-pixel shift)
    div = np.zeros_like(gx)
    div[:, 1:-1] += (gx[:, 2:] - gx[:, :-2]) / (2.0 * pixel_x_m)
    div[1:-1, :] += (gy[2:, :] - gy[:-2, :]) / (2.0 * pixel_y_m)
    interior = div[1:-1, 1:-1]
    rows, cols = interior.shape
    transformed = dstn(interior, type=1)
    ky = 2.0 * (np.cos(np.pi * np.arange(1, rows + 1) / (rows + 1)) - 1.0) / pixel_y_m**2
    kx = 2.0 * (np.cos(np.pi * np.arange(1, cols + 1) / (cols + 1)) - 1.0) / pixel_x_m**2
    depth = np.zeros_like(gx)
    depth[1:-1, 1:-1] = idstn(transformed / (ky[:, None] + kx[None, :]), type=1)
    return depth


# ---- ball presses: contact circle and known gradients ----------------------------------------------------
def contact_mask(diff: np.ndarray, threshold: float) -> np.ndarray:
    """Pixels whose colour change exceeds ``threshold`` (L2 over the channels), the largest blob only,
    holes filled."""
    import cv2

    magnitude = np.linalg.norm(np.asarray(diff, np.float32), axis=-1)
    mask = (magnitude > threshold).astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if count <= 1:
        return np.zeros(mask.shape, bool)
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    blob = (labels == largest).astype(np.uint8)
    contours, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    filled = np.zeros_like(blob)
    cv2.drawContours(filled, contours, -1, 1, thickness=-1)
    return filled.astype(bool)


def fit_circle(mask: np.ndarray) -> tuple[float, float, float]:
    """(centre column, centre row, radius) in pixels: algebraic (Kasa) least-squares circle through the outline
    of ``mask``."""
    import cv2

    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise CalibrationError("no contact region")
    outline = max(contours, key=len).reshape(-1, 2).astype(np.float64)
    if len(outline) < 8:
        raise CalibrationError(f"contact region too small ({len(outline)} outline pixels)")
    x, y = outline[:, 0], outline[:, 1]
    a = np.column_stack([x, y, np.ones_like(x)])
    (c0, c1, c2), *_ = np.linalg.lstsq(a, x**2 + y**2, rcond=None)
    cx, cy = c0 / 2.0, c1 / 2.0
    radius = float(np.sqrt(max(c2 + cx**2 + cy**2, 0.0)))
    return float(cx), float(cy), radius


def sphere_press(shape: tuple[int, int], centre_px: tuple[float, float], contact_radius_m: float,
                 ball_radius_m: float, pixel_x_m: float, pixel_y_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth (m) and its gradients (gx, gy) of a ball of ``ball_radius_m`` pressed until its contact circle has
    ``contact_radius_m``: d = sqrt(R^2 - r^2) - sqrt(R^2 - a^2) inside, 0 outside (pixel centres)."""
    if not 0 < contact_radius_m < ball_radius_m:
        raise CalibrationError(f"contact radius {contact_radius_m * 1e3:.2f} mm must be > 0 and below the ball "
                               f"radius {ball_radius_m * 1e3:.2f} mm")
    rows, cols = shape
    x = (np.arange(cols) - centre_px[0]) * pixel_x_m
    y = (np.arange(rows) - centre_px[1]) * pixel_y_m
    xx, yy = np.meshgrid(x, y)
    r2 = xx**2 + yy**2
    inside = r2 < contact_radius_m**2
    cap = np.sqrt(np.where(inside, ball_radius_m**2 - r2, 1.0))
    depth = np.where(inside, cap - np.sqrt(ball_radius_m**2 - contact_radius_m**2), 0.0)
    gx = np.where(inside, -xx / cap, 0.0)
    gy = np.where(inside, -yy / cap, 0.0)
    return depth, gx, gy


@dataclass(frozen=True)
class PressFit:
    """One calibration frame's contact circle (pixels) and the press depth it implies (m)."""

    centre_px: tuple[float, float]
    radius_px: float
    contact_radius_m: float
    press_depth_m: float


def fit_press(diff: np.ndarray, ball_radius_m: float, pixel_x_m: float, pixel_y_m: float,
              threshold: float) -> PressFit:
    """Contact circle of a ball press in a difference image (CalibrationError when there is none)."""
    mask = contact_mask(diff, threshold)
    if mask.sum() < 20:
        raise CalibrationError(f"no contact found (fewer than 20 pixels change by more than {threshold:g})")
    cx, cy, radius_px = fit_circle(mask)
    contact_radius_m = radius_px * float(np.sqrt(pixel_x_m * pixel_y_m))
    if contact_radius_m >= ball_radius_m:
        raise CalibrationError(f"contact circle radius {contact_radius_m * 1e3:.2f} mm is not below the ball radius "
                               f"{ball_radius_m * 1e3:.2f} mm (wrong --ball-radius-mm or sensing area?)")
    rows, cols = mask.shape
    margin = 2.0
    if cx - radius_px < margin or cy - radius_px < margin or cx + radius_px > cols - margin or \
            cy + radius_px > rows - margin:
        raise CalibrationError("the contact circle touches the image border (press nearer the centre)")
    depth = ball_radius_m - np.sqrt(ball_radius_m**2 - contact_radius_m**2)
    return PressFit((cx, cy), radius_px, contact_radius_m, float(depth))


def calibrate(frames: Sequence[np.ndarray], reference: np.ndarray, ball_radius_m: float,
              geometry: PadGeometry = PadGeometry(), bins: int = 64, diff_range: float = 128.0,
              threshold: float = 12.0, names: Sequence[str] | None = None) -> tuple[GradientLUT, list[PressFit]]:
    """Lookup table from ball presses (RGB frames, same size as ``reference``, the no-contact frame).

    Each frame's circle is fitted on its colour change; inside it, pixels pair with the ball's gradient; a
    ring of pixels just outside (beyond 1.2 x the radius, where the gel is flat) pairs with zero gradient.
    A frame that cannot be used is a CalibrationError naming it."""
    if not np.isfinite(ball_radius_m) or ball_radius_m <= 0:
        raise CalibrationError(f"ball radius must be a finite number > 0, got {ball_radius_m}")
    if not frames:
        raise CalibrationError("no calibration frames")
    reference = _as_rgb(reference, "reference")
    pixel_x_m, pixel_y_m = geometry.pixel_size_m(reference.shape)
    names = list(names) if names is not None else [f"frame {i}" for i in range(len(frames))]
    samples_diff, samples_g = [], []
    fits = []
    for name, frame in zip(names, frames, strict=True):
        frame = _as_rgb(frame, name)
        if frame.shape != reference.shape:
            raise CalibrationError(f"{name}: size {frame.shape[:2]} differs from the reference's {reference.shape[:2]}")
        diff = frame - reference
        try:
            fit = fit_press(diff, ball_radius_m, pixel_x_m, pixel_y_m, threshold)
        except CalibrationError as error:
            raise CalibrationError(f"{name}: {error}") from None
        fits.append(fit)
        # fit slightly inside the outline: edge pixels mix contact and flat gel
        depth, gx, gy = sphere_press(diff.shape[:2], fit.centre_px, fit.contact_radius_m, ball_radius_m,
                                     pixel_x_m, pixel_y_m)
        rows, cols = diff.shape[:2]
        xx, yy = np.meshgrid(np.arange(cols) - fit.centre_px[0], np.arange(rows) - fit.centre_px[1])
        r_px = np.hypot(xx, yy)
        inside = r_px < 0.95 * fit.radius_px
        flat = r_px > 1.2 * fit.radius_px
        samples_diff += [diff[inside], diff[flat]]
        samples_g += [np.column_stack([gx[inside], gy[inside]]), np.zeros((int(flat.sum()), 2))]
    all_diff = np.concatenate(samples_diff).astype(np.float32)
    all_g = np.concatenate(samples_g)
    lut = GradientLUT(np.zeros((bins,) * 3, np.float32), np.zeros((bins,) * 3, np.float32), float(diff_range),
                      np.zeros((bins,) * 3, np.int64), {})
    flat_index = np.ravel_multi_index(tuple(lut.bin_index(all_diff).T), (bins,) * 3)
    counts = np.bincount(flat_index, minlength=bins**3)
    sum_gx = np.bincount(flat_index, weights=all_g[:, 0], minlength=bins**3)
    sum_gy = np.bincount(flat_index, weights=all_g[:, 1], minlength=bins**3)
    filled = np.flatnonzero(counts)
    gx_table = np.zeros(bins**3)
    gy_table = np.zeros(bins**3)
    gx_table[filled] = sum_gx[filled] / counts[filled]
    gy_table[filled] = sum_gy[filled] / counts[filled]
    empty = np.flatnonzero(counts == 0)
    if len(empty):  # nearest calibrated bin (in colour space) for colours never seen
        centres = np.column_stack(np.unravel_index(filled, (bins,) * 3))
        _, nearest = cKDTree(centres).query(np.column_stack(np.unravel_index(empty, (bins,) * 3)))
        gx_table[empty] = gx_table[filled[nearest]]
        gy_table[empty] = gy_table[filled[nearest]]
    lut.gx = gx_table.reshape((bins,) * 3).astype(np.float32)
    lut.gy = gy_table.reshape((bins,) * 3).astype(np.float32)
    lut.counts = counts.reshape((bins,) * 3)
    lut.meta = {"ball_radius_m": float(ball_radius_m), "n_frames": len(frames), "image_rows": int(reference.shape[0]),
                "image_cols": int(reference.shape[1]), "sensing_area_m": list(geometry.sensing_area_m),
                "threshold": float(threshold), "filled_bins": int(len(filled))}
    return lut, fits


def _as_rgb(image: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(image)
    if array.ndim != 3 or array.shape[2] != 3:
        raise CalibrationError(f"{name}: expected an (H, W, 3) colour image, got shape {array.shape}")
    return array.astype(np.float32)


# ---- reconstruction ---------------------------------------------------------------------------------------
@dataclass
class TactileFrame:
    """One reconstructed frame: full-resolution depth, the taxel-grid depth image and the pad-frame cloud."""

    depth_m: np.ndarray        # (H, W) at the camera resolution
    depth_image_m: np.ndarray  # (rows, cols) on the taxel grid (rows along pad x), as the sim publishes it
    points_pad: np.ndarray     # (N, 3) taxels in contact: (x, y, -depth), pad frame


class GelSightReconstructor:
    """Reference frame + lookup table -> depth and the sim-layout tactile cloud."""

    def __init__(self, lut: GradientLUT, geometry: PadGeometry = PadGeometry(), contact_threshold_m: float = 5e-5,
                 gel_thickness_m: float = 0.003) -> None:
        self.lut = lut
        self.geometry = geometry
        self.contact_threshold_m = float(contact_threshold_m)
        self.gel_thickness_m = float(gel_thickness_m)
        self.reference: np.ndarray | None = None
        self._taxels_xy = geometry.taxel_xy_m()

    def set_reference(self, frames: Sequence[np.ndarray] | np.ndarray) -> None:
        """The no-contact reference: one frame, or the mean of several (less noise)."""
        stack = np.asarray(frames, np.float32)
        reference = stack.mean(axis=0) if stack.ndim == 4 else stack
        self.reference = _as_rgb(reference, "reference")

    def depth(self, frame: np.ndarray) -> np.ndarray:
        """(H, W) penetration depth (m) of an RGB frame (the reference must be set)."""
        if self.reference is None:
            raise ValueError("no reference frame yet (set_reference first)")
        frame = _as_rgb(frame, "frame")
        if frame.shape != self.reference.shape:
            raise ValueError(f"frame size {frame.shape[:2]} differs from the reference's {self.reference.shape[:2]}")
        gx, gy = self.lut.lookup(frame - self.reference)
        pixel_x_m, pixel_y_m = self.geometry.pixel_size_m(frame.shape)
        return poisson_integrate(gx, gy, pixel_x_m, pixel_y_m)

    def reconstruct(self, frame: np.ndarray) -> TactileFrame:
        import cv2

        depth = self.depth(frame)
        rows, cols = self.geometry.taxel_grid
        # image rows run along pad y, columns along pad x; the taxel grid's rows run along pad x
        taxel = cv2.resize(depth.astype(np.float32), (rows, cols), interpolation=cv2.INTER_AREA).T
        taxel = np.clip(taxel, 0.0, self.gel_thickness_m).astype(np.float32)
        taxel[taxel < self.contact_threshold_m] = 0.0
        flat = taxel.ravel()
        mask = flat > 0
        points = np.column_stack([self._taxels_xy[mask], -flat[mask]]).astype(np.float32)
        return TactileFrame(depth.astype(np.float32), np.ascontiguousarray(taxel), points)


def normal_force_n(depth_image_m: np.ndarray, geometry: PadGeometry, winkler_stiffness_n_m3: float) -> float:
    """The simulation's gel law on a measured depth image: k_w x integral of depth over the pad."""
    rows, cols = geometry.taxel_grid
    area_m2 = geometry.sensing_area_m[0] * geometry.sensing_area_m[1] / (rows * cols)
    return float(winkler_stiffness_n_m3 * np.sum(depth_image_m) * area_m2)
