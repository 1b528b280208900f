"""Task object library: blocks, platforms, a lidded box, a drawer cabinet, a cup with a ball, a bowl.

ROS-free. Each builder adds its bodies to a `SimWorld` (through `world.add_box` / `world.load_urdf`, so
the camera and the tactile rays see them), appends them to `world.task_bodies` and returns a small
dataclass with the body id and the link / joint indices that skills need. Articulated assets are URDFs
generated from primitives and cached by content hash (as sim_bridge/assets.py does for the robot).

Articulations resist motion the way real furniture does: a Coulomb-like joint friction (a zero-velocity
motor whose force limit is the friction) plus viscous damping, so opening takes a real, sustained pull.

All poses are in the world frame = the UR "base" frame; table top at z = 0.
"""

from __future__ import annotations

import hashlib
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pybullet as p

from sim_bridge.transforms import pose_to_matrix

if TYPE_CHECKING:
    from sim_bridge.world import SimWorld


# ---- URDF text generation ---------------------------------------------------------------------------
@dataclass
class Box:
    """One box primitive of a link: size (x, y, z) and centre in the link frame, metres."""

    size_m: tuple[float, float, float]
    xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)


@dataclass
class Cylinder:
    radius_m: float
    length_m: float
    xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)


def _fmt(values: tuple[float, ...]) -> str:
    return " ".join(f"{v:.6f}" for v in values)


def _geometry_xml(part: Box | Cylinder) -> tuple[str, str]:
    if isinstance(part, Box):
        return (f'<origin xyz="{_fmt(part.xyz_m)}" rpy="{_fmt(part.rpy_rad)}"/>',
                f'<geometry><box size="{_fmt(part.size_m)}"/></geometry>')
    return (f'<origin xyz="{_fmt(part.xyz_m)}" rpy="0 0 0"/>',
            f'<geometry><cylinder radius="{part.radius_m:.6f}" length="{part.length_m:.6f}"/></geometry>')


def _bounds(parts: list[Box | Cylinder]) -> tuple[np.ndarray, np.ndarray]:
    lows, highs = [], []
    for part in parts:
        if isinstance(part, Box):
            half = np.asarray(part.size_m) / 2
        else:
            half = np.array([part.radius_m, part.radius_m, part.length_m / 2])
        lows.append(np.asarray(part.xyz_m) - half)
        highs.append(np.asarray(part.xyz_m) + half)
    return np.min(lows, axis=0), np.max(highs, axis=0)


def link_xml(name: str, parts: list[Box | Cylinder], mass_kg: float) -> str:
    """A link with one visual + collision per primitive; inertia of the parts' bounding box (good enough
    for objects that are moved slowly by a gripper)."""
    body = []
    for i, part in enumerate(parts):
        origin, geometry = _geometry_xml(part)
        rgba = _fmt(part.rgba)
        body.append(f'<visual>{origin}{geometry}<material name="{name}_{i}"><color rgba="{rgba}"/></material>'
                    f'</visual><collision>{origin}{geometry}</collision>')
    if mass_kg > 0:
        low, high = _bounds(parts)
        extent = high - low
        centre = (high + low) / 2
        ixx = mass_kg / 12 * (extent[1] ** 2 + extent[2] ** 2)
        iyy = mass_kg / 12 * (extent[0] ** 2 + extent[2] ** 2)
        izz = mass_kg / 12 * (extent[0] ** 2 + extent[1] ** 2)
        inertial = (f'<inertial><origin xyz="{_fmt(tuple(centre))}" rpy="0 0 0"/><mass value="{mass_kg:.6f}"/>'
                    f'<inertia ixx="{ixx:.3e}" ixy="0" ixz="0" iyy="{iyy:.3e}" iyz="0" izz="{izz:.3e}"/>'
                    '</inertial>')
    else:
        inertial = '<inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>'
    return f'\n  <link name="{name}">{inertial}{"".join(body)}</link>'


