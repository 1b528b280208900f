"""Skills v2 item 6: Rotate over both signs up to a pour and with the cup (+ ball); Move carrying the cup with
its ball (success needs the ball in the cup). Opt-in keys; the scripted solvers solve them gently."""

import numpy as np
import pytest
from skill_configs import rotate_setup_config, without_families

from sim_bridge.skill_envs import families, handovers
from sim_bridge.skill_envs.base import load_skill_config
from sim_bridge.skill_envs.holding import MoveEnv, RotateEnv, uniform_union
from sim_bridge.skill_envs.oracles import ORACLES

BOTH_SIGNS = [[-1.8, -0.6], [0.6, 1.8]]


def rotate_env(*names: str) -> RotateEnv:
    config = rotate_setup_config()
    config.extra.update({f"family_weight_{name}": 1.0 for name in names})
    config.extra["lift_before_start_m"] = 0.12   # a pour angle needs the wrist clear of the table
    config.randomization["goal_angle_ranges_rad"] = BOTH_SIGNS
    return RotateEnv(config=config)


def move_env(*names: str) -> MoveEnv:
    config = load_skill_config("move")
    config.extra.update({f"family_weight_{name}": 1.0 for name in names})
    return MoveEnv(config=config)


def run(env, seed: int, options: dict) -> dict:
    env.reset(seed=seed, options=options)
    oracle = ORACLES[env.skill_name](env)
    oracle.reset()
    info: dict = {}
    for _ in range(env.config.max_steps):
        _, _, terminated, truncated, info = env.step(oracle.act())
        if terminated or truncated:
            break
    return info


def test_both_sign_goal_angles_cover_the_union_only():
    rng = np.random.default_rng(0)
    angles = np.array([uniform_union(rng, BOTH_SIGNS) for _ in range(400)])
    assert np.all((np.abs(angles) >= 0.6) & (np.abs(angles) <= 1.8))
    assert 0.4 < np.mean(angles < 0) < 0.6


def test_committed_rotate_covers_block_and_cup_both_ways_and_move_stays_block_only():
    # config/skill_training.yaml switches the rotate families on (the committed checkpoints were trained so)
    rotate, move = RotateEnv(), MoveEnv()
    try:
        assert rotate.family_weights() == pytest.approx({"block": 1 / 3, "cup": 2 / 3})
        assert move.family_weights() is None
        assert rotate.config.action_axes == ["ary", "ac"] and rotate.config.extra["gripper_close_only"]
        assert handovers.load_bank(rotate.config.extra["start_bank"])   # the committed bank loads
        seen, signs = set(), set()
        for seed in range(8):
            rotate.reset(seed=seed)
            angle = rotate.goal["angle_rad"]
            assert 0.6 <= abs(angle) <= 1.8
            seen.add(rotate.object_family)
            signs.add(angle > 0)
        assert seen == {"block", "cup"} and signs == {True, False}
        block_only = without_families(load_skill_config("rotate"))
        plain = RotateEnv(config=block_only)
        assert plain.family_weights() is None
        assert rotate.observation_space.shape[0] == plain.observation_space.shape[0] + len(families.FAMILIES)
        plain.close()
    finally:
        rotate.close()
        move.close()


@pytest.mark.parametrize("family,angle_rad", [("block", -1.7), ("block", 1.75), ("cup", -1.7), ("cup", 1.7),
                                              ("cup", -0.7)])
def test_the_rotate_oracle_turns_block_and_cup_both_ways_gently(family, angle_rad):
    env = rotate_env("block", "cup")
    try:
        info = run(env, 3, {"object_family": family, "angle_rad": angle_rad})
        assert env.object_family == family and env.goal["angle_rad"] == angle_rad
        assert info["is_success"], f"{family} {angle_rad}: angle {env.object_angle_rad():.2f} after {env.steps} steps"
        assert abs(env.object_angle_rad() - angle_rad) < env.config.extra["success_tolerance_rad"]
        assert not env.protective_stopped and env.episode_force_stats.max_hand_force_n < 30.0
    finally:
        env.close()


