"""The privileged reference oracle solves one episode of each task (the full figures: `vtdp tasks check`)."""

import pytest

from sim_bridge.tasks import TASK_NAMES
from sim_bridge.tasks.reference import run_reference
from sim_bridge.world import SimWorld


@pytest.fixture(scope="module")
def world():
    with SimWorld(seed=0) as sim:
        yield sim


@pytest.mark.parametrize("name", TASK_NAMES)
def test_reference_solves_the_task_through_every_subgoal(world, name):
    reached: set[str] = set()

    def observe(task):
        reached.update(k for k, v in task.subgoals().items() if v)

    result = run_reference(world, name, seed=0, observer=observe)
    assert result.success, result
    assert result.protective_stop is None and not world.protective_stop, result.protective_stop
    assert result.steps <= world.task.max_steps
    assert world.task.success()
    # Every sub-goal the executor judges transitions by is actually passed through on the way.
    assert reached >= set(world.task.subgoals()) - {"ball_in_cup"}, set(world.task.subgoals()) - reached


@pytest.mark.parametrize("name", TASK_NAMES)
@pytest.mark.parametrize("seed", [1, 2])
def test_reference_is_gentle_enough_for_the_protective_stop(world, name, seed):
    """Further seeds (randomized mass, friction, pose): solved with no protective stop, the hand in contact."""
    result = run_reference(world, name, seed=seed)
    assert result.protective_stop is None, result.protective_stop
    assert result.success, result
    limits = world.protective_stop_limits
    assert 0.0 < result.max_hand_force_n <= limits.max_hand_object_force_n
    assert result.max_environment_force_n <= limits.max_environment_force_n
    assert 0.0 < result.mean_hand_force_n <= result.max_hand_force_n


def test_a_protective_stop_ends_the_reference_episode_as_a_failure():
    from sim_bridge.contacts import ProtectiveStopLimits

    # A 2 N crush limit: the first pinch of the block trips it; the script stops there, not at max_steps.
    with SimWorld(seed=0, protective_stop=ProtectiveStopLimits(max_hand_object_force_n=2.0)) as sim:
        result = run_reference(sim, "OS", seed=0)
        assert not result.success
        assert result.protective_stop is not None and result.protective_stop["reason"] == "hand_object_force"
        assert "protective stop" in result.error
        assert result.steps < sim.task.max_steps


def test_tasks_cli_check_prints_the_json_figures(capsys):
    import json

    from vtdp_ros.cli import main

    assert main(["tasks", "check", "--task", "OS", "--episodes", "1", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert figures["task"] == "OS" and figures["episodes"] == 1 and figures["success_rate"] == 1.0
    assert figures["protective_stops"] == 0
    assert 0.0 < figures["mean_hand_force_n"] <= figures["max_hand_force_n"] <= 40.0
    assert figures["max_environment_force_n"] <= 150.0


def test_tasks_cli_render_writes_a_png(tmp_path):
    import cv2

    from vtdp_ros.cli import main

    out = tmp_path / "scene.png"
    assert main(["tasks", "render", "--task", "CP", "--out", str(out), "--width", "160", "--height", "120"]) == 0
    image = cv2.imread(str(out))
    assert image.shape == (120, 160, 3) and image.std() > 5
