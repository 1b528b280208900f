"""`vtdp demo` (`make demo`): the main job on embedded defaults, offline.

Plan "Grasp the block and stack it onto the platform" in the OS scene with the grounded planner (no network),
execute the plan with the trained skills while recording one rosbag2 (vtdp_ros.datagen.recording), judge it with
the paper's demo filter (config/datagen.yaml), and write ``demo_summary.json`` and ``demo.png`` (+ the D415's
last frame, ``camera_view.png``). The task may fail with the current checkpoints: the summary says so.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from vtdp_ros import arguments

TASK = "OS"
INSTRUCTION = "Grasp the block and stack it onto the platform"
BAG_DIR = "episode"  # demo_out/episode/<id>: the one recorded bag (replaced by each run)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo", help="the main job on embedded defaults: plan the OS stack offline, execute it with the skills, "
                     "record one bag, write a summary and a picture")
    # a string default goes through `type` too, so the default folder is checked like a given one
    parser.add_argument("--out", type=arguments.output_dir, default="demo_out",
                        help="output folder (summary JSON, PNG, the bag under episode/)")
    parser.add_argument("--seed", type=arguments.seed, default=0, help="scene seed of the OS task")
    parser.add_argument("--planner", choices=("grounded", "keyword"), default="grounded",
                        help="grounded: the offline default; keyword: the loopback rule-table fixture")
    parser.add_argument("--models-dir", type=arguments.existing_dir, default=None,
                        help="skill checkpoints (default: models/skills)")
    parser.add_argument("--policy-steps", type=arguments.positive_int, default=150,
                        help="then run the committed VT-DP checkpoint for this many control steps on the same task "
                             "in the lockstep sim graph (policy/ in --out)")
    parser.add_argument("--no-policy", action="store_true", help="skip the VT-DP part")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Plan -> execute while recording -> judge with the paper's filter -> summary + picture. An execution that
    fails the task is a valid outcome (reported as such); exit 1 only when nothing could be planned or run."""
    import shutil
    import time

    from tqdm import tqdm

    from sim_bridge.tasks.render import world_rgb
    from sim_bridge.world import SimWorld
    from vtdp_ros.datagen.filtering import judge
    from vtdp_ros.datagen.recording import EpisodeInterrupted, load_datagen_config, record_episode
    from vtdp_ros.planner.backends import open_planner
    from vtdp_ros.planner.knowledge_base import load_vask_config
    from vtdp_ros.planner.vask import PlanningFailedError, plan_task
    from vtdp_ros.skills.executor import PlanExecutor, load_executor_config
    from vtdp_ros.skills.executor.transitions import transition_hooks
    from vtdp_ros.skills.library import load_skill_library

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    bag_root = out / BAG_DIR
    if bag_root.exists():
        shutil.rmtree(bag_root)  # the demo's own folder: each run records its one bag afresh
    summary: dict[str, Any] = {"task": TASK, "instruction": INSTRUCTION, "seed": args.seed, "planner": args.planner}
    started = time.perf_counter()
    config = load_datagen_config()
    library = load_skill_library()
    steps = tqdm(total=4, desc="demo", unit="stage", file=sys.stderr)
    with SimWorld(seed=args.seed) as world:
        world.reset(task=TASK, seed=args.seed)
        start_rgb = world_rgb(world)
        steps.set_postfix_str(f"planning ({args.planner})")
        with contextlib.ExitStack() as stack:
            try:
                backend = stack.enter_context(open_planner(args.planner, load_vask_config(), library))
                planned = plan_task(INSTRUCTION, start_rgb, backend.client, library, backend.config, task=TASK)
            except (PlanningFailedError, ValueError) as error:
                steps.close()
                summary.update({"planned": False, "plan_error": f"{type(error).__name__}: {error}",
                                "task_success": False, "seconds": round(time.perf_counter() - started, 1)})
                _write(out, summary, start_rgb, None, None)
                print(f"vtdp demo: planning failed: {error}; summary in {out / 'demo_summary.json'}",
                      file=sys.stderr)
                return 1
            plan = planned.plan
            summary.update({"planned": True, "plan": [{"skill": s.skill, "params": s.params} for s in plan.steps],
                            "plan_attempts": planned.attempts})
            steps.update()
            steps.set_postfix_str("executing + recording")
            executor_config = load_executor_config()
            executor = PlanExecutor(world, world.task, executor_config, args.models_dir)
            # as `vtdp vask run`: after a failed step, bounded replanning through the same planner
            executor.replanner, executor.judge = transition_hooks(backend, INSTRUCTION, library, TASK,
                                                                  executor_config.transitions, world_rgb)
            try:
                recording = record_episode(world, executor, plan, bag_root, f"{TASK}_seed{args.seed:05d}", TASK,
                                           args.seed, config)
            except EpisodeInterrupted as stop:  # Ctrl-C: the bag is closed (rejected/); stop as asked
                raise stop.interrupt from None
        steps.update()
        end_rgb = world_rgb(world)
        frame = world.capture_camera()
        readings = world.read_tactile()
    steps.update()
    result = recording.result
    hand = result.hand_forces() if result is not None else None
    has_hand = hand is not None and bool(hand.contact_step_means_n)
    reason = judge(bool(result is not None and result.task_success), recording.mean_contact_force_n,
                   recording.peak_contact_force_n, config.max_mean_contact_force_n, config.max_peak_contact_force_n,
                   recording.error, hand_mean_n=hand.mean_hand_force_n if has_hand else None,
                   hand_peak_n=hand.max_hand_force_n if has_hand else None,
                   max_hand_mean_n=config.max_mean_hand_force_n, max_hand_peak_n=config.max_peak_hand_force_n)
    bag_mb = sum(f.stat().st_size for f in recording.bag_path.rglob("*") if f.is_file()) / 1e6
    summary.update({
        "task_success": bool(result is not None and result.task_success),
        "failure": recording.error or (result.failure if result is not None else None),
        "step_outcomes": [{"skill": r.skill, "kind": r.kind, "outcome": r.outcome, "steps": r.steps}
                          for r in (result.records if result is not None else [])],
        "path_length_steps": result.control_steps if result is not None else None,
        "replans": result.replans if result is not None else 0,
        "recorded_steps": recording.steps,
        "mean_contact_force_n": _round(recording.mean_contact_force_n),
        "peak_contact_force_n": _round(recording.peak_contact_force_n),
        "mean_hand_force_n": _round(hand.mean_hand_force_n) if has_hand else None,
        "protective_stop": result.protective_stop if result is not None else None,
        "kept_by_filter": reason is None, "reject_reason": reason,
        "bag": str(recording.bag_path), "bag_mb": round(bag_mb, 2),
        "bag_messages": dict(sorted(recording.counts.items())),
        "pads": {r.pad_name: {"normal_force_n": round(float(r.normal_force_n), 3),
                              "tactile_points": int(r.points_pad.shape[0])} for r in readings},
        "seconds": round(time.perf_counter() - started, 1),
    })
    _write(out, summary, start_rgb, end_rgb, recording, frame)
    steps.update()
    steps.close()
    verdict = "succeeded" if summary["task_success"] else f"did not succeed ({summary['failure']})"
    print(f"OS stack, seed {args.seed}, planner {args.planner}: "
          + " -> ".join(s["skill"] for s in summary["plan"]) + f"; the task {verdict}")
    print(f"  {summary['path_length_steps']} control steps, contact force mean {summary['mean_contact_force_n']} N "
          f"peak {summary['peak_contact_force_n']} N; filter: {'kept' if reason is None else reason}")
    print(f"  bag {summary['bag']} ({summary['bag_mb']} MB); summary and picture in {out}/")
    if not args.no_policy:
        # VT-DP (issue 11): the committed checkpoint on the same task, through policy_node in the lockstep graph
        from vtdp_ros.eval.demo_policy import run_policy_demo

        policy = run_policy_demo(out / "policy", max_steps=args.policy_steps)
        summary["policy"] = policy
        (out / "demo_summary.json").write_text(json.dumps(summary, indent=2, default=str))
        print(f"  VT-DP ({policy.get('checkpoint', 'models/policy/vtdp_OS')}): {args.policy_steps} steps max, "
              f"task success {policy.get('success')}; summary and picture in {out / 'policy'}/")
    return 0