def test_the_move_oracle_carries_the_cup_with_its_ball_gently():
    env = move_env("cup")
    try:
        for seed in range(3):
            info = run(env, seed, {})
            assert env.object_family == "cup" and isinstance(env.block, families.CupTarget)
            assert info["is_success"], f"seed {seed}: no success after {env.steps} steps"
            assert env.block.ball_in_cup(env.world)
            assert not env.protective_stopped and env.episode_force_stats.max_hand_force_n < 30.0
    finally:
        env.close()


def test_a_spilled_ball_ends_move_as_a_failure():
    import pybullet as p

    env = move_env("cup")
    try:
        env.reset(seed=0)
        assert env.block.ball_in_cup(env.world)
        ball = env.block.cup.ball_id
        position = env.block.position(env.world) + np.array([0.2, 0.0, 0.0])
        p.resetBasePositionAndOrientation(ball, position.tolist(), [0, 0, 0, 1], physicsClientId=env.world.client)
        _, _, terminated, _, info = env.step(np.zeros(len(env.axis_index)))
        assert terminated and info["failed"] and not info["is_success"]
    finally:
        env.close()


def tilted_rotate_env(action_axes: tuple[str, ...] = ("arx", "ac")) -> RotateEnv:
    env_config = rotate_setup_config()
    env_config.extra.update({"family_weight_block": 1.0, "family_weight_cup": 1.0, "lift_before_start_m": 0.12,
                             "tilt_observation": 1, "start_tilt_fraction": 0.5})
    env_config.randomization["goal_angle_ranges_rad"] = BOTH_SIGNS
    env_config.randomization["start_tilt_ranges_rad"] = BOTH_SIGNS
    env_config.action_axes = list(action_axes)
    return RotateEnv(config=env_config)


@pytest.mark.parametrize("family,tilt_rad", [("cup", 1.6), ("cup", -1.2), ("block", 1.7)])
def test_a_tilted_start_asks_to_turn_back_upright_and_the_oracle_does_it(family, tilt_rad):
    # PB turns the cup back by -1.6 rad after pouring: a start the upright-only training never showed
    env = tilted_rotate_env()
    try:
        env.reset(seed=2, options={"object_family": family, "start_tilt_rad": tilt_rad})
        assert env.grasped() and env.goal["angle_rad"] == pytest.approx(-tilt_rad)
        assert env.tcp_tilt_rad() == pytest.approx(tilt_rad, abs=0.02)
        assert env._observe_task()[3] == pytest.approx(env.tcp_tilt_rad(), abs=1e-6)   # the tilt is observed
        oracle = ORACLES["rotate"](env)
        info: dict = {}
        for _ in range(env.config.max_steps):
            _, _, terminated, truncated, info = env.step(oracle.act())
            if terminated or truncated:
                break
        assert info["is_success"]   # the object is back within the tolerance of upright (the grip may lag it)
        assert abs(env.object_angle_rad() + tilt_rad) < env.config.extra["success_tolerance_rad"]
        assert not env.protective_stopped
    finally:
        env.close()


def test_tilted_starts_are_a_share_and_the_tilt_observation_adds_one_entry():
    env = tilted_rotate_env()
    try:
        upright = rotate_env("block", "cup")
        assert env.observation_space.shape[0] == upright.observation_space.shape[0] + 1
        upright.close()
        tilts = []
        for seed in range(10):
            env.reset(seed=seed)
            tilts.append(env.tcp_tilt_rad())
            if abs(tilts[-1]) > 0.3:
                assert env.goal["angle_rad"] == pytest.approx(-tilts[-1], abs=0.05)
        n_tilted = sum(abs(t) > 0.3 for t in tilts)
        assert 2 <= n_tilted <= 8, tilts
    finally:
        env.close()


def pinch_axis_rotate_env() -> RotateEnv:
    return tilted_rotate_env(("ary", "ac"))


def test_the_rotation_axis_is_the_one_the_action_names():
    across, pinch = tilted_rotate_env(), pinch_axis_rotate_env()
    try:
        assert across.rotation_axis_column == 0 and pinch.rotation_axis_column == 1
        pinch.reset(seed=0, options={"object_family": "cup", "start_tilt_rad": 0.0})
        tcp = pinch.world.robot.tcp_matrix()
        assert np.allclose(pinch.axis_base, tcp[:3, 1])   # tool y: the line through both pads
        pinch.config.action_axes = ["arx", "ary", "ac"]
        with pytest.raises(ValueError, match="exactly one of arx, ary"):
            _ = pinch.rotation_axis_column
    finally:
        across.close()
        pinch.close()


