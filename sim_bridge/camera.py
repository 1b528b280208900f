"""RealSense-D415-like depth camera.

Renderer: open3d's RaycastingScene over the scene's collision geometry (the real UR5 collision meshes
and the primitives of tables and objects), posed from PyBullet each frame. At the default 424x240
profile this takes a few ms, where PyBullet's TinyRenderer needs ~46 ms, which would rule out the
30 Hz sensor-frame target. The RGB image is flat-shaded per body colour (Lambert); a TinyRenderer
RGB view (`render_rgb_tiny`) is available for README figures and VLM prompts where looks matter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
import pybullet as p

from sim_bridge.config import D415Config
from sim_bridge.transforms import invert, pose_to_matrix

CAMERA_FRAME = "camera_depth_optical_frame"


@dataclass(frozen=True)
class Intrinsics:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """(N, 3) optical-frame points -> (N, 2) pixel coordinates (u right, v down)."""
        z = points_camera[:, 2]
        return np.column_stack([self.fx * points_camera[:, 0] / z + self.cx,
                                self.fy * points_camera[:, 1] / z + self.cy])

    def unproject(self, pixels: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """(N, 2) pixels + (N,) depth along the optical axis -> (N, 3) optical-frame points."""
        x = (pixels[:, 0] - self.cx) / self.fx * depth_m
        y = (pixels[:, 1] - self.cy) / self.fy * depth_m
        return np.column_stack([x, y, depth_m])


@dataclass
class CameraFrame:
    depth_mm: np.ndarray          # (H, W) uint16, 0 = no return
    rgb: np.ndarray               # (H, W, 3) uint8
    points_camera: np.ndarray     # (N, 3) float32, camera_depth_optical_frame
    intrinsics: Intrinsics
    T_base_camera: np.ndarray     # (4, 4): optical frame -> base frame
    segmentation: np.ndarray      # (H, W) int32 geometry index (-1 = none); see D415Sim.geometry_owner


def _transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """R p + t, column by column (small (N, 3) @ (3, 3) matmuls are slow with this OpenBLAS)."""
    r, t = transform[:3, :3], transform[:3, 3]
    out = np.empty_like(points)
    for i in range(3):
        out[:, i] = points[:, 0] * r[i, 0] + points[:, 1] * r[i, 1] + points[:, 2] * r[i, 2] + t[i]
    return out


def look_at_optical_frame(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Optical frame (z forward, x right, y down) at `position` looking at `target`, world up = +z."""
    forward = target - position
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.array([0.0, 0.0, 1.0]))
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    transform = np.eye(4)
    transform[:3, :3] = np.column_stack([right, down, forward])
    transform[:3, 3] = position
    return transform


def _primitive_mesh(geometry_type: int, dimensions: tuple, mesh_file: bytes) -> o3d.geometry.TriangleMesh | None:
    if geometry_type == p.GEOM_BOX:
        size = np.asarray(dimensions)
        mesh = o3d.geometry.TriangleMesh.create_box(*size)
        mesh.translate(-size / 2)
        return mesh
    if geometry_type == p.GEOM_SPHERE:
        return o3d.geometry.TriangleMesh.create_sphere(dimensions[0], resolution=10)
    if geometry_type in (p.GEOM_CYLINDER, p.GEOM_CAPSULE):
        height, radius = dimensions[0], dimensions[1]
        return o3d.geometry.TriangleMesh.create_cylinder(radius, height, resolution=16)
    if geometry_type == p.GEOM_MESH:
        if mesh_file == b"unknown_file":
            # a hull PyBullet built itself (a URDF <cylinder> becomes one: the cup's and the bowl's bottom discs):
            # no file to read, and open3d's warning about it went to stdout, into `--json` output. Not rendered
            # (the walls around those discs are boxes and are).
            return None
        mesh = o3d.io.read_triangle_mesh(mesh_file.decode())
        if len(mesh.triangles) == 0:
            return None
        mesh.scale(1.0, center=np.zeros(3))
        vertices = np.asarray(mesh.vertices) * np.asarray(dimensions)
        mesh.vertices = o3d.utility.Vector3dVector(vertices)
        return mesh
    return None


class _Geometry:
    """One collision shape of one (body, link), cached in its link frame."""

    def __init__(self, body: int, link: int, vertices: np.ndarray, triangles: np.ndarray,
                 rgb: np.ndarray) -> None:
        self.body, self.link = body, link
        self.vertices, self.triangles, self.rgb = vertices, triangles, rgb