def joint_xml(name: str, kind: str, parent: str, child: str, xyz_m: tuple[float, float, float],
              axis: tuple[float, float, float] = (1.0, 0.0, 0.0), lower: float = 0.0, upper: float = 0.0,
              damping: float = 0.0, friction: float = 0.0, effort: float = 100.0, velocity: float = 2.0) -> str:
    text = (f'\n  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{_fmt(xyz_m)}" rpy="0 0 0"/>')
    if kind != "fixed":
        text += (f'<axis xyz="{_fmt(axis)}"/><limit lower="{lower:.6f}" upper="{upper:.6f}" effort="{effort}" '
                 f'velocity="{velocity}"/><dynamics damping="{damping}" friction="{friction}"/>')
    return text + "</joint>"


def write_urdf(name: str, body_xml: str, cache_dir: Path | None = None) -> Path:
    """Write a URDF once per content (hash in the file name) and return its path."""
    text = f'<?xml version="1.0"?>\n<robot name="{name}">{body_xml}\n</robot>\n'
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    cache_dir = cache_dir or Path(tempfile.gettempdir()) / "vtdp_urdf" / "objects"
    cache_dir.mkdir(parents=True, exist_ok=True)
    path = cache_dir / f"{name}_{digest}.urdf"
    if not path.exists():
        tmp = path.with_suffix(f".{digest}.tmp")
        tmp.write_text(text)
        tmp.replace(path)  # atomic: parallel workers never load a half-written file
    return path


def ring_walls(radius_m: float, wall_m: float, height_m: float, z0_m: float, segments: int,
               rgba: tuple[float, float, float, float]) -> list[Box]:
    """A cylindrical wall approximated by `segments` boxes. Segment 0 faces +x, so with a segment count
    divisible by 4 there are flat faces at +-y, where a parallel gripper closing along y pinches."""
    chord_m = 2 * (radius_m + wall_m / 2) * math.tan(math.pi / segments) + 0.002  # slight overlap: no gaps
    walls = []
    for k in range(segments):
        angle = 2 * math.pi * k / segments
        centre_r = radius_m + wall_m / 2
        walls.append(Box((wall_m, chord_m, height_m),
                         (centre_r * math.cos(angle), centre_r * math.sin(angle), z0_m + height_m / 2),
                         (0.0, 0.0, angle), rgba))
    return walls


# ---- helpers ------------------------------------------------------------------------------------------
def _link_indices(client: int, body: int) -> tuple[dict[str, int], dict[str, int]]:
    links, joints = {}, {}
    for j in range(p.getNumJoints(body, physicsClientId=client)):
        info = p.getJointInfo(body, j, physicsClientId=client)
        joints[info[1].decode()] = j
        links[info[12].decode()] = j
    return links, joints


def _set_joint_resistance(client: int, body: int, joint: int, friction: float, damping: float) -> None:
    """Joint friction as a zero-velocity motor with force limit = friction (N or N m); plus damping."""
    p.setJointMotorControl2(body, joint, p.VELOCITY_CONTROL, targetVelocity=0.0, force=friction,
                            physicsClientId=client)
    p.changeDynamics(body, joint, jointDamping=damping, linearDamping=0.0, angularDamping=0.0,
                     physicsClientId=client)


def _set_friction(client: int, body: int, friction: float, links: list[int] | None = None) -> None:
    n_links = p.getNumJoints(body, physicsClientId=client)
    for link in links if links is not None else range(-1, n_links):
        p.changeDynamics(body, link, lateralFriction=friction, physicsClientId=client)


def _quat_yaw(yaw_rad: float) -> list[float]:
    return list(p.getQuaternionFromEuler([0.0, 0.0, yaw_rad]))


