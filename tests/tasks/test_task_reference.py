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
    assert result.steps <= world.task.max_steps
    assert world.task.success()
    # Every sub-goal the executor judges transitions by is actually passed through on the way.
    assert reached >= set(world.task.subgoals()) - {"ball_in_cup"}, set(world.task.subgoals()) - reached


def test_tasks_cli_check_prints_the_json_figures(capsys):
    import json

    from vtdp_ros.cli import main

    assert main(["tasks", "check", "--task", "OS", "--episodes", "1", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert figures["task"] == "OS" and figures["episodes"] == 1 and figures["success_rate"] == 1.0


def test_tasks_cli_render_writes_a_png(tmp_path):
    import cv2

    from vtdp_ros.cli import main

    out = tmp_path / "scene.png"
    assert main(["tasks", "render", "--task", "CP", "--out", str(out), "--width", "160", "--height", "120"]) == 0
    image = cv2.imread(str(out))
    assert image.shape == (120, 160, 3) and image.std() > 5
