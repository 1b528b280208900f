"""Hand-over starts (skill keys start_bank, start_bank_share): a recorded robot + cup + ball state restored as a
held skill's start, its bank file checked at load, and `vtdp skills handovers` recording PB's hand-over to
Rotate through the planner and the committed Grasp and Move."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from skill_configs import REPO, rotate_setup_config

from sim_bridge.skill_envs import handovers
from sim_bridge.skill_envs.base import load_skill_config
from sim_bridge.skill_envs.holding import RotateEnv
from sim_bridge.validation import ConfigError


def cup_rotate_env(**extra) -> RotateEnv:
    config = rotate_setup_config()   # block + cup 1:1, lifted 12 cm; hand-made set-up starts unless a bank is named
    config.extra.update(extra)
    return RotateEnv(config=config)


def test_a_captured_handover_restores_the_same_grip(tmp_path):
    source = cup_rotate_env()
    source.reset(seed=3, options={"object_family": "cup"})
    entry = handovers.capture_cup_handover(source.world, source.block.cup, seed=3)
    tcp = source.world.robot.tcp_matrix()
    cup_in_tool = tcp[:3, :3].T @ (source.block.cup.pose(source.world)[:3, 3] - tcp[:3, 3])
    forces = source.pad_normal_forces().copy()
    bank = handovers.write_bank(tmp_path / "bank.json", [entry], {"test": True})
    assert json.loads(bank.read_text())["kind"] == handovers.BANK_KIND

    env = cup_rotate_env(start_bank=str(bank))
    env.reset(seed=11, options={"object_family": "cup"})  # another seed: the scene comes from the bank
    robot = env.world.robot
    assert env.grasped() and env.ball_in_cup()
    assert robot.target_gripper_width_m() == pytest.approx(entry["target_gripper_width_m"])
    np.testing.assert_allclose(robot.joint_positions(), entry["arm_joints_rad"], atol=2e-3)
    tcp = robot.tcp_matrix()
    restored_in_tool = tcp[:3, :3].T @ (env.block.cup.pose(env.world)[:3, 3] - tcp[:3, 3])
    np.testing.assert_allclose(restored_in_tool, cup_in_tool, atol=1.5e-3)   # the pinch did not slip
    np.testing.assert_allclose(env.pad_normal_forces(), forces, rtol=0.25, atol=0.5)
    assert env.block.cup.spec.mass_kg == pytest.approx(entry["cup_spec"]["mass_kg"])


def test_share_zero_point_five_mixes_bank_and_set_up_starts(tmp_path):
    source = cup_rotate_env()
    source.reset(seed=3, options={"object_family": "cup"})
    bank = handovers.write_bank(tmp_path / "bank.json",
                                [handovers.capture_cup_handover(source.world, source.block.cup)], {})
    env = cup_rotate_env(start_bank=str(bank), start_bank_share=0.5)
    from_bank = []
    for seed in range(8):
        env.reset(seed=seed, options={"object_family": "cup"})
        recorded = handovers.load_bank(bank)[0]["cup_spec"]   # the set-up draws its own masses per scene
        from_bank.append(env.block.cup.spec.mass_kg == recorded["mass_kg"]
                         and env.block.cup.spec.ball_mass_kg == recorded["ball_mass_kg"])
    assert 0 < sum(from_bank) < 8


@pytest.mark.parametrize("content, message", [
    (None, "does not exist"),
    ("{not json", "not valid JSON"),
    (json.dumps({"kind": "something_else", "entries": []}), "not a hand-over bank"),
    (json.dumps({"kind": handovers.BANK_KIND, "entries": []}), "no entries"),
    (json.dumps({"kind": handovers.BANK_KIND, "entries": [{"arm_joints_rad": [0.0]}]}), "lacks"),
])
def test_a_bad_bank_fails_naming_the_problem(tmp_path, content, message):
    path = tmp_path / "bank.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(handovers.HandoverBankError, match=message):
        handovers.load_bank(path)


def test_a_non_finite_entry_is_refused(tmp_path):
    source = cup_rotate_env()
    source.reset(seed=3, options={"object_family": "cup"})
    entry = handovers.capture_cup_handover(source.world, source.block.cup)
    entry["cup_pose"][0] = float("nan")
    path = tmp_path / "bank.json"
    path.write_text(json.dumps({"kind": handovers.BANK_KIND, "entries": [entry]}))  # NaN is written as NaN
    with pytest.raises(handovers.HandoverBankError, match="non-finite"):
        handovers.load_bank(path)


@pytest.mark.parametrize("entries, message", [({"start_bank": 3}, "start_bank: expected a file path"),
                                              ({"start_bank": "b.json", "start_bank_share": 1.5},
                                               "start_bank_share: expected a finite number > 0 <= 1, got 1.5")])
def test_bank_keys_are_validated(tmp_path, monkeypatch, entries, message):
    from skill_configs import config_copy_with

    config_copy_with(tmp_path, monkeypatch, "rotate", **entries)
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace("]", r"\]")):
        load_skill_config("rotate")


def test_cli_records_pb_handovers_to_rotate(tmp_path):
    out = tmp_path / "PB_rotate.json"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    done = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "skills", "handovers", "--task", "PB", "--episodes",
                           "2", "--seed", "5000", "--out", str(out), "--planner", "keyword", "--json"],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    assert figures["episodes"] == 2 and sum(figures["outcomes"].values()) == 2
    assert done.returncode == (0 if figures["recorded"] else 1)
    if figures["recorded"]:
        entries = handovers.load_bank(out)
        assert len(entries) == figures["recorded"]
        assert {e["seed"] for e in entries} <= {5000, 5001} and all(e["before"] == "rotate" for e in entries)


def lid_env(**extra):
    from sim_bridge.skill_envs.lid_open import LidOpenEnv

    config = load_skill_config("open_lid")
    config.extra.pop("start_bank", None)   # the set-up start unless a bank is named
    config.extra.update(extra)
    return LidOpenEnv(config=config)


def knob_in_tool_m(env) -> np.ndarray:
    tcp = env.world.robot.tcp_matrix()
    return tcp[:3, :3].T @ (env.block.position(env.world) - tcp[:3, 3])


def test_a_knob_handover_restores_the_pinch_and_the_lid(tmp_path):
    source = lid_env()
    source.reset(seed=3)
    for _ in range(5):   # open the lid a little, so the recorded angle is not the closed one
        source.step(np.array([0.0, -0.5, 0.0, 0.0], dtype=np.float32))
    entry = handovers.capture_knob_handover(source.world, source.box, seed=3)
    assert entry["family"] == "knob" and entry["lid_angle_rad"] > 0.0
    pinch = knob_in_tool_m(source)
    box_pose = source.box.base_pose(source.world)
    bank = handovers.write_bank(tmp_path / "bank.json", [entry], {"test": True})

    env = lid_env(start_bank=str(bank), start_bank_share=1.0)
    env.reset(seed=11)   # another seed: the scene comes from the bank
    assert env.grasped()
    assert env.lid_angle_rad() == pytest.approx(entry["lid_angle_rad"], abs=0.01)
    np.testing.assert_allclose(knob_in_tool_m(env), pinch, atol=1.5e-3)
    assert env.box.spec.lid_mass_kg == pytest.approx(entry["box_spec"]["lid_mass_kg"])
    np.testing.assert_allclose(env.box.base_pose(env.world), box_pose, atol=1e-6)


def test_a_bank_entry_of_an_unknown_family_or_without_its_keys_is_refused(tmp_path):
    source = lid_env()
    source.reset(seed=3)
    entry = handovers.capture_knob_handover(source.world, source.box)
    path = tmp_path / "bank.json"
    path.write_text(json.dumps({"kind": handovers.BANK_KIND, "entries": [dict(entry, family="drawer")]}))
    with pytest.raises(handovers.HandoverBankError, match="family 'drawer'"):
        handovers.load_bank(path)
    entry.pop("box_pose")
    path.write_text(json.dumps({"kind": handovers.BANK_KIND, "entries": [entry]}))
    with pytest.raises(handovers.HandoverBankError, match=r"lacks \['box_pose'\]"):
        handovers.load_bank(path)


def test_the_set_up_start_puts_the_knob_where_start_knob_in_tool_m_says():
    env = lid_env(start_bank_share=1.0)
    env.config.randomization["start_knob_in_tool_m"] = [[0.008, 0.008], [0.0, 0.0], [0.007, 0.007]]
    env.reset(seed=5)
    assert env.grasped()
    np.testing.assert_allclose(knob_in_tool_m(env), [0.008, 0.0, 0.007], atol=2.5e-3)


def test_cli_records_op_handovers_to_open_lid(tmp_path):
    out = tmp_path / "OP_open_lid.json"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    done = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "skills", "handovers", "--task", "OP", "--before",
                           "open_lid", "--episodes", "2", "--seed", "5000", "--out", str(out), "--planner", "keyword",
                           "--json"], cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    assert figures["episodes"] == 2 and figures["recorded"] == 2, done.stderr[-2000:]
    entries = handovers.load_bank(out)
    assert {e["seed"] for e in entries} == {5000, 5001}
    assert all(e["family"] == "knob" and e["before"] == "open_lid" for e in entries)


def test_a_bank_of_the_other_family_is_a_clear_error(tmp_path):
    source = lid_env()
    source.reset(seed=3)
    knob_entry = handovers.capture_knob_handover(source.world, source.box)
    knob_bank = handovers.write_bank(tmp_path / "knob.json", [knob_entry], {})
    with pytest.raises(ValueError, match="has no cup hand-overs"):
        cup_rotate_env(start_bank=str(knob_bank)).reset(seed=1, options={"object_family": "cup"})
    cups = cup_rotate_env()
    cups.reset(seed=3, options={"object_family": "cup"})
    cup_bank = handovers.write_bank(tmp_path / "cup.json", [handovers.capture_cup_handover(cups.world, cups.block.cup)],
                                    {})
    with pytest.raises(ValueError, match="has no knob hand-overs"):
        lid_env(start_bank=str(cup_bank), start_bank_share=1.0).reset(seed=1)