def body_pose(world: SimWorld, body: int) -> np.ndarray:
    """4x4 pose of a body's base frame in the base (world) frame."""
    # PyBullet reports a base's centre-of-mass frame; undo the URDF inertial offset to get the link frame.
    com_position, com_quat = p.getBasePositionAndOrientation(body, physicsClientId=world.client)
    dynamics = p.getDynamicsInfo(body, -1, physicsClientId=world.client)
    inv_position, inv_quat = p.invertTransform(dynamics[3], dynamics[4])
    position, quat = p.multiplyTransforms(com_position, com_quat, inv_position, inv_quat)
    return pose_to_matrix(np.asarray(position), np.asarray(quat))


def link_pose(world: SimWorld, body: int, link: int) -> np.ndarray:
    """4x4 pose of a link frame (the URDF link frame, not the inertial frame) in the base frame."""
    if link < 0:
        return body_pose(world, body)
    state = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=world.client)
    return pose_to_matrix(np.asarray(state[4]), np.asarray(state[5]))


def body_velocity(world: SimWorld, body: int) -> tuple[np.ndarray, np.ndarray]:
    linear, angular = p.getBaseVelocity(body, physicsClientId=world.client)
    return np.asarray(linear), np.asarray(angular)


def joint_position(world: SimWorld, body: int, joint: int) -> float:
    return float(p.getJointState(body, joint, physicsClientId=world.client)[0])


def set_joint_position(world: SimWorld, body: int, joint: int, value: float) -> None:
    """Teleport a joint (constructing test states); keeps the friction motor."""
    p.resetJointState(body, joint, value, 0.0, physicsClientId=world.client)


def contact_force_n(world: SimWorld, body_a: int, body_b: int, link_b: int | None = None) -> float:
    """Summed normal force between two bodies (optionally one link of body_b)."""
    kwargs = {} if link_b is None else {"linkIndexB": link_b}
    contacts = p.getContactPoints(body_a, body_b, physicsClientId=world.client, **kwargs)
    return float(sum(c[9] for c in contacts))


def robot_touches(world: SimWorld, body: int) -> bool:
    return len(p.getContactPoints(world.robot.body_id, body, physicsClientId=world.client)) > 0


def _register(world: SimWorld, *bodies: int) -> None:
    world.task_bodies.extend(bodies)
    world.camera.invalidate()  # new geometry: the raycast scene must be rebuilt


# ---- rigid objects --------------------------------------------------------------------------------------
@dataclass
class RigidObject:
    """A free (or static) rigid body: block, object to place, platform."""

    body_id: int
    size_m: tuple[float, float, float]
    mass_kg: float
    friction: float
    name: str = "object"

    def pose(self, world: SimWorld) -> np.ndarray:
        return body_pose(world, self.body_id)

    def position(self, world: SimWorld) -> np.ndarray:
        return self.pose(world)[:3, 3]

    def bottom_z_m(self, world: SimWorld) -> float:
        """Lowest z of the (possibly tilted) box."""
        pose = self.pose(world)
        half = np.asarray(self.size_m) / 2
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
        return float((corners @ pose[:3, :3].T + pose[:3, 3])[:, 2].min())

    def top_z_m(self, world: SimWorld) -> float:
        pose = self.pose(world)
        half = np.asarray(self.size_m) / 2
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
        return float((corners @ pose[:3, :3].T + pose[:3, 3])[:, 2].max())

    def speed_m_s(self, world: SimWorld) -> float:
        return float(np.linalg.norm(body_velocity(world, self.body_id)[0]))


def add_block(world: SimWorld, size_m: tuple[float, float, float], mass_kg: float, friction: float,
              position_m: tuple[float, float, float] | None = None, yaw_rad: float = 0.0,
              rgba: tuple[float, float, float, float] = (0.85, 0.2, 0.2, 1.0), name: str = "block") -> RigidObject:
    """A free box resting on the table at (x, y) (position z is ignored: it rests on z = 0)."""
    x, y = (0.45, 0.0) if position_m is None else position_m[:2]
    body = world.add_box(np.asarray(size_m), [x, y, size_m[2] / 2], mass_kg=mass_kg, rgba=rgba,
                         friction=friction, orientation=_quat_yaw(yaw_rad))
    # Small rolling/spinning friction: a resting box must not creep under solver noise.
    p.changeDynamics(body, -1, spinningFriction=0.001, rollingFriction=0.0001, physicsClientId=world.client)
    _register(world, body)
    return RigidObject(body, tuple(size_m), mass_kg, friction, name)


