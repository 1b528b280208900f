"""The ROS workspace install: `colcon build` of this package into a temporary workspace, then the installed
executables (as `ros2 run vtdp_ros <node>` finds them: ament index prefix + lib/vtdp_ros/<node>) find
their config/models in share/vtdp_ros, not in the checkout. Plus the resolver's lookup order in-process.

colcon lives in .venv/colcon (Makefile: pip install --target .venv/colcon -r requirements-dev.txt). The
file takes 16 s on a quiet machine (colcon build 1.6 s) and 4-5 min when the 2 cores are crowded (colcon 43 s).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sim_bridge import resources

# a colcon build and installed processes: 16 s on a quiet machine, 4 min 19 s at load average 19 (2 cores)
pytestmark = pytest.mark.timeout(900)

REPO = Path(__file__).resolve().parents[2]
COLCON = Path(os.environ.get("VTDP_COLCON_PATH", REPO / ".venv" / "colcon"))
# what a source checkout holds besides the package (never copied into the workspace)
_NOT_SOURCE = (".git", ".venv", "episodes", "data", "runs", "build", "install", "log", "demo_out", "docs",
               "__pycache__", ".pytest_cache", ".ruff_cache", ".hypothesis", "*.egg-info", "tests")


# ---- the resolver's order (in-process, no build) ----------------------------------------------------------
def _fake_prefix(root: Path, with_index: bool) -> Path:
    """An install prefix with share/vtdp_ros/{config,models} (and the ament index marker when asked)."""
    for kind in ("config", "models"):
        (root / "share" / "vtdp_ros" / kind).mkdir(parents=True)
    if with_index:
        marker = root / "share" / "ament_index" / "resource_index" / "packages"
        marker.mkdir(parents=True)
        (marker / "vtdp_ros").write_text("")
    return root


@pytest.fixture
def installed_layout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Path]:
    """The resolver as seen from an installed copy: no checkout beside the code, a workspace prefix on
    AMENT_PREFIX_PATH, another prefix as sys.prefix."""
    site = tmp_path / "site-packages"  # no setup.py/package.xml: not a checkout
    (site / "config").mkdir(parents=True)
    (site / "models").mkdir()
    ament = _fake_prefix(tmp_path / "ws_install", with_index=True)
    prefix = _fake_prefix(tmp_path / "prefix", with_index=False)
    monkeypatch.setattr(resources, "SOURCE_ROOT", site)
    monkeypatch.setattr(resources, "_installed_prefixes", lambda: [("sys.prefix", prefix)])
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(ament))
    for env in resources.ENV_VARS.values():
        monkeypatch.delenv(env, raising=False)
    return {"site": site, "ament": ament, "prefix": prefix}


def test_lookup_order_installed(installed_layout: dict[str, Path], tmp_path: Path,
                                monkeypatch: pytest.MonkeyPatch) -> None:
    ament, prefix, site = installed_layout["ament"], installed_layout["prefix"], installed_layout["site"]
    explicit = tmp_path / "my_config"
    explicit.mkdir()
    monkeypatch.setenv("VTDP_CONFIG_DIR", str(explicit))
    assert resources.resolve("config") == (explicit, "$VTDP_CONFIG_DIR")
    monkeypatch.delenv("VTDP_CONFIG_DIR")
    assert resources.resolve("config") == (ament / "share/vtdp_ros/config", "ament index")
    monkeypatch.delenv("AMENT_PREFIX_PATH")
    assert resources.resolve("config") == (prefix / "share/vtdp_ros/config", "share/vtdp_ros beside sys.prefix")
    shutil.rmtree(prefix / "share/vtdp_ros/config")
    assert resources.resolve("config") == (site / "config", "source tree")
    assert resources.resolve("models")[0] == prefix / "share/vtdp_ros/models"


def test_checkout_reads_its_own_data_before_an_install(installed_layout: dict[str, Path]) -> None:
    site = installed_layout["site"]
    (site / "setup.py").write_text("")
    (site / "package.xml").write_text("")
    assert resources.resolve("config") == (site / "config", "source tree")


def test_not_found_lists_every_place_searched(installed_layout: dict[str, Path], tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "empty_ws"))
    shutil.rmtree(installed_layout["prefix"] / "share/vtdp_ros/config")
    shutil.rmtree(installed_layout["site"] / "config")
    with pytest.raises(resources.ResourceNotFoundError) as error:
        resources.config_dir()
    message = str(error.value)
    for expected in ("$VTDP_CONFIG_DIR: unset", "ament index: vtdp_ros not in AMENT_PREFIX_PATH",
                     str(installed_layout["prefix"] / "share/vtdp_ros/config"), "source tree", "(missing)"):
        assert expected in message, message


def test_variable_naming_no_directory_is_an_error(installed_layout: dict[str, Path], tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("VTDP_MODELS_DIR", str(tmp_path / "nowhere"))
    with pytest.raises(resources.ResourceNotFoundError, match=r"\$VTDP_MODELS_DIR=.*nowhere: not a directory"):
        resources.models_dir()
    with pytest.raises(ValueError, match="resource kind"):
        resources.resolve("assets")


# ---- colcon build + installed executables ---------------------------------------------------------------
@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not (COLCON / "colcon_core").is_dir():
        message = f"colcon not installed at {COLCON} (make venv installs requirements-dev.txt there)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    ws = tmp_path_factory.mktemp("colcon_ws")
    shutil.copytree(REPO, ws / "src" / "vtdp_ros", ignore=shutil.ignore_patterns(*_NOT_SOURCE), symlinks=True)
    env = dict(os.environ, PYTHONPATH=str(COLCON))
    env.pop("AMENT_PREFIX_PATH", None)
    started = time.monotonic()
    build = subprocess.run([sys.executable, "-m", "colcon", "build", "--base-paths", "src"], cwd=ws, env=env,
                           capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    print(f"colcon build: {time.monotonic() - started:.1f} s")
    return ws


def _sourced_env(ws: Path) -> dict[str, str]:
    """The environment after `source install/setup.bash`, starting from one without the checkout on
    PYTHONPATH (the tests' conftest puts it there)."""
    base = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH")}
    out = subprocess.run(["bash", "-c", "source install/setup.bash && env -0"], cwd=ws, env=base,
                         capture_output=True, timeout=60, check=True).stdout
    return dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)


