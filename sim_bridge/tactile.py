"""GelSight Mini simulation, TacSL-style penetration model.

The gel pads are compliant contacts (see robot.py): an object pressed into a pad sinks into it in
proportion to the force. Each pad carries a grid of taxels over its sensing area; for each taxel a ray
is cast from behind the gel (inside the finger, `RAY_BACKOFF_M` behind the gel's back face) towards
its undeformed surface; where an object has sunk into the gel the ray hits it early, and the remaining
length is the penetration depth, clipped to the gel thickness. (Casting from the gel's back face
itself put the ray origin inside PyBullet's ray margin once an object was ~2 mm deep: the hit was
then missed and the depth jumped to the full 3 mm.) Taxels with depth > 0 form the tactile point
cloud. Forces come from the contact normal and friction forces and the contact positions on the pad;
the normal force is the component along the pad normal (an edge pressed in at an angle also shears).

The gel is a Winkler foundation: pressure = k_w x local depth, so the normal force is
k_w x (integral of depth over the contact area), one k_w (`winkler_stiffness_n_m3`) for every shape.
PyBullet's compliant contact (contactStiffness on the pad link) is a spring per contact *point*: a
flat face (4 points) sank 4x less than a sphere (1 point) at the same force. `update_compliance` (run
by SimWorld once per control step) therefore sets each pad's contactStiffness so that the springs
PyBullet reports add up to the Winkler force of the depth field the rays measure: k_link =
k_w x integral(depth dA) / sum(point penetrations), geometrically relaxed against the last value (a
sphere's k_link depends on its own depth; without relaxation the fixed point oscillates).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from sim_bridge.config import GelSightConfig
from sim_bridge.robot import OBJECT_COLLISION_GROUP
from sim_bridge.transforms import pose_to_matrix, transform_points

RAY_BACKOFF_M = 0.001  # rays start this far behind the gel (in the pad backing, masked out); longer rays blur edges
COMPLIANCE_RELAXATION = 0.5  # geometric blend of the old and the Winkler-consistent stiffness per update
STIFFNESS_RANGE = (0.05, 20.0)  # contactStiffness bounds, as multiples of the configured nominal value


@dataclass
class TactileReading:
    pad_name: str
    points_pad: np.ndarray        # (N, 3) taxels in contact, pad frame (z = gel normal), m
    points_base: np.ndarray       # (N, 3) the same points in the base frame, m
    depth_m: np.ndarray           # (N,) penetration depth per contacting taxel
    depth_image: np.ndarray       # (rows, cols) float32 penetration depth, m (0 = no contact)
    normal_force_n: float         # pressing force along the pad normal, >= 0
    shear_force_n: np.ndarray     # (2,) tangential force the pad exerts on the object, pad x/y
    torque_nm: float              # torque about the pad normal
    pad_pose_base: tuple[np.ndarray, np.ndarray]

    @property
    def in_contact(self) -> bool:
        return self.normal_force_n > 1e-6 or self.points_pad.shape[0] > 0


class GelSightMiniSim:
    def __init__(self, client: int, robot_body: int, pad_links: dict[str, int], config: GelSightConfig) -> None:
        self.client = client
        self.robot_body = robot_body
        self.pad_links = pad_links
        self.config = config
        rows, cols = (int(n) for n in config.taxel_grid)
        length_m, width_m = config.sensing_area_m
        xs = (np.arange(rows) + 0.5) / rows * length_m - length_m / 2
        ys = (np.arange(cols) + 0.5) / cols * width_m - width_m / 2
        grid_x, grid_y = np.meshgrid(xs, ys, indexing="ij")
        self.grid_shape = (rows, cols)
        self.taxels_xy = np.stack([grid_x.ravel(), grid_y.ravel()], axis=1)
        thickness = config.gel_thickness_m
        zeros = np.zeros(len(self.taxels_xy))
        self._ray_length_m = thickness + RAY_BACKOFF_M
        self._ray_from_pad = np.column_stack([self.taxels_xy, zeros - self._ray_length_m])
        self._ray_to_pad = np.column_stack([self.taxels_xy, zeros])
        self.taxel_area_m2 = length_m * width_m / (rows * cols)
        # The compliance update integrates depth on a 2x coarser grid (a quarter of the rays: ray casting
        # dominated the cost of a control step in contact); read() keeps the full taxel grid.
        coarse_rows, coarse_cols = (rows + 1) // 2, (cols + 1) // 2
        cx = (np.arange(coarse_rows) + 0.5) / coarse_rows * length_m - length_m / 2
        cy = (np.arange(coarse_cols) + 0.5) / coarse_cols * width_m - width_m / 2
        coarse = np.stack([g.ravel() for g in np.meshgrid(cx, cy, indexing="ij")], axis=1)
        self._coarse_from_pad = np.column_stack([coarse, np.full(len(coarse), -self._ray_length_m)])
        self._coarse_to_pad = np.column_stack([coarse, np.zeros(len(coarse))])
        self.coarse_cell_area_m2 = length_m * width_m / len(coarse)
        self.nominal_stiffness_n_m = float(config.contact_stiffness_n_m)
        self.stiffness_n_m = {pad: self.nominal_stiffness_n_m for pad in pad_links}

    def _set_stiffness(self, pad: str, stiffness_n_m: float) -> None:
        self.stiffness_n_m[pad] = stiffness_n_m
        p.changeDynamics(self.robot_body, self.pad_links[pad], contactStiffness=stiffness_n_m,
                         contactDamping=self.config.contact_damping_n_s_m, physicsClientId=self.client)

    def reset_compliance(self) -> None:
        for pad in self.pad_links:
            if self.stiffness_n_m[pad] != self.nominal_stiffness_n_m:
                self._set_stiffness(pad, self.nominal_stiffness_n_m)

    def update_compliance(self) -> None:
        """Make each pad's PyBullet contact springs sum to the Winkler force of its depth field (see above)."""
        penetration_m: dict[str, float] = {}
        for pad, link in self.pad_links.items():
            contacts = p.getContactPoints(bodyA=self.robot_body, linkIndexA=link, physicsClientId=self.client)
            penetration_m[pad] = float(sum(max(0.0, -c[8]) for c in contacts if c[2] != self.robot_body))
        touching = [pad for pad, pen in penetration_m.items() if pen > 1e-6]
        for pad in self.pad_links:
            if pad not in touching and self.stiffness_n_m[pad] != self.nominal_stiffness_n_m:
                self._set_stiffness(pad, self.nominal_stiffness_n_m)  # a new contact starts from the nominal
        if not touching:
            return
        depths = self.depth_fields(touching, coarse=True)
        low, high = (f * self.nominal_stiffness_n_m for f in STIFFNESS_RANGE)
        for pad in touching:
            integral_m3 = float(depths[pad].sum()) * self.coarse_cell_area_m2
            target = self.config.winkler_stiffness_n_m3 * integral_m3 / penetration_m[pad]
            current = self.stiffness_n_m[pad]
            blended = current ** (1 - COMPLIANCE_RELAXATION) * max(target, low) ** COMPLIANCE_RELAXATION
            self._set_stiffness(pad, float(np.clip(blended, low, high)))

    def winkler_force_n(self, depth_m: np.ndarray) -> float:
        """The Winkler model's normal force of a depth field: k_w x sum(depth) x taxel area."""
        return float(self.config.winkler_stiffness_n_m3 * np.sum(depth_m) * self.taxel_area_m2)

    def depth_fields(self, pads: list[str] | None = None, coarse: bool = False) -> dict[str, np.ndarray]:
        """Per pad the penetration depth (m) on the taxel grid (or the 2x coarser one), one ray batch."""
        pads = list(self.pad_links) if pads is None else pads
        start, end = (self._coarse_from_pad, self._coarse_to_pad) if coarse else (self._ray_from_pad, self._ray_to_pad)
        ray_from, ray_to = [], []
        for pad in pads:
            state = p.getLinkState(self.robot_body, self.pad_links[pad], computeForwardKinematics=True,
                                   physicsClientId=self.client)
            frame = pose_to_matrix(np.asarray(state[4]), np.asarray(state[5]))
            ray_from.append(transform_points(frame, start))
            ray_to.append(transform_points(frame, end))
        return dict(zip(pads, self._cast(ray_from, ray_to), strict=True))

    def _cast(self, ray_from: list[np.ndarray], ray_to: list[np.ndarray]) -> list[np.ndarray]:
        # One batch for all pads; the robot's own links (the gel itself, the finger) are masked out.
        hits = p.rayTestBatch(np.concatenate(ray_from).tolist(), np.concatenate(ray_to).tolist(),
                              collisionFilterMask=OBJECT_COLLISION_GROUP, physicsClientId=self.client)
        fractions = np.array([h[2] if h[0] >= 0 else 1.0 for h in hits])
        depth = np.clip((1.0 - fractions) * self._ray_length_m, 0.0, self.config.gel_thickness_m)
        n = len(ray_from[0])
        return [depth[k * n:(k + 1) * n] for k in range(len(ray_from))]

    def read_forces(self) -> dict[str, tuple[float, np.ndarray, float]]:
        """Per pad (normal_force_n, shear_force_n (2,), torque_nm) without casting rays (cheap: for RL)."""
        forces = {}
        for pad, link in self.pad_links.items():
            state = p.getLinkState(self.robot_body, link, computeForwardKinematics=True,
                                   physicsClientId=self.client)
            forces[pad] = self._contact_forces(pad, pose_to_matrix(np.asarray(state[4]), np.asarray(state[5])))
        return forces

    def read(self) -> list[TactileReading]:
        pad_frames = {}
        ray_from, ray_to = [], []
        for pad, link in self.pad_links.items():
            state = p.getLinkState(self.robot_body, link, computeForwardKinematics=True,
                                   physicsClientId=self.client)
            frame = pose_to_matrix(np.asarray(state[4]), np.asarray(state[5]))
            pad_frames[pad] = (frame, (np.asarray(state[4]), np.asarray(state[5])))
            ray_from.append(transform_points(frame, self._ray_from_pad))
            ray_to.append(transform_points(frame, self._ray_to_pad))
        depths = self._cast(ray_from, ray_to)
        readings = []
        for k, pad in enumerate(self.pad_links):
            frame, pose = pad_frames[pad]
            depth = depths[k]
            mask = depth > 1e-6
            points_pad = np.column_stack([self.taxels_xy[mask], -depth[mask]])
            normal_n, shear_n, torque_nm = self._contact_forces(pad, frame)
            readings.append(TactileReading(
                pad_name=pad,
                points_pad=points_pad,
                points_base=transform_points(frame, points_pad),
                depth_m=depth[mask],
                depth_image=depth.reshape(self.grid_shape).astype(np.float32),
                normal_force_n=normal_n,
                shear_force_n=shear_n,
                torque_nm=torque_nm,
                pad_pose_base=pose,
            ))
        return readings

    def _contact_forces(self, pad: str, frame: np.ndarray) -> tuple[float, np.ndarray, float]:
        contacts = p.getContactPoints(bodyA=self.robot_body, linkIndexA=self.pad_links[pad],
                                      physicsClientId=self.client)
        rotation = frame[:3, :3]
        normal_total = 0.0
        tangential = np.zeros(2)
        torque = 0.0
        for contact in contacts:
            # contactNormalOnB points from B (object) to A (pad); force on the pad from the object:
            normal_on_pad = np.asarray(contact[7]) * contact[9]
            friction_on_pad = (np.asarray(contact[11]) * contact[10] + np.asarray(contact[13]) * contact[12])
            # Report what the pad exerts on the object (Newton's third law): that is what drags it.
            force_on_object_pad = -rotation.T @ (normal_on_pad + friction_on_pad)
            if contact[2] == self.robot_body:
                continue
            # Normal = component along the pad normal (an edge pressing at an angle also shears the gel).
            normal_total += max(0.0, float(force_on_object_pad[2]))
            tangential += force_on_object_pad[:2]
            lever = rotation.T @ (np.asarray(contact[5]) - frame[:3, 3])
            torque += lever[0] * force_on_object_pad[1] - lever[1] * force_on_object_pad[0]
        return float(normal_total), tangential, float(torque)