def add_platform(world: SimWorld, size_m: tuple[float, float, float], friction: float,
                 position_m: tuple[float, float], yaw_rad: float = 0.0,
                 rgba: tuple[float, float, float, float] = (0.25, 0.45, 0.8, 1.0)) -> RigidObject:
    """A static platform (mass 0 = fixed to the table) to stack onto."""
    body = world.add_box(np.asarray(size_m), [position_m[0], position_m[1], size_m[2] / 2], mass_kg=0.0,
                         rgba=rgba, friction=friction, orientation=_quat_yaw(yaw_rad))
    _register(world, body)
    return RigidObject(body, tuple(size_m), 0.0, friction, "platform")


# ---- lidded box ---------------------------------------------------------------------------------------
@dataclass
class LidBoxSpec:
    outer_size_m: tuple[float, float, float] = (0.16, 0.18, 0.08)   # x (depth), y (width), z (height w/o lid)
    wall_m: float = 0.008
    lid_thickness_m: float = 0.008
    body_mass_kg: float = 0.8
    lid_mass_kg: float = 0.10
    handle_size_m: tuple[float, float, float] = (0.022, 0.022, 0.035)  # knob on the lid: x, y (pinched), z
    handle_inset_m: float = 0.025        # handle centre from the lid's free (back) edge
    hinge_friction_nm: float = 0.05
    hinge_damping_nms: float = 0.05
    lid_max_rad: float = 2.0             # hinge stop (~115 deg): an opened lid rests against it
    fixed_base: bool = True              # a heavy box: pulling the lid must not drag it
    friction: float = 0.8
    handle_friction: float = 1.2         # rubber-coated knob


