"""`vtdp policy report`: Tables 3 and 4 with the paper's numbers beside ours, "not run" cells, the robustness
table and the plots, from real eval JSONs (1-episode `vtdp policy eval --save` runs of tiny checkpoints, the
committed OS checkpoint's 30-episode eval.json, a recorded `vtdp vask run --json`); clear errors for bad inputs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from tests.policy.test_model import SHAPES, TINY
from vtdp_ros.cli import main
from vtdp_ros.policy.checkpoint import save_checkpoint
from vtdp_ros.policy.policy import make_policy
from vtdp_ros.policy.report import ReportError, collect, load_vlm_planning, write_report

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[2]
DATA = Path(__file__).resolve().parent / "fixtures"
# recorded with `vtdp vask run --task OS --episodes 1 --seed 1000 --loopback --json` (skills mode, before --mode)
VASK_RUN = DATA / "vask_run_OS_seed1000_loopback.json"
# recorded with `vtdp vask run --task OS --mode waypoints --episodes 1 --seed 1000 --json` (offline grounded planner)
WAYPOINTS = DATA / "vask_waypoints_OS_seed1000.json"


def _checkpoint(folder: Path, method: str) -> Path:
    import dataclasses

    torch.manual_seed(0)
    policy = make_policy(dataclasses.replace(TINY, method=method), SHAPES)
    return save_checkpoint(folder / f"{method}.safetensors", policy, policy)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    folder = tmp_path_factory.mktemp("report")
    results = folder / "results"
    committed = REPO / "models/policy/vtdp_OS/policy_fp16.safetensors"
    # A protective stop from real whole-hand contact: the committed OS checkpoint on seed 1024 in a config copy
    # whose crush limit is 1 N, so the first hand-object contact of its reach trips it (whatever the checkpoint).
    low_limit = folder / "config"
    shutil.copytree(REPO / "config", low_limit)
    safety = low_limit / "safety.yaml"
    safety.write_text(safety.read_text().replace("max_hand_object_force_n: 40.0", "max_hand_object_force_n: 1.0"))
    runs = [("OS", "vtdp", committed, ["--seed", "1024", "--max-steps", "120"], low_limit),
            ("OS", "dp3", None, [], None), ("OP", "vtdp", None, [], None), ("OS", "vtdp", None, ["--perturb"], None)]
    for task, method, checkpoint, extra, config_dir in runs:
        with pytest.MonkeyPatch.context() as patch:   # a module fixture: no function-scoped monkeypatch
            if config_dir is not None:
                patch.setenv("VTDP_CONFIG_DIR", str(config_dir))
            code = main(["policy", "eval", "--task", task, "--method", method, "--checkpoint",
                         str(checkpoint or _checkpoint(folder, method)), "--episodes", "1", "--seed", "700",
                         "--max-steps", "3", "--threads", "1", "--save", "--results-dir", str(results), "--json",
                         *extra])
        assert code == 0
    shutil.copy(WAYPOINTS, results / "OS" / "vlm_planning.json")
    return results


def test_tables_hold_ours_beside_the_paper(results, tmp_path, capsys):
    capsys.readouterr()
    out = tmp_path / "out"
    assert main(["policy", "report", "--results", str(results), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["results"]["nominal"] == {"vtdp": ["OP", "OS"], "dp3": ["OS"], "vlm_planning": ["OS"]}
    assert summary["results"]["perturbed"] == {"vtdp": ["OS"]}
    text = (out / "report.md").read_text()
    rows: dict[str, str] = {}
    for line in text.splitlines():
        if line.startswith("| ") and " | " in line:
            rows.setdefault(" | ".join(line.split(" | ")[:2]), line)  # the first table's row
    # Table 3: the paper's row verbatim, ours with episode counts, partial averages labelled, absent cells "not run"
    assert "| PC (vision w/ tactile): VT-DP | paper | 0.90 | 0.73 | 0.63 | 0.90 | 28 | 0.79 | 0.0134 |" in text
    ours = rows["| VT-DP | ours"]
    assert "| 0.00 (n=1) | 0.00 (n=1) | not run | not run |" in ours and "(2/4 tasks)" in ours
    saved = json.loads((results / "OS" / "vtdp.json").read_text())
    assert saved["protective_stops"] == 1 and saved["episode_hand_forces_n"][0]  # real whole-hand samples
    assert rows["| RGB | ours"].count("not run") == 7  # 4 tasks, freq, avg, var
    # Table 4: the VLM Planning row from the waypoints JSON (1 successful episode, 232 steps, 3.4186 N)
    assert "| VLM Planning (vask run --mode waypoints) | ours | 1.00 (n=1) | not run | not run | not run |" in text
    assert "| 232 (n=1) |" in text and "| 3.419 (n=1) |" in text and "(mode 'waypoints')" in text
    assert "| VLM Planning | paper | 170 | 306 | / | 345 |" in text
    assert "| oracle_demos + VT-DP (privileged scripted demos, stand-in for human data) | ours | not run |" in text
    assert "| Human data+VT-DP | paper | 0.809 | 0.493 | 0.932 | 0.196 |" in text
    # pad force: the OS run's own mean if its pads touched before the stop (checkpoint-dependent), and the tiny OP
    # policy's, which never touches, "no contact": a missing figure is not a zero
    os_pads = saved["avg_contact_force_n"]
    os_cell = "no contact" if os_pads is None else f"{os_pads:.3f}"
    assert f"| VASK+VT-DP | ours | {os_cell} (n=1) | no contact (n=1) |" in text
    assert "| VASK+VT-DP | 1 of 1 | 0 of 1 | not run | not run |" in text  # protective stops
    # where the stops happen, from the eval JSON's protective_stop_causes (the one OS stop of the tiny policy)
    stop_section = text.split("## Where the protective stops happen")[1].split("## Where the episodes got to")[0]
    stop_rows = [line for line in stop_section.splitlines()
                 if line.startswith("| VT-DP | OS |")]
    cause = next(iter(saved["protective_stop_causes"]))
    assert stop_rows == [f"| VT-DP | OS | 1 of 1 | {cause} 1 |"] and cause.split(":")[0] in (
        "hand_object_force", "environment_force")
    # where the episodes got to: the eval JSON's sub-goal rates in the task's order (whatever this checkpoint reached)
    subgoal_rows = [line for line in text.split("## Where the episodes got to")[1].split("\n## ")[0].splitlines()
                    if line.startswith("| VT-DP | OS |")]
    order = ["block_grasped", "block_lifted", "block_above_platform", "block_on_platform"]  # the task's order
    rates = saved["subgoal_reached_rates"]
    assert sorted(rates) == sorted(order) and rates["block_on_platform"] == 0.0  # stopped: never placed
    assert subgoal_rows == ["| VT-DP | OS | " + " -> ".join(f"{name} {rates[name]:.2f}" for name in order) + " |"]
    # how each result ran: the committed OS checkpoint with its own ensembling, the tiny checkpoints without
    runs = text.split("## How each result ran")[1].split("\n## ")[0]
    ensemble = json.loads((REPO / "models/policy/vtdp_OS/policy_fp16.json").read_text())["config"]["temporal_ensemble"]
    assert "| VT-DP | OS | 2 | " + ("off" if ensemble is None else f"on, m = {ensemble:g}") + " |" in runs
    assert "| VT-DP | OP | 2 | off |" in runs and "| DP3 | OS | 2 | off |" in runs
    # robustness: nominal -> perturbed, with how many episodes left the training ranges
    assert "Robustness" in text and "0.00 (n=1) -> 0.00 (n=1, " in text and "ep. out of range" in text
    for name in ("success.png", "contact_forces.png"):
        assert (out / name).stat().st_size > 10_000 and f"]({name})" in text


def test_committed_eval_json_with_banner_lines_and_forces(tmp_path):
    """models/policy/vtdp_OS/eval.json, read as a JSON captured from stdout with PyBullet's banner lines first."""
    (tmp_path / "OS").mkdir()
    banner = "pybullet build time: Jan 29 2025 23:17:20\n" * 2
    committed = json.loads((REPO / "models/policy/vtdp_OS/eval.json").read_text())
    (tmp_path / "OS" / "vtdp.json").write_text(banner + json.dumps(committed))
    summary = write_report(tmp_path, vlm_planning=[VASK_RUN])
    text = (tmp_path / "report.md").read_text()
    assert summary["results"]["nominal"] == {"vtdp": ["OS"], "vlm_planning": ["OS"]}
    assert "does not state its mode" in text  # a skills-mode `vask run` JSON carries no "mode": flagged
    # the committed figures, as the tables format them (success to 2 places, force to 3)
    assert f"| VT-DP | ours | {committed['success_rate']:.2f} (n=30) | not run |" in text
    assert f"| {committed['avg_contact_force_n']:.3f} (n=30) |" in text
    assert "Robustness" not in text  # no perturbed results
    # how it ran: the committed checkpoint's own temporal ensembling, as its eval JSON records it
    ensemble = committed["temporal_ensemble"]
    how = "off" if ensemble is None else f"on, m = {ensemble:g}"
    assert f"| VT-DP | OS | {committed['n_action_steps']} | {how} |" in text


