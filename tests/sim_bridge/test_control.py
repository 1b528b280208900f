"""The 7-D command path: validation of bad input, clipping to the configured per-step bounds."""

import numpy as np
import pytest

from sim_bridge.world import SimWorld


@pytest.fixture(scope="module")
def world():
    with SimWorld(seed=0) as sim:
        yield sim


@pytest.mark.parametrize("bad, fragment", [
    ([0, 0, float("nan"), 0, 0, 0, 0], "az"),
    ([0, 0, 0, float("inf"), 0, 0, 0], "arx"),
    ([0, 0, 0, 0, 0, 0], "7 components"),
    ([0] * 8, "7 components"),
])
def test_bad_actions_raise_value_error_naming_the_problem(world, bad, fragment):
    with pytest.raises(ValueError, match=fragment):
        world.step(np.asarray(bad, dtype=float))


def test_out_of_limit_commands_are_clipped_and_reported(world):
    world.reset(seed=0)
    control = world.config.robot.control
    result = world.step(np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert result.clipped and result.clipped_axes == ["ax"]
    assert result.executed_action[0] == pytest.approx(control.max_translation_m)
    result = world.step(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0, -0.5]))
    assert set(result.clipped_axes) == {"arz", "ac"}
    assert result.executed_action[5] == pytest.approx(control.max_rotation_rad)
    assert result.executed_action[6] == pytest.approx(-control.max_gripper_delta_m)
    within = world.step(np.array([0.001, 0.0, 0.0, 0.0, 0.0, 0.01, 0.0]))
    assert not within.clipped and np.allclose(within.executed_action, [0.001, 0, 0, 0, 0, 0.01, 0])


def test_gripper_width_limit_clips_the_reported_delta(world):
    world.reset(seed=0)  # starts fully open: opening further cannot happen
    result = world.step(np.array([0, 0, 0, 0, 0, 0, 0.004]))
    assert result.clipped and result.clipped_axes == ["ac"] and result.executed_action[6] == 0.0