@dataclass
class LidBox:
    """Box with its hinge along the box's y axis at the front (-x, facing the robot when yaw = 0) top edge
    and the handle knob near the back edge: the lid opens upwards and towards the robot, so the wrist turns
    with it on the robot's side (a back hinge would leave the arm reaching over the rising lid). The handle
    link frame is the knob's centre; the lid link frame is the hinge (its -y axis is the joint axis)."""

    body_id: int
    lid_joint: int
    lid_link: int
    handle_link: int
    spec: LidBoxSpec

    def lid_angle_rad(self, world: SimWorld) -> float:
        return joint_position(world, self.body_id, self.lid_joint)

    def handle_pose(self, world: SimWorld) -> np.ndarray:
        return link_pose(world, self.body_id, self.handle_link)

    def base_pose(self, world: SimWorld) -> np.ndarray:
        return body_pose(world, self.body_id)

    def hinge_pose(self, world: SimWorld) -> np.ndarray:
        """Hinge frame = lid link frame; the joint axis is its -y axis."""
        return link_pose(world, self.body_id, self.lid_link)

    def inner_bounds_local_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Cavity (low, high) corners in the box base frame (origin at the bottom centre)."""
        sx, sy, sz = self.spec.outer_size_m
        w = self.spec.wall_m
        return np.array([-sx / 2 + w, -sy / 2 + w, w]), np.array([sx / 2 - w, sy / 2 - w, sz])


def lid_box_urdf(spec: LidBoxSpec) -> str:
    sx, sy, sz = spec.outer_size_m
    w, lt = spec.wall_m, spec.lid_thickness_m
    colour = (0.62, 0.45, 0.25, 1.0)
    body = [Box((sx, sy, w), (0, 0, w / 2), rgba=colour),
            Box((w, sy, sz - w), (sx / 2 - w / 2, 0, w + (sz - w) / 2), rgba=colour),
            Box((w, sy, sz - w), (-sx / 2 + w / 2, 0, w + (sz - w) / 2), rgba=colour),
            Box((sx - 2 * w, w, sz - w), (0, sy / 2 - w / 2, w + (sz - w) / 2), rgba=colour),
            Box((sx - 2 * w, w, sz - w), (0, -sy / 2 + w / 2, w + (sz - w) / 2), rgba=colour)]
    # Lid frame = hinge: at the front top edge; the lid extends towards +x. The joint axis is -y so that a
    # positive angle lifts the back edge.
    lid = [Box((sx, sy, lt), (sx / 2, 0, lt / 2), rgba=(0.72, 0.55, 0.32, 1.0))]
    hx, hy, hz = spec.handle_size_m
    handle_mass = 0.01
    xml = (link_xml("box_body", body, spec.body_mass_kg) + link_xml("lid", lid, spec.lid_mass_kg)
           + joint_xml("lid_hinge", "revolute", "box_body", "lid", (-sx / 2, 0, sz), (0, -1, 0), 0.0,
                       spec.lid_max_rad, damping=spec.hinge_damping_nms, friction=spec.hinge_friction_nm)
           + link_xml("lid_handle", [Box((hx, hy, hz), rgba=(0.15, 0.15, 0.15, 1.0))], handle_mass)
           + joint_xml("lid-handle", "fixed", "lid", "lid_handle", (sx - spec.handle_inset_m, 0, lt + hz / 2)))
    return xml


def add_lid_box(world: SimWorld, spec: LidBoxSpec, position_m: tuple[float, float], yaw_rad: float = 0.0,
                lid_angle_rad: float = 0.0) -> LidBox:
    path = write_urdf("lid_box", lid_box_urdf(spec))
    body = world.load_urdf(str(path), [position_m[0], position_m[1], 0.0], _quat_yaw(yaw_rad),
                           fixed=spec.fixed_base)
    links, joints = _link_indices(world.client, body)
    _set_friction(world.client, body, spec.friction)
    _set_friction(world.client, body, spec.handle_friction, [links["lid_handle"]])
    box = LidBox(body, joints["lid_hinge"], links["lid"], links["lid_handle"], spec)
    _set_joint_resistance(world.client, body, box.lid_joint, spec.hinge_friction_nm, spec.hinge_damping_nms)
    set_joint_position(world, body, box.lid_joint, lid_angle_rad)
    _register(world, body)
    return box


# ---- drawer cabinet -------------------------------------------------------------------------------------
@dataclass
class CabinetSpec:
    outer_size_m: tuple[float, float, float] = (0.24, 0.28, 0.13)   # x (depth), y (width), z (height)
    wall_m: float = 0.01
    drawer_height_m: float = 0.075       # drawer side walls
    drawer_clearance_m: float = 0.004
    drawer_mass_kg: float = 0.5
    cabinet_mass_kg: float = 6.0
    # Mushroom pull: a stem protruding from the front panel (pinched across y) ending in a wider cap, so a
    # pinch on the stem also hooks behind the cap when pulling (form closure, like a fingertip on a knob).
    # stem: x (protrusion; real bar handles stand 30-60 mm off the panel), y (pinched), z. At 36 mm the rigid
    # fingers (22 mm along it) cleared the panel by 4-7 mm, and a cloned pull policy 4-7 mm off hit it.
    handle_size_m: tuple[float, float, float] = (0.06, 0.02, 0.02)
    handle_cap_size_m: tuple[float, float, float] = (0.008, 0.036, 0.024)
    handle_friction: float = 1.2
    slide_friction_n: float = 3.0
    slide_damping_ns_m: float = 8.0
    travel_m: float = 0.16               # drawer stop
    fixed_base: bool = True              # a cabinet is furniture: screwed down / heavy
    friction: float = 0.8


@dataclass
class DrawerCabinet:
    """Cabinet whose front faces -x of its base frame (the robot when yaw = 0); the drawer slides out
    along -x (joint position = opening in metres). The handle link frame is the knob's centre."""

    body_id: int
    drawer_joint: int
    drawer_link: int
    handle_link: int
    spec: CabinetSpec

    def opening_m(self, world: SimWorld) -> float:
        return joint_position(world, self.body_id, self.drawer_joint)

    def handle_pose(self, world: SimWorld) -> np.ndarray:
        return link_pose(world, self.body_id, self.handle_link)

    def base_pose(self, world: SimWorld) -> np.ndarray:
        return body_pose(world, self.body_id)

    def drawer_pose(self, world: SimWorld) -> np.ndarray:
        """Drawer link frame: at the cabinet's bottom centre when closed, moves with the drawer."""
        return link_pose(world, self.body_id, self.drawer_link)

    def drawer_inner_bounds_local_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Drawer cavity (low, high) corners in the drawer link frame."""
        geometry = _drawer_geometry(self.spec)
        return geometry["inner_low"], geometry["inner_high"]


def _drawer_geometry(spec: CabinetSpec) -> dict[str, np.ndarray | float]:
    sx, sy, sz = spec.outer_size_m
    w, c = spec.wall_m, spec.drawer_clearance_m
    depth = sx - 2 * w - c                 # from just behind the front opening to the back wall (minus gap)
    width = sy - 2 * w - 2 * c
    z0 = w + c                             # drawer bottom rests just above the cabinet floor
    front_x = -sx / 2                      # drawer front panel sits flush with the cabinet front
    back_x = front_x + depth
    t = w * 0.8                            # drawer walls are thinner than the carcass
    return {"depth": depth, "width": width, "z0": z0, "front_x": front_x, "back_x": back_x, "t": t,
            "inner_low": np.array([front_x + t, -width / 2 + t, z0 + t]),
            "inner_high": np.array([back_x - t, width / 2 - t, z0 + spec.drawer_height_m])}


def cabinet_urdf(spec: CabinetSpec) -> str:
    sx, sy, sz = spec.outer_size_m
    w = spec.wall_m
    colour = (0.85, 0.82, 0.75, 1.0)
    carcass = [Box((sx, sy, w), (0, 0, w / 2), rgba=colour),                       # floor
               Box((sx, sy, w), (0, 0, sz - w / 2), rgba=colour),                  # top
               Box((w, sy, sz - 2 * w), (sx / 2 - w / 2, 0, sz / 2), rgba=colour),  # back
               Box((sx - w, w, sz - 2 * w), (-w / 2, sy / 2 - w / 2, sz / 2), rgba=colour),
               Box((sx - w, w, sz - 2 * w), (-w / 2, -sy / 2 + w / 2, sz / 2), rgba=colour)]
    g = _drawer_geometry(spec)
    depth, width, z0, front_x, t = g["depth"], g["width"], g["z0"], g["front_x"], g["t"]
    h = spec.drawer_height_m
    dcol = (0.55, 0.68, 0.8, 1.0)
    front_h = sz - 2 * w - 2 * spec.drawer_clearance_m
    drawer = [Box((depth, width, t), (front_x + depth / 2, 0, z0 + t / 2), rgba=dcol),              # bottom
              Box((t, sy - 2 * w - 0.002, front_h), (front_x + t / 2, 0, z0 + front_h / 2), rgba=dcol),  # front
              Box((t, width, h), (front_x + depth - t / 2, 0, z0 + h / 2), rgba=dcol),              # back
              Box((depth, t, h), (front_x + depth / 2, width / 2 - t / 2, z0 + h / 2), rgba=dcol),
              Box((depth, t, h), (front_x + depth / 2, -width / 2 + t / 2, z0 + h / 2), rgba=dcol)]
    hx, hy, hz = spec.handle_size_m
    cx = spec.handle_cap_size_m[0]
    # Handle frame = centre of the stem, where the pads pinch; the cap lies beyond it along -x.
    handle = [Box((hx, hy, hz), rgba=(0.15, 0.15, 0.15, 1.0)),
              Box(tuple(spec.handle_cap_size_m), (-hx / 2 - cx / 2, 0, 0), rgba=(0.1, 0.1, 0.1, 1.0))]
    handle_xyz = (front_x - hx / 2, 0.0, z0 + front_h / 2)
    return (link_xml("cabinet", carcass, spec.cabinet_mass_kg) + link_xml("drawer", drawer, spec.drawer_mass_kg)
            + joint_xml("drawer_slide", "prismatic", "cabinet", "drawer", (0, 0, 0), (-1, 0, 0), 0.0, spec.travel_m,
                        damping=spec.slide_damping_ns_m, friction=spec.slide_friction_n)
            + link_xml("drawer_handle", handle, 0.02)
            + joint_xml("drawer-handle", "fixed", "drawer", "drawer_handle", handle_xyz))


def add_drawer_cabinet(world: SimWorld, spec: CabinetSpec, position_m: tuple[float, float], yaw_rad: float = 0.0,
                       opening_m: float = 0.0) -> DrawerCabinet:
    path = write_urdf("drawer_cabinet", cabinet_urdf(spec))
    body = world.load_urdf(str(path), [position_m[0], position_m[1], 0.0], _quat_yaw(yaw_rad),
                           fixed=spec.fixed_base)
    links, joints = _link_indices(world.client, body)
    _set_friction(world.client, body, spec.friction)
    _set_friction(world.client, body, spec.handle_friction, [links["drawer_handle"]])
    cabinet = DrawerCabinet(body, joints["drawer_slide"], links["drawer"], links["drawer_handle"], spec)
    _set_joint_resistance(world.client, body, cabinet.drawer_joint, spec.slide_friction_n, spec.slide_damping_ns_m)
    set_joint_position(world, body, cabinet.drawer_joint, opening_m)
    _register(world, body)
    return cabinet


# ---- cup with a ball, bowl --------------------------------------------------------------------------------
@dataclass
class CupSpec:
    inner_radius_m: float = 0.026
    wall_m: float = 0.004
    height_m: float = 0.08
    mass_kg: float = 0.08
    segments: int = 12
    friction: float = 0.8
    ball_radius_m: float = 0.012
    ball_mass_kg: float = 0.01
    ball_friction: float = 0.4


@dataclass
class CupWithBall:
    """Cup (origin at the bottom centre, axis = +z) and a ball resting inside it."""

    cup_id: int
    ball_id: int
    spec: CupSpec

    def pose(self, world: SimWorld) -> np.ndarray:
        return body_pose(world, self.cup_id)

    def position(self, world: SimWorld) -> np.ndarray:
        return self.pose(world)[:3, 3]

    def ball_position(self, world: SimWorld) -> np.ndarray:
        return body_pose(world, self.ball_id)[:3, 3]

    def ball_speed_m_s(self, world: SimWorld) -> float:
        return float(np.linalg.norm(body_velocity(world, self.ball_id)[0]))

    def outer_radius_m(self) -> float:
        return self.spec.inner_radius_m + self.spec.wall_m

    def tilt_rad(self, world: SimWorld) -> float:
        """Angle between the cup axis and world up."""
        return float(np.arccos(np.clip(self.pose(world)[2, 2], -1.0, 1.0)))

    def ball_in_cup(self, world: SimWorld) -> bool:
        local = np.linalg.inv(self.pose(world)) @ np.append(self.ball_position(world), 1.0)
        return bool(np.hypot(local[0], local[1]) < self.spec.inner_radius_m + 1e-3
                    and -1e-3 < local[2] < self.spec.height_m)


def cup_urdf(spec: CupSpec) -> str:
    colour = (0.95, 0.95, 0.95, 1.0)
    outer = spec.inner_radius_m + spec.wall_m
    parts: list[Box | Cylinder] = [Cylinder(outer, spec.wall_m, (0, 0, spec.wall_m / 2), colour)]
    parts += ring_walls(spec.inner_radius_m, spec.wall_m, spec.height_m - spec.wall_m, spec.wall_m,
                        spec.segments, colour)
    return link_xml("cup", parts, spec.mass_kg)


def add_cup_with_ball(world: SimWorld, spec: CupSpec, position_m: tuple[float, float],
                      yaw_rad: float = 0.0) -> CupWithBall:
    path = write_urdf("cup", cup_urdf(spec))
    cup = world.load_urdf(str(path), [position_m[0], position_m[1], 0.0], _quat_yaw(yaw_rad), fixed=False)
    _set_friction(world.client, cup, spec.friction)
    ball_z = spec.wall_m + spec.ball_radius_m + 0.001
    ball = world.add_sphere(spec.ball_radius_m, [position_m[0], position_m[1], ball_z], mass_kg=spec.ball_mass_kg,
                            rgba=(0.95, 0.55, 0.1, 1.0), friction=spec.ball_friction)
    # No bounce, a little rolling resistance: a ball that comes to rest in a bowl stays there.
    p.changeDynamics(ball, -1, restitution=0.0, rollingFriction=0.0005, spinningFriction=0.0005,
                     physicsClientId=world.client)
    _register(world, cup, ball)
    return CupWithBall(cup, ball, spec)


@dataclass
class BowlSpec:
    inner_radius_m: float = 0.075
    wall_m: float = 0.006
    height_m: float = 0.05
    mass_kg: float = 0.35
    segments: int = 16
    friction: float = 0.8
    fixed_base: bool = False


@dataclass
class Bowl:
    body_id: int
    spec: BowlSpec

    def pose(self, world: SimWorld) -> np.ndarray:
        return body_pose(world, self.body_id)

    def position(self, world: SimWorld) -> np.ndarray:
        return self.pose(world)[:3, 3]

    def rim_z_m(self, world: SimWorld) -> float:
        return float(self.position(world)[2] + self.spec.height_m)

    def contains_point(self, world: SimWorld, point_m: np.ndarray, margin_m: float = 0.0) -> bool:
        local = np.linalg.inv(self.pose(world)) @ np.append(point_m, 1.0)
        return bool(np.hypot(local[0], local[1]) < self.spec.inner_radius_m - margin_m
                    and 0.0 < local[2] < self.spec.height_m)


def bowl_urdf(spec: BowlSpec) -> str:
    colour = (0.3, 0.65, 0.35, 1.0)
    outer = spec.inner_radius_m + spec.wall_m
    parts: list[Box | Cylinder] = [Cylinder(outer, spec.wall_m, (0, 0, spec.wall_m / 2), colour)]
    parts += ring_walls(spec.inner_radius_m, spec.wall_m, spec.height_m - spec.wall_m, spec.wall_m,
                        spec.segments, colour)
    return link_xml("bowl", parts, spec.mass_kg)


def add_bowl(world: SimWorld, spec: BowlSpec, position_m: tuple[float, float]) -> Bowl:
    path = write_urdf("bowl", bowl_urdf(spec))
    body = world.load_urdf(str(path), [position_m[0], position_m[1], 0.0], fixed=spec.fixed_base)
    _set_friction(world.client, body, spec.friction)
    _register(world, body)
    return Bowl(body, spec)


__all__ = [
    "Box", "Cylinder", "RigidObject", "LidBox", "LidBoxSpec", "DrawerCabinet", "CabinetSpec", "CupWithBall",
    "CupSpec", "Bowl", "BowlSpec", "add_block", "add_platform", "add_lid_box", "add_drawer_cabinet",
    "add_cup_with_ball", "add_bowl", "body_pose", "link_pose", "joint_position", "set_joint_position",
    "contact_force_n", "robot_touches", "write_urdf",
]
