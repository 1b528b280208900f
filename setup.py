"""vtdp_ros: ament_python package; also a plain setuptools package installed into .venv."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "vtdp_ros"

NODES = [
    "sim_cell_node",
    "sim_robot_node",
    "sim_tactile_node",
    "sim_depth_camera_node",
    "twin_merger_node",
    "recorder_node",
    "vlm_planner_node",
    "policy_node",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["vtdp_ros*", "sim_bridge*", "msgs_py*", "launch_scripts*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
        ("share/" + PACKAGE + "/config/tasks", glob("config/tasks/*.yaml")),
        ("share/" + PACKAGE + "/config/graphs", glob("config/graphs/*.yaml")),
    ],
    python_requires=">=3.11",
    entry_points={
        "console_scripts": ["vtdp = vtdp_ros.cli:main"]
        + [f"{node} = vtdp_ros.nodes.{node}:main" for node in NODES],
    },
)
