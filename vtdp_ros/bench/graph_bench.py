"""`vtdp bench graph`: the sim graph in real-time mode; camera-publish -> merged-cloud latency and rates.

Starts launch_scripts/sim_graph.py (config/graphs/sim.yaml) under a ROS_DOMAIN_ID leased for this
run with loopback-only discovery, waits for READY, then listens (raw, header-only parsing) for
``--duration-s``: latency = arrival of /vtdp/policy/visual_points - its header stamp (the camera
frame's capture stamp, wall clock in real-time mode); rates from the publishers' stamps (camera_info
and the pad contact wrench, published with the same stamps as the clouds).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from vtdp_ros import arguments
from vtdp_ros.graph.ros_env import DomainLease, configure_ros_env

REPO = Path(__file__).resolve().parents[2]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration-s", type=arguments.positive_float, default=10.0, help="measurement window")
    parser.add_argument("--warmup-s", type=arguments.nonnegative_float, default=2.0, help="ignored start after READY")
    parser.add_argument("--config", default="config/graphs/sim.yaml", help="graph config (real-time mode)")


def _wait_ready(proc: subprocess.Popen, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"sim graph exited before READY (code {proc.poll()})")
        if "[graph] READY" in line:
            return
        if "[graph] MISSING" in line or "[graph] DIED" in line:
            raise RuntimeError(f"sim graph failed to start: {line.strip()}")
    raise RuntimeError("sim graph not READY in time")


def run(args: argparse.Namespace) -> dict:
    """Figures: latency_p50_ms, latency_p99_ms, camera_hz, tactile_hz, merged_hz."""
    lease = DomainLease()
    os.environ["ROS_DOMAIN_ID"] = str(lease.domain_id)
    configure_ros_env()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from msgs_py import topics as T
    from msgs_py.stamps import header_from_cdr
    from vtdp_ros.graph.rates import RateSampler, percentiles_ms

    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    launcher = subprocess.Popen(
        [
            sys.executable,
            "-u",
            "-m",  # the launch_scripts package: the same from a checkout and from an install
            "launch_scripts.sim_graph",
            "--config",
            getattr(args, "config", "config/graphs/sim.yaml"),
        ],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )
    context = rclpy.Context()
    try:
        _wait_ready(launcher, 120)
        # keep draining the launcher's stdout (its nodes inherit it), so no process blocks on a full pipe
        threading.Thread(target=lambda: [None for _ in launcher.stdout], daemon=True).start()
        rclpy.init(context=context)
        node = rclpy.create_node("graph_bench", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        window = 100_000
        samplers = {k: RateSampler(window) for k in ("camera", "tactile", "merged")}
        latencies_s: list[float] = []
        measuring = {"on": False}

        def on_merged(data: bytes) -> None:
            now_s = time.time()
            stamp_ns, _ = header_from_cdr(data)
            if measuring["on"]:
                latencies_s.append(now_s - stamp_ns / 1e9)
                samplers["merged"].add(stamp_ns / 1e9)

        def stamp_into(name: str):  # noqa: ANN202
            def callback(data: bytes) -> None:
                if measuring["on"]:
                    samplers[name].add(header_from_cdr(data)[0] / 1e9)

            return callback

        qos = T.qos_profile("sensor_latest")
        node.create_subscription(T.POLICY_VISUAL.msg_class, T.POLICY_VISUAL.name, on_merged, qos, raw=True)
        # rates from the small topics published in the same callbacks as the clouds (same stamps):
        # subscribing to the 1.4 MB cloud itself would load the machine being measured
        info = T.CAMERA_DEPTH_INFO
        node.create_subscription(info.msg_class, info.name, stamp_into("camera"), qos, raw=True)
        left = T.pad_topics("left").contact
        node.create_subscription(left.msg_class, left.name, stamp_into("tactile"), qos, raw=True)
        for phase, duration in (("warmup", float(args.warmup_s)), ("measure", float(args.duration_s))):
            measuring["on"] = phase == "measure"
            end = time.monotonic() + duration
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.01)
        p50, p99 = percentiles_ms(latencies_s)
        executor.shutdown()
        node.destroy_node()
        return {
            "latency_p50_ms": round(p50, 2),
            "latency_p99_ms": round(p99, 2),
            "camera_hz": round(samplers["camera"].mean_hz(), 2),
            "tactile_hz": round(samplers["tactile"].mean_hz(), 2),
            "merged_hz": round(samplers["merged"].mean_hz(), 2),
        }
    finally:
        rclpy.try_shutdown(context=context)
        if launcher.poll() is None:
            launcher.send_signal(2)  # SIGINT: the launcher stops its nodes cleanly
            try:
                launcher.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(launcher.pid, 9)
                launcher.wait()
        lease.release()
