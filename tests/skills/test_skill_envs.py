"""Skill environments: spaces, goal parameters, the F_p switch, and the knowledge base."""

import numpy as np
import pytest
from skill_configs import config_copy_with, without_families

from sim_bridge.config import ConfigError
from sim_bridge.skill_envs import make_skill_env, skill_env_classes
from sim_bridge.skill_envs.base import load_skill_config
from vtdp_ros.skills.library import load_skill_library, open_primitive

SKILLS = ["grasp", "rotate", "move", "lateral_move", "horizontal_pull"]


@pytest.mark.parametrize("skill", SKILLS)
def test_env_spaces_and_a_random_rollout(skill):
    env = make_skill_env(skill)
    try:
        observation, _ = env.reset(seed=3)
        assert env.observation_space.contains(observation)
        assert env.action_space.shape == (len(env.config.action_axes),)
        for _ in range(5):
            observation, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert np.isfinite(reward) and np.all(np.isfinite(observation))
            assert set(info) >= {"is_success", "failed", "contact_forces_n"}
        # Same seed -> same randomized scene and goal; the observation agrees up to solver warm-start
        # noise of the settle steps (PyBullet keeps contact caches across body re-creation).
        first, _ = env.reset(seed=11)
        first_goal = {k: np.copy(v) for k, v in env.goal.items()}
        again, _ = env.reset(seed=11)
        assert all(np.allclose(first_goal[k], env.goal[k], atol=1e-3) for k in first_goal)
        other, _ = env.reset(seed=12)
        # Contact forces (observation entries 11..18) are the noisiest part of a settled grasp: compare the rest.
        keep = np.r_[0:11, 19:len(first)]
        assert np.allclose(first[keep], again[keep], atol=0.05) and not np.allclose(first[keep], other[keep], atol=0.05)
    finally:
        env.close()


def test_goal_parameters_are_taken_from_reset_options():
    env = make_skill_env("move")
    try:
        target = np.array([0.5, 0.1, 0.12])
        env.reset(seed=0, options={"target_position_m": target})
        assert np.allclose(env.goal["target_position_m"], target)
    finally:
        env.close()
    env = make_skill_env("rotate")
    try:
        env.reset(seed=0, options={"angle_rad": 1.2})
        assert env.goal["angle_rad"] == 1.2
    finally:
        env.close()


def test_force_penalty_switch_changes_only_the_force_term():
    with_fp, without_fp = make_skill_env("move", True), make_skill_env("move", False)
    try:
        assert with_fp.config.force_penalty and not without_fp.config.force_penalty
        with_fp.reset(seed=5)
        without_fp.reset(seed=5)
        _, r_with, *_ = with_fp.step(np.zeros(4))
        _, r_without, *_ = without_fp.step(np.zeros(4))
        assert with_fp.grasped()  # the held block presses on both pads, so F_p is active
        assert r_with < r_without
    finally:
        with_fp.close()
        without_fp.close()


def test_unknown_skill_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown skill 'fly'"):
        make_skill_env("fly")
    with pytest.raises(ValueError, match="unknown skill"):
        load_skill_config("fly")


def test_knowledge_base_has_every_skill_with_force_descriptions():
    library = load_skill_library()
    assert set(library) == set(SKILLS) | {"open", "open_lid"}   # open_lid: Skills v2 item 6 (lid_open.py)
    assert "normal contact forces" in library["grasp"].description
    for entry in library.values():
        assert entry.preconditions and entry.postconditions and isinstance(entry.parameters, dict)
    assert all(library[s].learned for s in SKILLS) and not library["open"].learned


def test_malformed_knowledge_base_names_the_problem(tmp_path):
    path = tmp_path / "skills.yaml"
    path.write_text("version: 1\nskills:\n  - name: Grasp\n    id: grasp\n")
    with pytest.raises(ConfigError, match=r"skills\[0\]: missing field"):
        load_skill_library(path)


def test_open_primitive_releases_the_held_object():
    env = make_skill_env("move")
    try:
        env.reset(seed=2)
        assert env.grasped()
        open_primitive(env.world)
        env.read_forces()
        assert not any(env.pads_in_contact())
        assert env.world.robot.gripper_width_m() > 0.08
    finally:
        env.close()


