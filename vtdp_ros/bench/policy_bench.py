"""`vtdp bench policy`: action-chunk predictions per second of VT-DP, fast path vs the eager reference.

Both figures use the same randomly initialised weights (speed does not depend on training), batch 1, 2
observation steps, 10 DDIM steps, fp32, ``--threads`` torch threads. inference_hz = full denoisings of an
action chunk per second through ``predict_action`` (observation encoded once, cached memory K/V and step
embeddings, inference_mode); reference_hz = ``predict_action_reference`` (eager, the observation re-encoded
at every denoising step, nothing cached). The two paths' actions are compared with the same noise.

OpenMP's wait policy decides batch-1 speed on a small CPU: passive waits pay a thread wake-up per parallel
region (~90 us here, ~600 regions a prediction), spinning waits collapse when the CPU is oversubscribed. It is
fixed when the OpenMP runtime starts, so each policy is measured in a child process of its own; the top-level
figures are those of ``--omp-wait-policy`` (default ``both``: each is measured, the faster fast path is
reported, and ``by_omp_wait_policy`` has both).
"""

from __future__ import annotations

import argparse
import os

# OpenMP threads that spin-wait for each other collapse on a shared, oversubscribed machine (measured here with 2
# threads at load ~10: 0.21 Hz spinning vs 12.5 Hz passive for the 13.27 M model). Must precede torch's import.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import torch  # noqa: E402

from sim_bridge.config import config_dir

SHAPES = {"point_cloud": [256, 3], "tactile_point_cloud": [128, 3], "state": [22], "action": [7], "img": [96, 96, 3]}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=None, help="paper-sized (default config/policy/vtdp.yaml)")
    parser.add_argument("--cpu-config", type=Path, default=None, help="default config/policy/cpu_vtdp.yaml")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=4.0, help="measuring time per figure")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--omp-wait-policy", choices=["both", "passive", "active"], default="both",
                        help="OpenMP wait policy of the measuring process (both: measure each, report the faster)")


def _obs(batch: int, n_obs: int, device: str) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {"point_cloud": torch.rand(batch, n_obs, 256, 3, generator=g).to(device),
            "tactile_point_cloud": torch.rand(batch, n_obs, 128, 3, generator=g).to(device),
            "state": torch.rand(batch, n_obs, 22, generator=g).to(device)}


def _rate(fn: Any, obs: dict[str, torch.Tensor], seconds: float, device: str) -> float:
    for _ in range(3):
        fn(obs)
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    sync()
    count, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds or count < 5:
        fn(obs)
        count += 1
    sync()
    return count / (time.perf_counter() - started)


def measure(config_path: Path, seconds: float, device: str = "cpu") -> dict[str, Any]:
    from vtdp_ros.policy.config import load_policy_config
    from vtdp_ros.policy.policy import make_policy, parameter_breakdown

    config = load_policy_config(config_path)
    torch.manual_seed(0)
    policy = make_policy(config, SHAPES).to(device).eval()
    obs = _obs(1, config.n_obs_steps, device)
    fast = policy.predict_action(obs, torch.Generator(device=device).manual_seed(1))["action_pred"]
    slow = policy.predict_action_reference(obs, torch.Generator(device=device).manual_seed(1))["action_pred"]
    inference_hz = _rate(policy.predict_action, obs, seconds, device)
    reference_hz = _rate(policy.predict_action_reference, obs, seconds, device)
    breakdown = parameter_breakdown(policy)
    return {"params_m": round(breakdown["total"] / 1e6, 3), "params": breakdown["total"],
            "inference_hz": round(inference_hz, 2), "reference_hz": round(reference_hz, 2),
            "speedup": round(inference_hz / reference_hz, 2),
            "fast_vs_reference_max_abs_diff": float((fast - slow).abs().max()),
            "config": str(config_path), "ddim_steps": config.diffusion.num_inference_steps,
            "n_obs_steps": config.n_obs_steps, "params_by_part": breakdown}


def measure_both_configs(paper: Path, cpu: Path, threads: int, seconds: float, device: str) -> dict[str, Any]:
    """This process's figures for the paper-sized config (top level) and the CPU config ("cpu")."""
    torch.set_num_threads(threads)
    figures = measure(paper, seconds, device)
    figures["cpu"] = measure(cpu, seconds, device)
    return figures


def _measure_in_child(wait_policy: str, paper: Path, cpu: Path, threads: int, seconds: float,
                      device: str) -> dict[str, Any]:
    env = dict(os.environ, OMP_WAIT_POLICY=wait_policy.upper())
    argv = [sys.executable, "-m", "vtdp_ros.bench.policy_bench", str(paper), str(cpu), str(threads), str(seconds),
            device]
    done = subprocess.run(argv, env=env, capture_output=True, text=True, check=False)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        raise RuntimeError(f"policy bench child (OMP_WAIT_POLICY={wait_policy.upper()}) failed "
                           f"(exit {done.returncode}): {done.stderr.strip()[-2000:]}")
    return json.loads(lines[-1])


def _rates(figures: dict[str, Any]) -> dict[str, float]:
    return {key: figures[key] for key in ("inference_hz", "reference_hz", "speedup")}


def run(args: argparse.Namespace) -> dict[str, Any]:
    device = getattr(args, "device", "cpu")
    threads = int(getattr(args, "threads", 2))
    seconds = float(getattr(args, "seconds", 4.0))
    choice = getattr(args, "omp_wait_policy", "both")
    paper = getattr(args, "config", None) or config_dir() / "policy" / "vtdp.yaml"
    cpu = getattr(args, "cpu_config", None) or config_dir() / "policy" / "cpu_vtdp.yaml"
    policies = ["passive", "active"] if choice == "both" else [choice]
    by_policy = {p.upper(): _measure_in_child(p, paper, cpu, threads, seconds, device) for p in policies}
    best = max(by_policy, key=lambda p: by_policy[p]["inference_hz"])
    figures = dict(by_policy[best])
    figures.update({"threads": threads, "device": device, "batch": 1, "dtype": "float32",
                    "omp_wait_policy": best,
                    "by_omp_wait_policy": {p: {**_rates(f), "cpu": _rates(f["cpu"])} for p, f in by_policy.items()},
                    "load_average_1min": round(os.getloadavg()[0], 2), "cpu_count": os.cpu_count()})
    return figures


if __name__ == "__main__":  # the child of run(): argv = paper cpu threads seconds device; one JSON line out
    _paper, _cpu, _threads, _seconds, _device = sys.argv[1:6]
    print(json.dumps(measure_both_configs(Path(_paper), Path(_cpu), int(_threads), float(_seconds), _device)))
