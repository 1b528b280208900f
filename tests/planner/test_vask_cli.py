"""`vtdp vask plan`: the loopback keyword planner (a rule table, not a VLM) end to end, and endpoint errors."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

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
    code = main(["vask", "plan", "--task", "OS", "--image", str(image), "--base-url", url, "--json"])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == ""
    assert f"cannot reach the VLM at {url}/chat/completions" in captured.err and "--loopback" in captured.err


def test_an_unreadable_image_exits_2(tmp_path, capsys) -> None:
    missing = tmp_path / "nope.png"
    assert main(["vask", "plan", "--task", "OS", "--image", str(missing), "--loopback"]) == 2
    assert f"cannot read {missing}" in capsys.readouterr().err
