"""vtdp_ros: ament_python package; also a plain setuptools package installed into .venv."""

import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "vtdp_ros"
# not installed: training logs and the large training-only files (gitignored)
_SKIP = ("events.out.tfevents", "replay_buffer.pkl", "/checkpoints/", "__pycache__")


def _tree(top: str) -> list[tuple[str, list[str]]]:
    """data_files entries installing the folder ``top`` as share/vtdp_ros/<top>/... (sim_bridge.resources
    finds it there: the ament index, or share/ beside the install prefix)."""
    entries = []
    for folder, _dirs, files in sorted(os.walk(top)):
        paths = sorted(os.path.join(folder, name) for name in files)
        keep = [path for path in paths if not any(skip in path.replace(os.sep, "/") + "/" for skip in _SKIP)]
        if keep:
            entries.append((f"share/{PACKAGE}/{folder}", keep))
    return entries


NODES = [
    "sim_cell_node",
    "sim_robot_node",
    "sim_tactile_node",
    "sim_depth_camera_node",
    "twin_merger_node",
    "recorder_node",
    "vlm_planner_node",
    "policy_node",
    "skill_executor_node",
    "viewer_node",
    # the real cell's drivers and command path (config/real_cell.yaml)
    "safety_node",
    "ur_rtde_node",
    "realsense_node",
    "gripper_node",
    "kinematics_node",
    "teleop_node",
    "gelsight_node",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["vtdp_ros*", "sim_bridge*", "msgs_py*", "launch_scripts*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        *_tree("config"),
        *_tree("models"),
        ("share/" + PACKAGE + "/launch_scripts", sorted(glob("launch_scripts/*.py"))),
    ],
    python_requires=">=3.11",
    entry_points={
        "console_scripts": ["vtdp = vtdp_ros.cli:main"]
        + [f"{node} = vtdp_ros.nodes.{node}:main" for node in NODES]
        # the launch scripts as executables too: `ros2 run vtdp_ros real_graph --drivers vendor`
        + [f"{script} = launch_scripts.{script}:main" for script in ("sim_graph", "real_graph")],
    },
)
