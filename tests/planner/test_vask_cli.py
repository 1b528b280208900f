"""`vtdp vask plan`: the loopback keyword planner (a rule table, not a VLM) end to end, and endpoint errors."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from sim_bridge.tasks import load_task_config
from vtdp_ros.cli import main
from vtdp_ros.planner.knowledge_base import load_vask_config
from vtdp_ros.planner.plan_validation import parse_plan
from vtdp_ros.skills.library import load_skill_library

REPO = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_plan_os_with_loopback_json_parses_and_validates() -> None:
    run = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "vask", "plan", "--task", "OS", "--loopback", "--json"],
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)
    assert {"task", "instruction", "plan_id", "attempts", "steps", "vlm"} <= set(report)
    assert report["task"] == "OS" and report["instruction"] == load_task_config("OS").instruction
    assert report["attempts"] == 1 and report["plan_id"]
    assert report["vlm"]["loopback"] is True and report["vlm"]["base_url"].startswith("http://127.0.0.1:")
    assert [step["skill"] for step in report["steps"]] == ["grasp", "move", "open"]
    assert all(set(step) == {"skill", "params", "description"} for step in report["steps"])
    config = load_vask_config()
    plan = parse_plan(json.dumps({"steps": report["steps"]}), load_skill_library(), report["instruction"], task="OS",
                      scene_objects=config.objects_for("OS"))
    assert [s.params for s in plan.steps] == [s["params"] for s in report["steps"]]  # defaults already filled in


def test_plan_from_an_image_file_with_an_instruction(tmp_path, capsys) -> None:
    image = tmp_path / "scene.png"
    cv2.imwrite(str(image), np.full((60, 80, 3), 90, np.uint8))
    code = main(["vask", "plan", "--task", "CP", "--image", str(image), "--instruction", "Pull the drawer open, "
                 "then put the object in it", "--loopback"])
    out = capsys.readouterr().out
    assert code == 0
    assert "task CP: Pull the drawer open, then put the object in it" in out
    assert "a rule table, not a VLM" in out and "1. horizontal_pull" in out


def test_an_unreachable_endpoint_exits_2_naming_the_url(tmp_path, capsys) -> None:
    image = tmp_path / "scene.png"
    cv2.imwrite(str(image), np.zeros((30, 40, 3), np.uint8))
    url = f"http://127.0.0.1:{_free_port()}/v1"
    code = main(["vask", "plan", "--task", "OS", "--image", str(image), "--base-url", url, "--model", "m", "--json"])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == ""
    assert f"cannot reach the VLM at {url}/chat/completions" in captured.err and "--loopback" in captured.err
    assert "--planner grounded" in captured.err


def _image(tmp_path):
    image = tmp_path / "scene.png"
    cv2.imwrite(str(image), np.zeros((30, 40, 3), np.uint8))
    return str(image)


def test_the_default_planner_is_offline_and_grounded(tmp_path, capsys) -> None:
    code = main(["vask", "plan", "--task", "CP", "--image", _image(tmp_path), "--instruction",
                 "Slide the drawer out, then place the item inside", "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    report = json.loads(captured.out)
    assert report["planner"] == "grounded" and report["vlm"]["base_url"] is None and not report["vlm"]["loopback"]
    assert [s["skill"] for s in report["steps"]] == ["horizontal_pull", "open", "grasp", "move", "open"]
    assert report["rejected_plans"] == 0 and report["infrastructure"] == {}


def test_an_unknown_object_exits_2_naming_it(tmp_path, capsys) -> None:
    code = main(["vask", "plan", "--task", "OS", "--image", _image(tmp_path), "--instruction",
                 "Stack the banana onto the platform"])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == ""
    assert "cannot plan task OS: object 'banana' is not in the scene of task OS" in captured.err


def test_endpoint_without_an_endpoint_exits_2_saying_what_to_give(tmp_path, capsys) -> None:
    code = main(["vask", "plan", "--task", "OS", "--image", _image(tmp_path), "--planner", "endpoint"])
    err = capsys.readouterr().err
    assert code == 2 and "no VLM endpoint configured" in err and "--base-url and --model" in err


def test_loopback_contradicting_planner_exits_2(tmp_path, capsys) -> None:
    code = main(["vask", "plan", "--task", "OS", "--image", _image(tmp_path), "--loopback", "--planner", "grounded"])
    assert code == 2 and "--loopback means --planner keyword" in capsys.readouterr().err


def test_api_key_env_and_timeout_reach_the_endpoint(tmp_path, capsys, monkeypatch) -> None:
    from vtdp_ros.planner.loopback_vlm import LoopbackVLMServer, keyword_planner

    monkeypatch.setenv("MY_VLM_KEY", "sk-from-env")
    with LoopbackVLMServer(keyword_planner) as server:
        code = main(["vask", "plan", "--task", "PB", "--image", _image(tmp_path), "--planner", "endpoint",
                     "--base-url", server.base_url, "--model", "served-model", "--api-key-env", "MY_VLM_KEY",
                     "--timeout-s", "7.5", "--json"])
        requests = server.requests
    captured = capsys.readouterr()
    assert code == 0, captured.err
    report = json.loads(captured.out)
    assert report["planner"] == "endpoint" and report["vlm"]["model"] == "served-model"
    assert requests[0].headers["Authorization"] == "Bearer sk-from-env"
    assert requests[0].body["model"] == "served-model" and requests[0].body["response_format"]["type"] == "json_schema"
    assert [s["skill"] for s in report["steps"]] == ["grasp", "move", "rotate", "rotate"]


def test_an_unreadable_image_exits_2(tmp_path, capsys) -> None:
    missing = tmp_path / "nope.png"
    with pytest.raises(SystemExit) as caught:  # argparse checks the path (arguments.existing_file)
        main(["vask", "plan", "--task", "OS", "--image", str(missing), "--loopback"])
    assert caught.value.code == 2 and f"no such file: {missing}" in capsys.readouterr().err
    garbage = tmp_path / "garbage.png"
    garbage.write_bytes(b"not a png")
    assert main(["vask", "plan", "--task", "OS", "--image", str(garbage), "--loopback"]) == 2
    assert f"cannot read {garbage}" in capsys.readouterr().err


def test_every_planning_command_takes_the_planner_flags() -> None:
    from vtdp_ros.cli import build_parser
    from vtdp_ros.commands.vask import planner_name
    from vtdp_ros.planner.knowledge_base import load_vask_config

    parser, config = build_parser(), load_vask_config()
    for command in (["vask", "plan"], ["vask", "run"], ["datagen"]):
        base = [*command, "--task", "OS"]
        args = parser.parse_args([*base, "--planner", "smollm2", "--api-key-env", "K", "--timeout-s", "2.5"])
        assert (planner_name(args, config), args.api_key_env, args.timeout_s) == ("smollm2", "K", 2.5)
        assert planner_name(parser.parse_args(base), config) == "grounded"  # config/vask.yaml planner
        assert planner_name(parser.parse_args([*base, "--loopback"]), config) == "keyword"
        assert planner_name(parser.parse_args([*base, "--base-url", "http://h/v1"]), config) == "endpoint"