def _ros2_run_path(env: dict[str, str], executable: str) -> Path:
    """What `ros2 run vtdp_ros <executable>` starts: <prefix from the ament index>/lib/vtdp_ros/<executable>."""
    code = "from ament_index_python.packages import get_package_prefix; print(get_package_prefix('vtdp_ros'))"
    prefix = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60,
                            check=True).stdout.strip().splitlines()[-1]
    return Path(prefix) / "lib" / "vtdp_ros" / executable


def test_installed_data_files(workspace: Path) -> None:
    share = workspace / "install" / "vtdp_ros" / "share" / "vtdp_ros"
    for relative in ("config/robot.yaml", "config/safety.yaml", "config/graphs/real.yaml", "config/policy/vtdp.yaml",
                     "config/tasks/OS.yaml", "models/skills/grasp/force_penalty/policy.zip",
                     "models/policy/vtdp_OS/policy_fp16.safetensors", "launch_scripts/real_graph.py", "package.xml"):
        assert (share / relative).is_file(), relative
    assert not list(share.rglob("events.out.tfevents*")), "training logs are not installed"
    for executable in ("sim_robot_node", "twin_merger_node", "real_graph", "vtdp"):
        assert (workspace / "install/vtdp_ros/lib/vtdp_ros" / executable).is_file(), executable


