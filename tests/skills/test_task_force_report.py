"""The long-horizon force figure of `vtdp skills report --vask-episodes` (Skills v2 item 9)."""

import json

import pytest

from sim_bridge.contacts import ContactAccounting
from vtdp_ros.skills.executor.results import EpisodeResult, StepRecord
from vtdp_ros.skills.report import load_vask_force_samples, plot_vask_forces


def _execution(pad_forces_n: list[float], hand_means_n: list[float]) -> dict:
    """A real EpisodeResult's dict (what `vtdp vask run --episodes-out` writes) with these contact steps."""
    record = StepRecord(0, "grasp", "learned (SAC)", "success", len(pad_forces_n),
                        contact_forces_n={"left_pad": list(pad_forces_n)})
    for mean_n in hand_means_n:
        record.hand_forces.add(ContactAccounting(max_hand_object_force_n=mean_n + 1.0, mean_hand_object_force_n=mean_n))
    return EpisodeResult("OS", "p0", [record], True, len(pad_forces_n), 0, 0, None).to_dict()


def test_samples_come_from_the_episode_files_and_the_figure_is_written(tmp_path):
    strong = [{"seed": 0, "planned": True, "execution": _execution([6.0, 7.0, 8.0], [12.0, 14.0])}]
    gentle = [{"seed": 0, "planned": True, "execution": _execution([2.0, 3.0], [5.0])},
              {"seed": 1, "planned": False, "plan_error": "no plan"}]
    (tmp_path / "OS_no_force_penalty.json").write_text(json.dumps(strong))
    (tmp_path / "OS_force_penalty.json").write_text(json.dumps(gentle))
    (tmp_path / "notes.json").write_text("{}")   # not a <TASK>_<variant> file: ignored
    samples = load_vask_force_samples(tmp_path)
    assert samples == {"OS": {"force_penalty": {"pad": [2.0, 3.0], "hand": [5.0]},
                              "no_force_penalty": {"pad": [6.0, 7.0, 8.0], "hand": [12.0, 14.0]}}}
    path = plot_vask_forces(samples, tmp_path / "out" / "task_contact_forces.png")
    assert path.stat().st_size > 10_000


def test_old_or_foreign_files_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="no <TASK>_force_penalty.json"):
        load_vask_force_samples(tmp_path)
    (tmp_path / "OS_force_penalty.json").write_text(json.dumps([{"seed": 3, "execution": {"task": "OS"}}]))
    with pytest.raises(ValueError, match="seed 3 has no contact_force_samples_n"):
        load_vask_force_samples(tmp_path)
    (tmp_path / "OS_force_penalty.json").write_text("{not json")
    with pytest.raises(ValueError, match="not a `vtdp vask run --episodes-out` file"):
        load_vask_force_samples(tmp_path)
