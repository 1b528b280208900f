"""The VT-DP part of `make demo`: the committed checkpoint drives one episode of the same task in the sim graph.

``run_policy_demo(out_dir)`` runs models/policy/vtdp_OS (fp16, CPU config) for one OS episode through the graph
path of ``vtdp policy eval --via graph`` (vtdp_ros.eval.graph_eval: policy_node and twin_merger as processes,
the sim cell judged from the privileged state) and writes ``policy_demo_summary.json`` and ``policy_demo.png``
(the end state of the scene beside the TCP path). The scene seed defaults to 1000: the checkpoint was trained on
demos of seeds 200..299, which an evaluation never reuses. That checkpoint solves 20 of 30 seeded OS episodes
(models/policy/vtdp_OS/README.md): the summary reports what happened, success or not.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

CHECKPOINT = "models/policy/vtdp_OS/policy_fp16.safetensors"
TASK = "OS"
SUMMARY = "policy_demo_summary.json"
PICTURE = "policy_demo.png"


def default_checkpoint() -> Path:
    """The committed OS checkpoint, found in the checkout or an installed share/ (sim_bridge.resources)."""
    from sim_bridge.resources import models_dir

    return models_dir() / "policy" / "vtdp_OS" / "policy_fp16.safetensors"


def run_policy_demo(out_dir: str | Path, checkpoint: str | Path | None = None, task: str = TASK, seed: int = 1000,
                    max_steps: int | None = None, threads: int = 1) -> dict[str, Any]:
    """One episode of ``checkpoint`` (default: the committed vtdp_OS) in the lockstep sim graph; writes the
    summary JSON and the picture into ``out_dir`` and returns the summary."""
    from vtdp_ros.eval.graph_eval import evaluate_graph

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    checkpoint = Path(checkpoint) if checkpoint is not None else default_checkpoint()
    end: dict[str, Any] = {}

    def episode_end(world: Any, result: dict[str, Any]) -> None:
        from sim_bridge.tasks.render import render_view

        end["rgb"] = render_view(world, "overview", 720, 480)
        end["subgoals"] = {k: bool(v) for k, v in world.task.subgoals().items()}

    started = time.perf_counter()
    figures = evaluate_graph(task, "vtdp", checkpoint, 1, seed, max_steps, threads, trace=True,
                             episode_end=episode_end)
    trace = figures.pop("episodes_trace")[0]
    summary = {
        "task": task, "seed": seed, "checkpoint": str(checkpoint), "via": "graph",
        "success": bool(figures["successes"][0]), "steps": figures["episode_steps"][0],
        "max_steps": max_steps, "subgoals": end.get("subgoals"),
        "protective_stop": figures["protective_stops"] > 0,
        "avg_contact_force_n": figures["avg_contact_force_n"], "avg_hand_force_n": figures["avg_hand_force_n"],
        "max_hand_force_n": figures["max_hand_force_n"], "safety_filter_flags": figures["safety_filter_flags"],
        "inference_hz": figures["inference_hz"], "steps_per_s": figures["steps_per_s"],
        "dropped_commands": figures["dropped_commands"], "seconds": round(time.perf_counter() - started, 1),
        "picture": PICTURE,
        "note": ("VT-DP (CPU config, fp16) trained on 86 VASK OS demos (0.40 success over 30 seeded episodes); "
                 "see models/policy/vtdp_OS/README.md"),
    }
    _picture(out / PICTURE, end.get("rgb"), np.asarray(trace["tcp_m"], float), summary)
    (out / SUMMARY).write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def _picture(path: Path, rgb: np.ndarray | None, tcp_m: np.ndarray, summary: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), gridspec_kw={"width_ratios": [1.5, 1, 1]})
    if rgb is not None:
        axes[0].imshow(rgb)
    axes[0].set_axis_off()
    outcome = "success" if summary["success"] else ("protective stop" if summary["protective_stop"] else "no success")
    axes[0].set_title(f"{summary['task']} seed {summary['seed']}: end state after {summary['steps']} steps "
                      f"({outcome})", fontsize=9)
    if len(tcp_m):
        axes[1].plot(tcp_m[:, 0], tcp_m[:, 1], "-", lw=1)
        axes[1].plot(tcp_m[0, 0], tcp_m[0, 1], "go", label="start")
        axes[1].plot(tcp_m[-1, 0], tcp_m[-1, 1], "rs", label="end")
        axes[1].legend(fontsize=7)
        axes[2].plot(np.arange(1, len(tcp_m) + 1), tcp_m[:, 2], "-", lw=1)
    axes[1].set(xlabel="x (m)", ylabel="y (m)", title="TCP path, top view (base frame)")
    axes[1].set_aspect("equal", adjustable="datalim")
    axes[2].set(xlabel="control step", ylabel="z (m)", title="TCP height")
    fig.suptitle("VT-DP policy in the sim graph (policy_node -> safety filter -> sim_robot)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