def test_installed_cli_finds_share(workspace: Path, tmp_path: Path) -> None:
    env = _sourced_env(workspace)
    vtdp = _ros2_run_path(env, "vtdp")
    run = subprocess.run([str(vtdp), "resources", "--json"], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    report = json.loads(run.stdout[run.stdout.index("{"):])
    install = workspace / "install" / "vtdp_ros"
    assert Path(report["code"]).is_relative_to(install), report["code"]  # not the checkout's code
    for kind in ("config", "models", "launch_scripts"):
        assert report[kind]["source"] == "ament index", report[kind]
        assert Path(report[kind]["path"]) == install / "share" / "vtdp_ros" / kind
    # not sourced (no AMENT_PREFIX_PATH), only the package on PYTHONPATH: share/ beside the install prefix
    bare = {k: v for k, v in env.items() if k != "AMENT_PREFIX_PATH"}
    run = subprocess.run([sys.executable, "-m", "vtdp_ros.cli", "resources", "--json"], cwd=tmp_path, env=bare,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    report = json.loads(run.stdout[run.stdout.index("{"):])
    assert report["config"]["source"] == "share/vtdp_ros beside install prefix of sim_bridge", report["config"]


def test_installed_node_runs_with_its_config(workspace: Path, tmp_path: Path, ros_processes, ros_domain: int) -> None:
    from graph.harness import Probe

    from msgs_py import topics as T

    env = _sourced_env(workspace)
    env["ROS_DOMAIN_ID"], env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = str(ros_domain), "LOCALHOST"
    node = _ros2_run_path(env, "sim_robot_node")
    # a config dir without robot.yaml: the installed node names the file it could not find and exits 2
    empty = tmp_path / "empty_config"
    empty.mkdir()
    failed = subprocess.run([str(node)], cwd=tmp_path, env=dict(env, VTDP_CONFIG_DIR=str(empty)),
                            capture_output=True, text=True, timeout=120)
    assert failed.returncode == 2 and f"config file not found: {empty}" in failed.stderr, failed.stderr[-2000:]
    log = (tmp_path / "node.log").open("w")
    proc = ros_processes.start([str(node)], env=env, stdout=log, stderr=subprocess.STDOUT)
    probe = Probe("install_probe")
    try:
        probe.listen(T.JOINT_STATES)
        got = probe.spin_until(lambda: bool(probe.messages[T.JOINT_STATES.name]) or proc.poll() is not None, 90)
        output = (tmp_path / "node.log").read_text()
        assert got and proc.poll() is None, f"installed sim_robot_node exit={proc.poll()}:\n{output[-3000:]}"
        assert list(probe.messages[T.JOINT_STATES.name][0].name) == list(T.UR_JOINT_NAMES)
        assert "not found" not in output
    finally:
        probe.close()
        log.close()


def test_installed_real_graph_runs_from_the_install(workspace: Path, tmp_path: Path, ros_domain: int) -> None:
    """`ros2 run vtdp_ros real_graph --drivers vendor`: the installed launcher reads the installed real.yaml and
    starts the installed nodes (no driver processes in vendor mode), which find their configs and keep running."""
    import signal

    env = _sourced_env(workspace)
    env["ROS_DOMAIN_ID"], env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = str(ros_domain), "LOCALHOST"
    launcher = subprocess.Popen([str(_ros2_run_path(env, "real_graph")), "--drivers", "vendor",
                                 "--startup-timeout-s", "3"], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and launcher.stdout is not None:
            line = launcher.stdout.readline()
            if not line:
                break
            lines.append(line.rstrip())
            if line.startswith("[graph] MISSING /joint_states"):
                break
        assert any(line.startswith("[graph] MISSING /joint_states") for line in lines), lines[-30:]
        assert "[graph] DRIVERS vendor" in lines
        assert {"twin_merger", "recorder", "safety"} <= {m.group(1) for line in lines
                                                         if (m := re.match(r"\[graph\] STARTED (\S+) ", line))}
        assert not any("DIED" in line or "not found" in line for line in lines), lines[-30:]
        os.killpg(launcher.pid, signal.SIGINT)
        assert launcher.wait(timeout=60) == 0
    finally:
        if launcher.poll() is None:
            os.killpg(launcher.pid, signal.SIGKILL)
            launcher.wait()