class D415Sim:
    def __init__(self, client: int, config: D415Config, rng: np.random.Generator) -> None:
        self.client = client
        self.config = config
        self.rng = rng
        profile, k = config.profile, config.intrinsics
        self.intrinsics = Intrinsics(float(k["fx"]), float(k["fy"]), float(k["cx"]), float(k["cy"]),
                                     int(profile["width"]), int(profile["height"]))
        self.fps = float(profile["fps"])
        self.T_base_camera = look_at_optical_frame(np.asarray(config.mount["position_m"], float),
                                                   np.asarray(config.mount["look_at_m"], float))
        u, v = np.meshgrid(np.arange(self.intrinsics.width) + 0.5, np.arange(self.intrinsics.height) + 0.5)
        # Ray directions with unit z in the optical frame, so t_hit is depth along the optical axis.
        dirs_camera = np.stack([(u - self.intrinsics.cx) / self.intrinsics.fx,
                                (v - self.intrinsics.cy) / self.intrinsics.fy, np.ones_like(u)], axis=-1)
        dirs_base = dirs_camera.reshape(-1, 3) @ self.T_base_camera[:3, :3].T
        origins = np.broadcast_to(self.T_base_camera[:3, 3], dirs_base.shape)
        self._rays = o3d.core.Tensor(np.concatenate([origins, dirs_base], axis=1).astype(np.float32))
        self._pixels = np.stack([u.ravel(), v.ravel()], axis=1)
        self._geometries: list[_Geometry] = []
        self._known_bodies: set[int] = set()
        self.geometry_owner: list[tuple[int, int]] = []
        self.excluded_bodies: set[int] = set()

    # ---- scene cache ---------------------------------------------------------------------------
    def _refresh_geometry_cache(self) -> None:
        bodies = {p.getBodyUniqueId(i, physicsClientId=self.client)
                  for i in range(p.getNumBodies(physicsClientId=self.client))}
        if bodies == self._known_bodies:
            return
        self._geometries = [g for g in self._geometries if g.body in bodies]
        for body in sorted(bodies - self._known_bodies):
            colors = {}
            for visual in p.getVisualShapeData(body, physicsClientId=self.client):
                colors.setdefault(visual[1], np.asarray(visual[7][:3]))
            for link in range(-1, p.getNumJoints(body, physicsClientId=self.client)):
                for shape in p.getCollisionShapeData(body, link, physicsClientId=self.client):
                    mesh = _primitive_mesh(shape[2], shape[3], shape[4])
                    if mesh is None:
                        continue
                    local = pose_to_matrix(np.asarray(shape[5]), np.asarray(shape[6]))
                    vertices = np.asarray(mesh.vertices) @ local[:3, :3].T + local[:3, 3]
                    rgb = colors.get(link, np.array([0.6, 0.6, 0.6]))
                    self._geometries.append(_Geometry(body, link, vertices, np.asarray(mesh.triangles), rgb))
        self._known_bodies = bodies
        self.geometry_owner = [(g.body, g.link) for g in self._geometries]

    def invalidate(self) -> None:
        """Forget cached geometry (call after bodies were removed and re-added)."""
        self._geometries, self._known_bodies = [], set()

    def _link_frame(self, body: int, link: int) -> np.ndarray:
        # Collision shape frames from getCollisionShapeData are relative to the link's inertial frame
        # for links, and to the base's inertial frame for the base.
        if link == -1:
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        else:
            state = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=self.client)
            pos, orn = state[0], state[1]
        transform = np.eye(4)
        transform[:3, :3] = np.asarray(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        transform[:3, 3] = pos
        return transform

    # ---- capture -------------------------------------------------------------------------------
    def capture(self) -> CameraFrame:
        self._refresh_geometry_cache()
        frames: dict[tuple[int, int], np.ndarray] = {}
        vertex_blocks, triangle_blocks, triangle_owner = [], [], []
        offset = 0
        for index, geometry in enumerate(self._geometries):
            if geometry.body in self.excluded_bodies:
                continue
            key = (geometry.body, geometry.link)
            if key not in frames:
                frames[key] = self._link_frame(*key)
            frame = frames[key]
            vertex_blocks.append(_transform_points(frame, geometry.vertices))
            triangle_blocks.append(geometry.triangles + offset)
            triangle_owner.append(np.full(len(geometry.triangles), index, dtype=np.int32))
            offset += len(geometry.vertices)
        height, width = self.intrinsics.height, self.intrinsics.width
        if not vertex_blocks:
            depth = np.zeros((height, width))
            segmentation = np.full((height, width), -1, np.int32)
            normals = np.zeros((height * width, 3))
        else:
            scene = o3d.t.geometry.RaycastingScene()
            scene.add_triangles(o3d.core.Tensor(np.concatenate(vertex_blocks).astype(np.float32)),
                                o3d.core.Tensor(np.concatenate(triangle_blocks).astype(np.uint32)))
            result = scene.cast_rays(self._rays)
            t_hit = result["t_hit"].numpy()
            primitive = result["primitive_ids"].numpy().astype(np.int64)
            hit = np.isfinite(t_hit)
            owners = np.concatenate(triangle_owner)
            segmentation = np.where(hit, owners[np.where(hit, primitive, 0)], -1).reshape(height, width)
            depth = np.where(hit, t_hit, 0.0).reshape(height, width)
            normals = result["primitive_normals"].numpy()
        depth_noisy = self._apply_noise(depth)
        depth_mm = np.round(depth_noisy * 1000.0).astype(np.uint16)
        rgb = self._shade(segmentation, normals)
        valid = depth_mm.ravel() > 0
        points = self.intrinsics.unproject(self._pixels[valid], depth_mm.ravel()[valid] / 1000.0)
        return CameraFrame(depth_mm, rgb, points.astype(np.float32), self.intrinsics,
                           self.T_base_camera.copy(), segmentation.astype(np.int32))

    def depth_noise_sigma_m(self, depth_m: np.ndarray) -> np.ndarray:
        """Stereo depth RMS error: sigma_z = z^2 * subpixel / (fx * baseline)."""
        noise = self.config.noise
        return depth_m**2 * float(noise["subpixel_rms_px"]) / (self.intrinsics.fx * float(noise["baseline_m"]))

    def _apply_noise(self, depth_m: np.ndarray) -> np.ndarray:
        near, far = self.config.depth_range_m
        in_range = (depth_m >= near) & (depth_m <= far)
        depth = np.where(in_range, depth_m, 0.0)
        if self.config.noise.get("enabled", True):
            depth = np.where(in_range, depth + self.rng.standard_normal(depth.shape) * self.depth_noise_sigma_m(depth),
                             0.0)
        return depth

    def _shade(self, segmentation: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Flat per-body colour x Lambert term, in float32 (background stays black)."""
        palette = np.zeros((len(self._geometries) + 1, 3), np.float32)  # last row: background (index -1)
        if self._geometries:
            palette[:-1] = np.array([g.rgb for g in self._geometries], np.float32) * 255.0
        light = -self.T_base_camera[:3, 2] + np.array([0.0, 0.0, 1.0])
        light = (light / np.linalg.norm(light)).astype(np.float32)
        n = normals.astype(np.float32, copy=False)
        # Column-wise dot product: a small (N, 3) @ (3,) matmul is slow with this machine's OpenBLAS.
        lambert = np.abs(n[:, 0] * light[0] + n[:, 1] * light[1] + n[:, 2] * light[2])
        lambert *= 0.65
        lambert += 0.35
        rgb = palette[segmentation.ravel()]
        rgb *= lambert[:, None]
        return rgb.astype(np.uint8).reshape(*segmentation.shape, 3)

    def points_in_base(self, frame: CameraFrame) -> np.ndarray:
        return frame.points_camera @ frame.T_base_camera[:3, :3].T + frame.T_base_camera[:3, 3]

    def render_rgb_tiny(self, width: int = 640, height: int = 480) -> np.ndarray:
        """A textured RGB view through PyBullet's TinyRenderer (slow; for figures and VLM prompts)."""
        eye = self.T_base_camera[:3, 3]
        target = eye + self.T_base_camera[:3, 2]
        up = -self.T_base_camera[:3, 1]
        view = p.computeViewMatrix(eye.tolist(), target.tolist(), up.tolist())
        fov_deg = float(np.degrees(2 * np.arctan(self.intrinsics.height / (2 * self.intrinsics.fy))))
        projection = p.computeProjectionMatrixFOV(fov_deg, width / height, 0.05, 5.0)
        image = p.getCameraImage(width, height, view, projection, renderer=p.ER_TINY_RENDERER,
                                 physicsClientId=self.client)
        return np.asarray(image[2], dtype=np.uint8).reshape(height, width, 4)[:, :, :3]

    @property
    def T_camera_base(self) -> np.ndarray:
        return invert(self.T_base_camera)