def test_bad_inputs_fail_naming_the_file(results, tmp_path, capsys):
    bad = tmp_path / "bad"
    (bad / "OS").mkdir(parents=True)
    data = json.loads((results / "OS" / "dp3.json").read_text())
    (bad / "OS" / "vtdp.json").write_text(json.dumps(data))  # a dp3 result filed as vtdp
    with pytest.raises(ReportError, match=r"vtdp.json: method is 'dp3', but the file is for method 'vtdp'"):
        collect(bad)
    (bad / "OS" / "vtdp.json").write_text(json.dumps({**data, "method": "vtdp", "success_rate": "high"}))
    with pytest.raises(ReportError, match="success_rate: expected a finite number"):
        collect(bad)
    (bad / "OS" / "vtdp.json").write_text(json.dumps({**data, "method": "vtdp",
                                                      "subgoal_reached_rates": {"block_grasped": 1.5}}))
    with pytest.raises(ReportError, match="subgoal_reached_rates: expected"):
        collect(bad)
    (bad / "OS" / "vtdp.json").write_text(json.dumps({**data, "method": "vtdp", "temporal_ensemble": -1}))
    with pytest.raises(ReportError, match="temporal_ensemble: expected null"):
        collect(bad)
    (bad / "OS" / "vtdp.json").write_text("not json")
    with pytest.raises(ReportError, match="not a JSON object"):
        collect(bad)
    skills = tmp_path / "skills.json"
    skills.write_text(json.dumps({**json.loads(VASK_RUN.read_text()), "mode": "skills"}))
    with pytest.raises(ReportError, match="needs `vask run --mode waypoints`"):
        load_vlm_planning(skills)
    with pytest.raises(ReportError, match="task is 'OS', expected PB"):
        load_vlm_planning(VASK_RUN, "PB")
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:  # argparse's one-line error
        main(["policy", "report", "--results", str(tmp_path / "none")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such directory" in err[0]
