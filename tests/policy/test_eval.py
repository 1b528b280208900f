"""In-process closed-loop evaluation: the eval JSON of a (random, tiny) policy over a few control steps, the
observation matches the dataset layout, and evaluation seeds may not overlap the demo seeds."""

from __future__ import annotations

import pytest
import torch

from tests.policy.test_model import SHAPES, TINY
from vtdp_ros.eval.closed_loop import evaluate
from vtdp_ros.policy.checkpoint import save_checkpoint
from vtdp_ros.policy.policy import make_policy

KEYS = {"task", "method", "episodes", "success_rate", "avg_success_path_length", "avg_contact_force_n",
        "avg_hand_force_n", "protective_stops", "inference_hz"}


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    policy = make_policy(TINY, SHAPES)
    return save_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.safetensors", policy, policy)


def test_eval_json(checkpoint):
    figures = evaluate("OS", "vtdp", checkpoint, episodes=1, seed=500, max_steps=5, threads=1)
    assert KEYS <= set(figures)
    assert figures["episodes"] == 1 and figures["seeds"] == [500] and figures["inference_hz"] > 0
    assert figures["success_rate"] == 0.0 and figures["avg_success_path_length"] is None  # 5 random steps
    assert isinstance(figures["protective_stops"], int)
    # the task's sub-goals, in its order: 5 random steps from home grasp nothing
    assert list(figures["subgoal_reached_rates"]) == ["block_grasped", "block_lifted", "block_above_platform",
                                                      "block_on_platform"]
    assert figures["subgoal_reached_rates"]["block_grasped"] == 0.0 and figures["episode_subgoals_reached"] == [[]]
    assert figures["subgoal_end_rates"] == dict.fromkeys(figures["subgoal_reached_rates"], 0.0)


def test_eval_refuses_demo_seeds_and_wrong_method(checkpoint):
    with pytest.raises(ValueError, match="overlap the demo seeds"):
        evaluate("OS", "vtdp", checkpoint, episodes=5, seed=66)
    with pytest.raises(ValueError, match="needs a dp3 checkpoint"):
        evaluate("OS", "dp3", checkpoint, episodes=1, seed=500)


def test_eval_refuses_the_checkpoints_own_demo_seeds(checkpoint, tmp_path):
    """Seeds of the checkpoint's training demos (its info's demo_seeds, as `vtdp policy train` writes them) are
    refused; the rest of the range is not checked against them."""
    from vtdp_ros.eval.closed_loop import checkpoint_demo_seeds
    from vtdp_ros.policy.checkpoint import load_policy

    policy = load_policy(checkpoint)
    trained = save_checkpoint(tmp_path / "trained.safetensors", policy, policy,
                              {"data": str(tmp_path / "gone.zarr"), "demo_seeds": [0, 1, 120, 139]})
    assert checkpoint_demo_seeds(trained) == [0, 1, 120, 139]
    with pytest.raises(ValueError, match="training demos"):
        evaluate("OS", "vtdp", trained, episodes=30, seed=110)
    # info without demo_seeds and a dataset that no longer exists: nothing known beyond the fixed range
    old = save_checkpoint(tmp_path / "old.safetensors", policy, policy, {"data": str(tmp_path / "gone.zarr")})
    assert checkpoint_demo_seeds(old) == []


def test_summary_names_what_stopped_the_robot():
    from vtdp_ros.eval.closed_loop import summarize

    def episode(seed, stop):
        return {"seed": seed, "success": stop is None, "steps": 10, "contact_forces_n": [1.0],
                "hand_step_means_n": [2.0], "max_hand_force_n": 3.0, "protective_stop": stop, "predict_s": [0.01],
                "safety_flags": {}}

    finger = {"reason": "hand_object_force", "force_n": 46.4, "limit_n": 40.0, "link": "right_finger",
              "sim_time_s": 6.2, "step": 114, "tcp_z_m": 0.059}
    table = {**finger, "reason": "environment_force", "force_n": 178.0, "limit_n": 150.0}
    figures = summarize("CP", "vtdp", [episode(1000, finger), episode(1001, None), episode(1002, finger),
                                       episode(1003, table)])
    assert figures["protective_stops"] == 3
    assert figures["protective_stop_causes"] == {"hand_object_force:right_finger": 2,
                                                 "environment_force:right_finger": 1}
    assert figures["episode_protective_stops"][1] is None and figures["episode_protective_stops"][0]["step"] == 114