def _round(value: float | None) -> float | None:
    return None if value is None else round(float(value), 4)


def _write(out: Path, summary: dict[str, Any], start_rgb: Any, end_rgb: Any, recording: Any,
           frame: Any = None) -> None:
    """demo_summary.json, demo.png (scene before / after, pad forces over the episode from the bag) and
    camera_view.png (the D415's last colour + depth frame)."""
    import cv2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = [out / "demo_summary.json", out / "demo.png"]
    forces = _pad_forces(recording.bag_path) if recording is not None else {}
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), constrained_layout=True)
    axes[0].imshow(start_rgb)
    axes[0].set_title(f"{TASK} seed {summary['seed']}: start")
    if end_rgb is not None:
        axes[1].imshow(end_rgb)
    axes[1].set_title("end: task " + ("succeeded" if summary.get("task_success") else "not achieved"))
    for axis in axes[:2]:
        axis.axis("off")
    for pad, series in forces.items():
        axes[2].plot(np.arange(len(series)) * 0.05, series, label=f"{pad} pad")
    axes[2].set_xlabel("sim time (s)")
    axes[2].set_ylabel("pad normal force (N)")
    axes[2].set_title("GelSight contact force (from the bag)" if forces else "no execution recorded")
    if forces:
        axes[2].legend()
    plan = " -> ".join(s["skill"] for s in summary.get("plan", [])) or "no plan"
    fig.suptitle(f'"{INSTRUCTION}" ({summary["planner"]}): {plan}')
    fig.savefig(out / "demo.png", dpi=100)
    plt.close(fig)
    if frame is not None:
        depth_vis = cv2.applyColorMap(cv2.convertScaleAbs(frame.depth_mm, alpha=255.0 / max(1, frame.depth_mm.max())),
                                      cv2.COLORMAP_TURBO)
        cv2.imwrite(str(out / "camera_view.png"), np.hstack([frame.rgb[:, :, ::-1], depth_vis]))
        files.append(out / "camera_view.png")
    summary["files"] = [str(f) for f in files]
    (out / "demo_summary.json").write_text(json.dumps(summary, indent=2))


def _pad_forces(bag: Path) -> dict[str, list[float]]:
    """Per pad, the contact wrench's normal force at every recorded step (read back from the bag)."""
    from rosbags.highlevel import AnyReader

    from msgs_py import topics as T

    series: dict[str, list[float]] = {}
    with AnyReader([bag]) as reader:
        for side in T.PAD_SIDES:
            topic = T.pad_topics(side).contact.name
            conns = [c for c in reader.connections if c.topic == topic]
            series[side] = [abs(float(reader.deserialize(raw, c.msgtype).wrench.force.z))
                            for c, _, raw in reader.messages(connections=conns)]
    return series
