"""`vtdp bench policy`: each OpenMP wait policy measured in its own process, the faster reported."""

from __future__ import annotations

import argparse

import pytest

from sim_bridge.config import config_dir
from vtdp_ros.bench import policy_bench


def test_bench_measures_both_wait_policies_and_reports_the_faster():
    cpu = config_dir() / "policy" / "cpu_vtdp.yaml"
    args = argparse.Namespace(config=cpu, cpu_config=cpu, threads=1, seconds=0.2, device="cpu",
                              omp_wait_policy="both")
    figures = policy_bench.run(args)
    both = figures["by_omp_wait_policy"]
    assert set(both) == {"PASSIVE", "ACTIVE"}
    assert figures["omp_wait_policy"] == max(both, key=lambda p: both[p]["inference_hz"])
    assert figures["inference_hz"] == both[figures["omp_wait_policy"]]["inference_hz"] > 0
    for key in ("params_m", "inference_hz", "reference_hz", "speedup"):
        assert key in figures and key in figures["cpu"]
    assert figures["fast_vs_reference_max_abs_diff"] < 1e-4  # the fast path computes the same actions


def test_a_failing_child_names_the_wait_policy(tmp_path):
    args = argparse.Namespace(config=tmp_path / "missing.yaml", cpu_config=tmp_path / "missing.yaml", threads=1,
                              seconds=0.1, device="cpu", omp_wait_policy="active")
    with pytest.raises(RuntimeError, match=r"OMP_WAIT_POLICY=ACTIVE(.|\n)*missing\.yaml"):
        policy_bench.run(args)