def test_a_pour_about_the_pinch_axis_empties_the_cup_away_from_the_fingers():
    # About tool x the cup tips towards a pad and the ball rolled out onto the gripper (PB: it stayed there and
    # fell back in when the cup turned upright); about the pinch axis it falls clear, down to the table.
    import pybullet as p

    env = pinch_axis_rotate_env()
    try:
        info = run(env, 3, {"object_family": "cup", "start_tilt_rad": 0.0, "angle_rad": -1.8})
        assert info["is_success"] and not env.protective_stopped
        for _ in range(30):
            env.world.hold()
        ball = np.array(p.getBasePositionAndOrientation(env.block.cup.ball_id, physicsClientId=env.world.client)[0])
        assert not env.block.ball_in_cup(env.world) and ball[2] < 0.03   # on the table, not on a finger
    finally:
        env.close()


def light_grip_rotate_env(grip_n: list[float]) -> RotateEnv:
    env = pinch_axis_rotate_env()
    env.config.randomization["cup_grip_n"] = grip_n
    return env


def test_a_light_cup_grip_start_is_seated_and_the_oracle_tightens_before_it_pours():
    # The F_p Grasp hands the PB cup over with 3-5 N per pad; at 3.7 N a pour-angle turn slipped the cup 22 deg in
    # the pinch. The set-up draws such grips (firmer only where the cup slid down the pads while lifted) and the
    # solver closes first, so the demos show Rotate tightening a light grip before it turns.
    env = light_grip_rotate_env([3.8, 4.2])
    try:
        env.reset(seed=2, options={"object_family": "cup", "start_tilt_rad": 0.0, "angle_rad": -1.8})
        assert env.grasped() and env.block.ball_in_cup(env.world)
        assert abs(env.cup_slid_m()) <= env.max_cup_slide_m   # seated at its pinch height, not hanging by the rim
        start_n = float(np.mean(env.pad_normal_forces()))
        assert start_n < 5.0   # lighter than the default set-up's grip (5-7 N)
        oracle = ORACLES["rotate"](env)
        first = oracle.act()
        axes = env.config.action_axes
        assert first[axes.index("ac")] < 0 and first[axes.index("ary")] == 0   # closes, does not turn yet
        info: dict = {}
        for _ in range(env.config.max_steps):
            _, _, terminated, truncated, info = env.step(oracle.act())
            if terminated or truncated:
                break
        assert info["is_success"] and not env.protective_stopped
        assert float(np.mean(env.pad_normal_forces())) > start_n
    finally:
        env.close()


def test_the_default_cup_set_up_is_unchanged_by_the_light_grip_key():
    # the committed Rotate (no cup_grip_n) keeps its set-up: the PB grip force rule, one scene per draw
    plain, light = pinch_axis_rotate_env(), light_grip_rotate_env([3.8, 4.2])
    try:
        plain.reset(seed=2, options={"object_family": "cup", "start_tilt_rad": 0.0})
        light.reset(seed=2, options={"object_family": "cup", "start_tilt_rad": 0.0})
        assert np.mean(plain.pad_normal_forces()) > np.mean(light.pad_normal_forces()) + 0.5
    finally:
        plain.close()
        light.close()


def test_the_held_cup_place_and_lift_can_be_widened_to_where_pb_hands_over():
    # PB's Move hands the cup to Rotate above the bowl (y 0.12-0.13 m, TCP 15-16 cm high), outside the default
    # set-up's y -0.06..0.06 m at a fixed 12 cm lift: the policy saw a start it was never trained on and barely turned
    env = light_grip_rotate_env([4.0, 4.5])
    env.config.randomization["cup_xy_m"] = [[0.44, 0.45], [0.12, 0.13]]
    env.config.randomization["cup_lift_m"] = [0.10, 0.10]
    try:
        env.reset(seed=0, options={"object_family": "cup", "start_tilt_rad": 0.0})
        tcp_m = env.world.robot.tcp_matrix()[:3, 3]
        assert 0.115 <= tcp_m[1] <= 0.135 and 0.435 <= tcp_m[0] <= 0.455
        lifted_m = tcp_m[2] - env.block.grasp_height_m()   # the cup stood on the table (z 0) before the lift
        assert lifted_m == pytest.approx(0.10, abs=0.01)
        assert env.grasped() and env.block.ball_in_cup(env.world)
    finally:
        env.close()


