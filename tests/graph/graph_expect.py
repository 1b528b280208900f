"""What the graph configs declare: published topics and their rates (shared by the graph tests)."""

from __future__ import annotations

import yaml

from graph.harness import REPO
from msgs_py import topics as T
from sim_bridge.config import load_cell_config

SIM = "config/graphs/sim.yaml"
LOCKSTEP = "config/graphs/sim_lockstep.yaml"
PUBLISHED_GROUPS = ("sim_robot", "sim_tactile", "sim_camera", "merger")


def declared_rates_hz(config: str) -> dict[str, float]:
    """Rate of every published topic as the configuration declares it."""
    params = yaml.safe_load((REPO / config).read_text())["parameters"]
    control_hz = float(load_cell_config().robot.control.control_hz)
    tactile_hz = float(params["sim_tactile"]["rate_hz"])
    camera_hz = float(params["sim_depth_camera"]["rate_hz"])
    rates = {s.name: control_hz for s in T.GROUPS["sim_robot"]}
    rates.update({s.name: tactile_hz for s in T.GROUPS["sim_tactile"]})
    rates.update({s.name: camera_hz for s in T.GROUPS["sim_camera"]})
    rates[T.POLICY_VISUAL.name] = camera_hz
    rates[T.POLICY_TACTILE.name] = tactile_hz
    del rates[T.CAMERA_EXTRINSICS.name]  # latched, published once
    return rates
