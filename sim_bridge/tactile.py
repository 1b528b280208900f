"""GelSight Mini simulation, TacSL-style penetration model.

The gel pads are compliant contacts (see robot.py): an object pressed into a pad sinks into it in
proportion to the force. Each pad carries a grid of taxels over its sensing area; for each taxel a ray
is cast from the back of the gel towards its undeformed surface; where an object has sunk into the
gel the ray hits it early, and the remaining length is the penetration depth. Taxels with depth > 0
form the tactile point cloud. Forces come from the contact normal and friction forces and the
contact positions on the pad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from sim_bridge.config import GelSightConfig
from sim_bridge.robot import OBJECT_COLLISION_GROUP
from sim_bridge.transforms import pose_to_matrix, transform_points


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
        self._ray_from_pad = np.column_stack([self.taxels_xy, zeros - thickness])
        self._ray_to_pad = np.column_stack([self.taxels_xy, zeros])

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
        # One batch for both pads; the robot's own links (the gel itself) are masked out.
        hits = p.rayTestBatch(np.concatenate(ray_from).tolist(), np.concatenate(ray_to).tolist(),
                              collisionFilterMask=OBJECT_COLLISION_GROUP, physicsClientId=self.client)
        fractions = np.array([h[2] if h[0] >= 0 else 1.0 for h in hits])
        n_taxels = len(self.taxels_xy)
        readings = []
        for k, pad in enumerate(self.pad_links):
            frame, pose = pad_frames[pad]
            depth = (1.0 - fractions[k * n_taxels:(k + 1) * n_taxels]) * self.config.gel_thickness_m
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
            normal_total += contact[9]
            tangential += force_on_object_pad[:2]
            lever = rotation.T @ (np.asarray(contact[5]) - frame[:3, 3])
            torque += lever[0] * force_on_object_pad[1] - lever[1] * force_on_object_pad[0]
        return float(normal_total), tangential, float(torque)