def test_a_looser_slide_bound_keeps_lighter_cup_grips():
    # PB hands the cup over pinched up to 12 mm above the set-up's pinch height: cup_max_slide_m lets such
    # starts stand instead of setting them up firmer
    strict, loose = light_grip_rotate_env([2.5, 3.0]), light_grip_rotate_env([2.5, 3.0])
    loose.config.extra["cup_max_slide_m"] = 0.015
    try:
        for env in (strict, loose):
            env.reset(seed=1, options={"object_family": "cup", "start_tilt_rad": 0.0})
            assert env.grasped() and env.block.ball_in_cup(env.world)
        assert strict.cup_slid_m() <= strict.max_cup_slide_m < loose.cup_slid_m() <= 0.015
        assert np.mean(loose.pad_normal_forces()) < np.mean(strict.pad_normal_forces())
    finally:
        strict.close()
        loose.close()


def test_gripper_close_only_lets_the_grip_tighten_but_never_open():
    env = rotate_env("cup")
    env.config.extra["gripper_close_only"] = 1
    env.reset(seed=0, options={"object_family": "cup", "angle_rad": -1.0})
    ac = env.config.action_axes.index("ac")
    width_m = env.world.robot.target_gripper_width_m()
    opening = np.zeros(len(env.config.action_axes))
    opening[ac] = 1.0
    assert env.command(opening)[6] == 0.0
    env.step(opening)
    assert env.world.robot.target_gripper_width_m() == pytest.approx(width_m)
    closing = -opening
    assert env.command(closing)[6] < 0.0
    env.step(closing)
    assert env.world.robot.target_gripper_width_m() < width_m
    del env.config.extra["gripper_close_only"]
    assert env.command(opening)[6] > 0.0   # without the key the policy may open (the committed Rotate)


def test_weighted_goal_ranges_draw_the_pour_more_often_and_bad_weights_fail_clearly():
    ranges = [[-1.9, -1.45], [-1.45, -0.6], [0.6, 1.2]]
    rng = np.random.default_rng(0)
    plain = np.array([uniform_union(rng, ranges) for _ in range(2000)])
    weighted = np.array([uniform_union(rng, ranges, [2.0, 1.0, 1.0]) for _ in range(2000)])
    # by length the pour range has 0.45 / 1.9 = 24%; weighted twice, 0.9 / 2.35 = 38%
    assert np.mean(plain < -1.45) == pytest.approx(0.24, abs=0.03)
    assert np.mean(weighted < -1.45) == pytest.approx(0.38, abs=0.03)
    assert np.all((weighted >= -1.9) & (weighted <= 1.2))
    with pytest.raises(ValueError, match="one per range"):
        uniform_union(rng, ranges, [1.0, 1.0])
    with pytest.raises(ValueError, match="positive"):
        uniform_union(rng, ranges, [1.0, 0.0, 1.0])


def test_goal_range_weights_are_checked_against_their_ranges_at_load():
    import yaml

    from sim_bridge.skill_envs.base import _check_training_values
    from sim_bridge.validation import ConfigError

    with open("config/skill_training.yaml") as handle:
        config = yaml.safe_load(handle)
    entry = config["skills"]["rotate"]
    _check_training_values(config["defaults"], entry, "skills.rotate")   # the committed config passes
    ranges = entry["randomization"]["goal_angle_ranges_rad"]
    entry["randomization"]["goal_angle_range_weights"] = [2.0] * len(ranges)
    _check_training_values(config["defaults"], entry, "skills.rotate")   # one positive weight per range
    entry["randomization"]["goal_angle_range_weights"] = [2.0] * (len(ranges) + 1)
    with pytest.raises(ConfigError, match="goal_angle_range_weights"):
        _check_training_values(config["defaults"], entry, "skills.rotate")
    entry["randomization"]["goal_angle_range_weights"] = [-1.0] * len(ranges)
    with pytest.raises(ConfigError, match="goal_angle_range_weights"):
        _check_training_values(config["defaults"], entry, "skills.rotate")


