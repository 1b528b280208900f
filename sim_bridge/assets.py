"""Robot description: the real UR5 URDF + meshes from example-robot-data, with our tactile gripper.

example-robot-data's URDF references meshes as package://example-robot-data/...; PyBullet cannot
resolve package:// URIs, so they are rewritten to absolute paths at load time. The gripper (a
parallel gripper carrying two GelSight Mini gel pads) is appended to tool0.
"""

from __future__ import annotations

import hashlib
import re
import tempfile
from pathlib import Path

import numpy as np

from sim_bridge.config import ConfigError, GelSightConfig, GripperConfig
from sim_bridge.transforms import matrix_to_rpy

PAD_ROTATIONS = {
    # Columns: pad x (along the finger = tool0 z), pad y, pad z (gel normal, towards the object).
    "left": np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]),
    "right": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
}
FINGER_SIDE = {"left": 1.0, "right": -1.0}  # left finger opens along +tool0 y
FINGER_BASE_Z_M = 0.05                      # finger joints sit at the bottom of the gripper body
FINGER_THICKNESS_M = 0.008
PAD_BACKING_M = 0.001


def example_robot_data_dir() -> Path:
    try:
        import example_robot_data  # noqa: F401  # the cmeel package puts data under cmeel.prefix
    except ImportError:
        pass
    import sysconfig

    candidates = [Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share/example-robot-data"]
    for candidate in candidates:
        if (candidate / "robots/ur_description/urdf/ur5_robot.urdf").is_file():
            return candidate
    raise FileNotFoundError(
        "example-robot-data's UR5 URDF was not found; install the pinned requirements (make venv)"
    )


def _rewrite_package_uris(urdf_text: str, data_dir: Path) -> str:
    return re.sub(r"package://example-robot-data/", str(data_dir) + "/", urdf_text)


def _origin(xyz: np.ndarray, rotation: np.ndarray | None = None) -> str:
    rpy = np.zeros(3) if rotation is None else matrix_to_rpy(rotation)
    return (f'<origin xyz="{xyz[0]:.6f} {xyz[1]:.6f} {xyz[2]:.6f}" '
            f'rpy="{rpy[0]:.9f} {rpy[1]:.9f} {rpy[2]:.9f}"/>')


def _box_link(name: str, size: tuple[float, float, float], center: np.ndarray, mass_kg: float,
              rgba: str) -> str:
    ixx = mass_kg / 12.0 * (size[1] ** 2 + size[2] ** 2)
    iyy = mass_kg / 12.0 * (size[0] ** 2 + size[2] ** 2)
    izz = mass_kg / 12.0 * (size[0] ** 2 + size[1] ** 2)
    geometry = f'<geometry><box size="{size[0]:.6f} {size[1]:.6f} {size[2]:.6f}"/></geometry>'
    return f"""
  <link name="{name}">
    <inertial>{_origin(center)}<mass value="{mass_kg}"/>
      <inertia ixx="{ixx:.3e}" ixy="0" ixz="0" iyy="{iyy:.3e}" iyz="0" izz="{izz:.3e}"/></inertial>
    <visual>{_origin(center)}{geometry}<material name="{name}_mat"><color rgba="{rgba}"/></material></visual>
    <collision>{_origin(center)}{geometry}</collision>
  </link>"""


def gripper_urdf(gripper: GripperConfig, gelsight: GelSightConfig) -> str:
    """URDF fragment: gripper body on tool0, two prismatic fingers, one gel pad per finger, TCP frame."""
    pad_length_m, pad_width_m = gelsight.sensing_area_m
    pad_depth_m = gelsight.gel_thickness_m + PAD_BACKING_M
    tcp_z = gripper.tcp_offset_from_tool0_m
    finger_length_m = tcp_z + 0.015 - FINGER_BASE_Z_M
    half_width_max = gripper.width_max_m / 2.0
    parts = [_box_link("gripper_body", (0.05, 0.11, FINGER_BASE_Z_M), np.array([0, 0, FINGER_BASE_Z_M / 2]),
                       0.6, "0.15 0.15 0.15 1"),
             f"""
  <joint name="tool0-gripper_body" type="fixed"><parent link="tool0"/><child link="gripper_body"/>
    {_origin(np.zeros(3))}</joint>"""]
    for pad in gelsight.pad_names:
        side = FINGER_SIDE[pad]
        finger_center = np.array([0.0, side * (pad_depth_m + FINGER_THICKNESS_M / 2), finger_length_m / 2])
        parts.append(_box_link(f"{pad}_finger", (0.022, FINGER_THICKNESS_M, finger_length_m), finger_center,
                               gripper.finger_mass_kg, "0.3 0.3 0.3 1"))
        parts.append(f"""
  <joint name="{pad}_finger_joint" type="prismatic"><parent link="gripper_body"/><child link="{pad}_finger"/>
    {_origin(np.array([0.0, 0.0, FINGER_BASE_Z_M]))}<axis xyz="0 {side:.0f} 0"/>
    <limit lower="{gripper.width_min_m / 2:.6f}" upper="{half_width_max:.6f}"
           effort="{gripper.max_grip_force_n}" velocity="{gripper.finger_speed_m_s}"/>
    <dynamics damping="0.0" friction="0.0"/></joint>""")
        # Pad frame origin = centre of the gel's undeformed surface; the gel lies behind it (-z).
        parts.append(_box_link(f"{pad}_gelsight_pad", (pad_length_m, pad_width_m, pad_depth_m),
                               np.array([0.0, 0.0, -pad_depth_m / 2]), 0.01, "0.85 0.85 0.9 1"))
        pad_origin = np.array([0.0, 0.0, tcp_z - FINGER_BASE_Z_M])
        parts.append(f"""
  <joint name="{pad}_finger-{pad}_gelsight_pad" type="fixed"><parent link="{pad}_finger"/>
    <child link="{pad}_gelsight_pad"/>{_origin(pad_origin, PAD_ROTATIONS[pad])}</joint>""")
    parts.append("""
  <link name="tcp"><inertial><mass value="0.001"/>
    <inertia ixx="1e-9" ixy="0" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"/></inertial></link>
  <joint name="tool0-tcp" type="fixed"><parent link="tool0"/><child link="tcp"/>""" +
                 _origin(np.array([0.0, 0.0, tcp_z])) + "</joint>")
    return "".join(parts)


def build_robot_urdf(gripper: GripperConfig, gelsight: GelSightConfig, cache_dir: Path | None = None) -> Path:
    """Write (once per configuration) the combined UR5 + tactile gripper URDF and return its path."""
    data_dir = example_robot_data_dir()
    source = (data_dir / "robots/ur_description/urdf/ur5_robot.urdf").read_text()
    source = _rewrite_package_uris(source, data_dir)
    closing = source.rfind("</robot>")
    if closing < 0:
        raise ConfigError("ur5_robot.urdf has no closing </robot> tag")
    text = source[:closing] + gripper_urdf(gripper, gelsight) + "\n</robot>\n"
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    cache_dir = cache_dir or Path(tempfile.gettempdir()) / "vtdp_urdf"
    cache_dir.mkdir(parents=True, exist_ok=True)
    path = cache_dir / f"ur5_tactile_gripper_{digest}.urdf"
    if not path.exists():
        tmp = path.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(path)
    return path