@pytest.mark.parametrize("skill", ["rotate", "move"])
def test_held_object_starts_seated_between_the_pads_even_when_heavy(skill):
    # A heavy block used to slide down the pads during the set-up lift and start hanging from their edge
    # (still "in contact", but a nearly-dropped start). Every start must be a real, centred grasp.
    # the block set-up (family keys and the 12 cm pour lift off: committed Rotate trains on block + cup lifted 12 cm)
    config = without_families(load_skill_config(skill), "lift_before_start_m")
    config.randomization.pop("start_tilt_ranges_rad", None)   # the set-up's own seat, before any tilted start
    env = skill_env_classes()[skill](config=config)
    try:
        env.config.randomization["object_mass_kg"] = [0.22, 0.25]  # the heaviest end of the training range
        for seed in range(6):
            env.reset(seed=seed)
            assert env.grasped(), f"seed {seed}: block not held at the start"
            assert env.seated_offset_m() <= env.max_setup_offset_m, (
                f"seed {seed}: block {env.seated_offset_m() * 1000:.1f} mm from the pads' centre")
    finally:
        env.close()


@pytest.mark.parametrize("skill", ["grasp", "horizontal_pull"])
def test_reach_is_learned_start_is_10_to_20_cm_from_the_target(skill):
    env = make_skill_env(skill)
    try:
        distances = []
        for seed in range(12):
            env.reset(seed=seed)
            target = (env.block_start if skill == "grasp" else env.cabinet.handle_pose(env.world)[:3, 3])
            distances.append(float(np.linalg.norm(target - env.world.robot.tcp_matrix()[:3, 3])))
        assert min(distances) >= 0.10 - 1e-3 and max(distances) <= 0.20 + 1e-3
        assert max(distances) - min(distances) > 0.04  # randomized, not one fixed start
        # The time limit leaves room for the reach at the per-step bound plus the skill itself.
        max_translation_m = env.world.config.robot.control.max_translation_m
        assert env.config.max_steps >= 0.20 / max_translation_m + 30
    finally:
        env.close()


def test_pull_at_a_yawed_cabinet_sees_the_handle_from_the_tcp(tmp_path, monkeypatch):
    """cabinet_yaw_rad draws CP's cabinet yaws; with tool_frame_observation the start TCP is yawed with the
    cabinet (as the executor's approach aligns it) and the handle is observed in the TCP frame, so the same
    relative scene gives the same observation at any yaw."""
    config_copy_with(tmp_path, monkeypatch, "horizontal_pull", tool_frame_observation=1,
                     randomization={"cabinet_yaw_rad": [-0.12, 0.12]})
    env = make_skill_env("horizontal_pull")
    try:
        yaws = []
        for seed in range(6):
            observation, _ = env.reset(seed=seed)
            base = env.cabinet.base_pose(env.world)
            tcp = env.world.robot.tcp_matrix()
            cabinet_yaw, tcp_yaw = np.arctan2(base[1, 0], base[0, 0]), np.arctan2(tcp[1, 0], tcp[0, 0])
            assert tcp_yaw == pytest.approx(cabinet_yaw, abs=2e-3)
            yaws.append(cabinet_yaw)
            to_handle_m = tcp[:3, :3].T @ (env.cabinet.handle_pose(env.world)[:3, 3] - tcp[:3, 3])
            task = env._observe_task()
            assert np.allclose(task[:3], to_handle_m * 10, atol=1e-6)
            assert np.allclose(observation[-6:-3], task[:3], atol=1e-4)   # the task part, before the time feature
        assert max(yaws) - min(yaws) > 0.05 and max(np.abs(yaws)) <= 0.12 + 1e-6
    finally:
        env.close()


def test_grasp_distance_is_measured_from_the_fingertip_pinch_point():
    config = without_families(load_skill_config("grasp"))   # the block-only scene (the committed Grasp draws families)
    env = skill_env_classes()["grasp"](config=config)
    try:
        env.reset(seed=4)
        robot = env.world.robot
        pinch = robot.fingertip_pinch_point()
        tcp = robot.tcp_matrix()
        assert np.allclose(pinch, tcp[:3, 3] + 0.015 * tcp[:3, 2], atol=1e-4)  # 15 mm beyond the TCP
        assert env.grasp_distance_m() == pytest.approx(float(np.linalg.norm(env.grasp_point() - pinch)))
        # the grasp point centres the pads (at the TCP) on the block, the tips clear of the table
        centre, height_m = env.block.position(env.world), env.block.size_m[2]
        point = env.grasp_point()
        assert np.allclose(point[:2], centre[:2]) and point[2] >= 0.004 - 1e-9
        assert point[2] + 0.015 == pytest.approx(max(centre[2] + 0.1 * height_m, 0.019), abs=2e-4)
    finally:
        env.close()