def test_force_target_gripper_asks_for_a_pad_force_and_never_opens_with_close_only():
    env = rotate_env("cup")
    env.config.extra.update({"gripper_close_only": 1, "gripper_target_min_n": 2.0, "gripper_target_max_n": 14.0,
                             "gripper_force_gain_m_per_n": 0.003})
    try:
        env.reset(seed=0, options={"object_family": "cup", "angle_rad": -1.0})
        ac = env.config.action_axes.index("ac")
        assert env.gripper_target_force_n(-1.0) == pytest.approx(2.0)
        assert env.gripper_target_force_n(1.0) == pytest.approx(14.0)
        assert env.gripper_action_for_force(8.0) == pytest.approx(0.0)
        assert env.gripper_action_for_force(99.0) == 1.0   # clipped to the range
        pad_n = float(np.mean(env.pad_normal_forces()))
        assert 1.0 < pad_n < 13.0
        action = np.zeros(len(env.config.action_axes))
        action[ac] = env.gripper_action_for_force(pad_n + 2.0)
        # 2 N short -> a 6 mm step, bounded by the gripper's per-step bound
        bound_m = env.action_scale[ac]
        assert env.command(action)[6] == pytest.approx(-min(0.006, bound_m))
        action[ac] = -1.0   # asks for less than the pads read: hold (close-only never opens)
        assert env.command(action)[6] == 0.0
        width_m = env.world.robot.target_gripper_width_m()
        action[ac] = 1.0
        for _ in range(4):
            env.step(action)
        assert env.world.robot.target_gripper_width_m() < width_m
        assert float(np.mean(env.pad_normal_forces())) > pad_n + 1.0   # the grip did tighten
        env.config.extra["gripper_target_min_n"] = 15.0
        with pytest.raises(ValueError, match="gripper_target_min_n"):
            env.command(action)
    finally:
        env.close()


def test_slow_cup_solver_pours_where_the_full_speed_turn_lets_the_cup_lag():
    # The committed Rotate env, seed 3,000,002, cup upright, -1.8 rad: at the full 0.05 rad/step the cup lags the
    # grip by 0.3 rad at 0.9 rad and times out; at 0.4 of it (skill key solver_cup_turn_speed) it pours
    results = {}
    for speed in (None, 0.4):
        env = RotateEnv(config=load_skill_config("rotate"))
        env.config.max_steps = 130
        if speed is not None:
            env.config.extra["solver_cup_turn_speed"] = speed
        try:
            info = run(env, 3_000_002, {"object_family": "cup", "angle_rad": -1.8, "start_tilt_rad": 0.0})
            results[speed] = (bool(info.get("is_success")), env.steps)
        finally:
            env.close()
    assert results[None][0] is False
    assert results[0.4][0] is True and results[0.4][1] > 80   # slower: ~95 steps for 1.8 rad


def test_max_overturn_stops_the_turn_past_the_goal_and_wrist_clearance_is_observed():
    env = RotateEnv(config=load_skill_config("rotate"))
    try:
        env.reset(seed=5, options={"object_family": "cup", "angle_rad": -1.0, "start_tilt_rad": 0.0})
        size = env.observation_space.shape[0]
        clearance0_m = env.wrist_clearance_m()
        assert clearance0_m > 0.05
        turn = np.zeros(len(env.config.action_axes))
        turn[env.config.action_axes.index(env.rotation_axis_name)] = -1.0
        for _ in range(25):
            env.step(turn)
        assert env.gripper_angle_rad() < -1.1           # past the goal: without the key the turn goes on
        assert env.wrist_clearance_m() < clearance0_m    # a pour-direction turn lowers the wrist
        column = 3 + env.rotation_axis_column
        env.config.extra["max_overturn_rad"] = 0.05
        assert env.command(turn)[column] == 0.0          # further past the goal: removed
        assert env.command(-turn)[column] > 0.0          # back towards it: allowed
        env.config.extra["wrist_clearance_observation"] = 1
        assert env._observation().shape[0] == size + 1
    finally:
        env.close()
