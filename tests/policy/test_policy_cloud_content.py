"""The policy's visual cloud, as recorded and as evaluated, shows the task objects, not the table's depth noise.

With the merger's crop floor at 5 mm, ~220 of the 256 points of an OS reset were D415 noise on the table top and
the block got 4-7 points; the VT-DP checkpoints trained on those clouds reached the same place whatever the
block's position (README, VT-DP).
"""

from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.world import SimWorld
from vtdp_ros.datagen.recording import load_datagen_config
from vtdp_ros.eval.closed_loop import PolicyObserver
from vtdp_ros.graph.cell import SimCellCore
from vtdp_ros.graph.config import load_safety


def _points_over(cloud: np.ndarray, centre: np.ndarray, size_m: tuple[float, float, float]) -> int:
    half = np.asarray(size_m)[:2] / 2 + 0.01  # 1 cm margin: depth noise on the edges
    return int((np.abs(cloud[:, :2] - centre[:2]) <= half).all(axis=1).sum())


@pytest.mark.parametrize("seed", [1000, 1001])
def test_os_policy_cloud_is_block_and_platform_not_table_noise(seed: int) -> None:
    settings = load_datagen_config().merger
    floor_m = float(settings.region.box_min_m[2])
    with SimWorld(seed=seed) as world:
        core = SimCellCore(world, load_safety(), "lockstep")
        core.reset("OS", seed)
        obs, _ = PolicyObserver(core, settings, None).observe()
        cloud = obs["point_cloud"]
        block, platform = world.task.block, world.task.platform
        on_block = _points_over(cloud, block.position(world), block.size_m)
        on_platform = _points_over(cloud, platform.position(world), platform.size_m)
    assert cloud.shape == (256, 3)
    assert floor_m >= 0.01, f"crop floor {floor_m} m is inside the table's depth noise"
    assert (cloud[:, 2] >= floor_m - 1e-6).all()
    # measured: 37-53 block and 146-171 platform points (4-7 and 17-25 with the 5 mm floor)
    assert on_block >= 25, f"only {on_block} of 256 points on the block"
    assert on_platform >= 80, f"only {on_platform} of 256 points on the platform"