def test_eval_executes_the_asked_share_of_each_chunk(checkpoint):
    one = evaluate("OS", "vtdp", checkpoint, episodes=1, seed=500, max_steps=4, threads=1, n_action_steps=1)
    default = evaluate("OS", "vtdp", checkpoint, episodes=1, seed=500, max_steps=4, threads=1)
    assert one["n_action_steps"] == 1 and default["n_action_steps"] == TINY.n_action_steps
    with pytest.raises(ValueError, match="n_action_steps must be 1.."):
        evaluate("OS", "vtdp", checkpoint, episodes=1, seed=500, max_steps=4, threads=1, n_action_steps=99)


def test_an_episode_does_not_depend_on_the_episodes_before_it(checkpoint, monkeypatch):
    # One world for a worker's episodes let CP seed 1020 come out differently as a world's 6th and 21st episode
    # (README); too long a run for the suite, so the contract is checked directly: one fresh world per episode.
    import sim_bridge.world as world_module
    from vtdp_ros.eval.closed_loop import evaluate_seeds

    built: list[int] = []

    class CountingWorld(world_module.SimWorld):
        def __init__(self, *args, **kwargs):
            built.append(kwargs.get("seed", args[0] if args else None))
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(world_module, "SimWorld", CountingWorld)
    after_one = evaluate_seeds("CP", "vtdp", checkpoint, [500, 501], 30, 1)[1]
    assert built == [500, 501]
    alone = evaluate_seeds("CP", "vtdp", checkpoint, [501], 30, 1)[0]
    for key in ("steps", "success", "contact_forces_n", "hand_step_means_n", "max_hand_force_n", "protective_stop"):
        assert after_one[key] == alone[key], key


def test_summary_counts_the_sub_goals_each_episode_reached():
    """subgoal_reached_rates: the share of episodes in which each sub-goal held at some step (a funnel of where
    a policy fails); results without sub-goals (an older caller) leave the keys out rather than report zeros."""
    from vtdp_ros.eval.closed_loop import summarize

    def episode(seed, reached):
        return {"seed": seed, "success": all(reached.values()), "steps": 10, "contact_forces_n": [1.0],
                "hand_step_means_n": [2.0], "max_hand_force_n": 3.0, "protective_stop": None,
                "predict_s": [0.01], "safety_flags": {}, "subgoals_reached": reached,
                "subgoals_at_end": {**reached, "handle_grasped": False}}

    names = ("handle_grasped", "lid_open", "object_grasped", "object_lifted", "object_inside")
    runs = [dict.fromkeys(names, True), {**dict.fromkeys(names, False), "handle_grasped": True},
            {**dict.fromkeys(names, False), "handle_grasped": True, "lid_open": True}, dict.fromkeys(names, False)]
    figures = summarize("OP", "vtdp", [episode(1000 + i, r) for i, r in enumerate(runs)])
    assert figures["subgoal_reached_rates"] == {"handle_grasped": 0.75, "lid_open": 0.5, "object_grasped": 0.25,
                                                "object_lifted": 0.25, "object_inside": 0.25}
    assert figures["episode_subgoals_reached"] == [list(names), ["handle_grasped"], ["handle_grasped", "lid_open"],
                                                   []]
    # at the end: the handle let go in every episode, the rest as reached
    assert figures["subgoal_end_rates"] == {**figures["subgoal_reached_rates"], "handle_grasped": 0.0}
    older = [{k: v for k, v in episode(1, runs[0]).items() if k not in ("subgoals_reached", "subgoals_at_end")}]
    assert not {"subgoal_reached_rates", "subgoal_end_rates"} & set(summarize("OP", "vtdp", older))


def test_an_episode_records_the_sub_goals_that_held():
    from vtdp_ros.eval.closed_loop import note_subgoals

    class Task:
        def __init__(self):
            self.now = {"a": False, "b": False}

        def subgoals(self):
            return dict(self.now)

    task, reached = Task(), {}
    note_subgoals(task, reached)
    task.now["a"] = True
    assert note_subgoals(task, reached) == {"a": True, "b": False}
    task.now["a"] = False   # it held once: it stays reached
    assert note_subgoals(task, reached) == {"a": False, "b": False}   # what holds now
    assert reached == {"a": True, "b": False}