def test_an_opt_in_seated_hold_is_part_of_grasp_success():
    """max_held_offset_m: a lifted block hanging low in the pads is not a grasp (Move dropped such hand-overs)."""
    import dataclasses

    import pybullet as p

    config = without_families(load_skill_config("grasp"))
    seated = dataclasses.replace(config, extra={**config.extra, "max_held_offset_m": 0.010})
    for cfg, low_counts in ((config, True), (seated, False)):
        env = skill_env_classes()["grasp"](config=cfg)
        try:
            env.reset(seed=4)
            env.goal["target_lift_m"] = 0.001   # any lift counts: the hold is what this test is about
            env.grasped = lambda: True
            tcp = env.world.robot.tcp_matrix()
            achieved = {}
            for below_m in (0.0, 0.020):
                position = tcp[:3, 3] + below_m * tcp[:3, 2]   # tool z points down
                p.resetBasePositionAndOrientation(env.block.body_id, position.tolist(), [0, 0, 0, 1],
                                                  physicsClientId=env.world.client)
                assert env.held_offset_m() == pytest.approx(below_m, abs=1e-6)
                achieved[below_m] = env._evaluate()[1]
            assert achieved[0.0] and achieved[0.020] == low_counts
        finally:
            env.close()


def test_pushing_into_the_table_ends_the_episode_as_a_protective_stop():
    env = make_skill_env("grasp", force_penalty=False)  # the stop is part of the env in both variants
    try:
        env.reset(seed=2)
        down = np.zeros(len(env.config.action_axes))
        down[env.config.action_axes.index("az")] = 1.0  # tool z points down
        info, terminated = {}, False
        for _ in range(env.config.max_steps):
            _, reward, terminated, truncated, info = env.step(down)
            if terminated or truncated:
                break
        assert terminated and info["protective_stop"] and info["failed"] and not info["is_success"]
        assert env.protective_stopped
        assert info["protective_stop_event"]["reason"] in ("environment_force", "hand_object_force")
        assert reward < -env.config.reward["protective_stop"]
        env.reset(seed=3)  # a new episode starts enabled
        assert not env.world.protective_stop
    finally:
        env.close()


def test_a_skill_can_override_sac_settings_key_by_key(tmp_path, monkeypatch):
    defaults = load_skill_config("grasp").sac  # grasp sets no SAC key of its own
    config_copy_with(tmp_path, monkeypatch, "horizontal_pull", sac={"gamma": 0.98})
    sac = load_skill_config("horizontal_pull").sac
    assert sac["gamma"] == 0.98 and defaults["gamma"] == 0.95
    assert {k: v for k, v in sac.items() if k != "gamma"} == {k: v for k, v in defaults.items() if k != "gamma"}
    assert load_skill_config("grasp").sac == defaults   # other skills keep the defaults


def test_a_skill_can_set_its_own_training_length_and_checkpoint_period(tmp_path, monkeypatch):
    config_copy_with(tmp_path, monkeypatch, "grasp", total_steps=12345, checkpoint_every_steps=2500)
    grasp, rotate = load_skill_config("grasp"), load_skill_config("rotate")
    assert (grasp.total_steps, grasp.checkpoint_every_steps) == (12345, 2500)
    assert "total_steps" not in grasp.extra and "checkpoint_every_steps" not in grasp.extra
    assert rotate.checkpoint_every_steps != 2500 or rotate.total_steps != 12345  # the others keep theirs
    config_copy_with(tmp_path / "bad", monkeypatch, "grasp", checkpoint_every_steps=0)
    with pytest.raises(ConfigError, match=r"skills.grasp.checkpoint_every_steps"):
        load_skill_config("grasp")


@pytest.mark.parametrize(("sac", "message"), [
    ({"gama": 0.98}, r"skills.horizontal_pull.sac: unknown SAC settings \['gama'\]"),
    ({"gamma": 1.5}, r"skills.horizontal_pull.sac.gamma: expected a finite number > 0 < 1, got 1.5"),
])
def test_bad_sac_overrides_name_the_key(tmp_path, monkeypatch, sac, message):
    config_copy_with(tmp_path, monkeypatch, "horizontal_pull", sac=sac)
    with pytest.raises(ConfigError, match=message):
        load_skill_config("horizontal_pull")


def test_a_skill_can_lower_the_target_entropy_of_the_automatic_temperature(tmp_path, monkeypatch):
    # the Grasp cup family diverged with SB3's default target (-5 for 5 action dims); -10 kept it stable
    assert load_skill_config("grasp").sac["target_entropy"] == "auto"
    config_copy_with(tmp_path, monkeypatch, "grasp", sac={"target_entropy": -10.0})
    assert load_skill_config("grasp").sac["target_entropy"] == -10.0
    assert load_skill_config("move").sac["target_entropy"] == "auto"
