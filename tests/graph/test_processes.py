"""Process lifetime: every node dies within 5 s of its launcher, even after kill -9 of it (parent-death
signal + getppid watchdog, vtdp_ros.graph.lifetime); the launcher removes its parameter folder (and a
later launcher those of killed ones); SIGTERM to a node is a clean exit (0, no traceback), and the
recorder closes its open episode into rejected/ and repairs a dead recorder's leftovers at startup."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ros_process_group import ProcessGroup
from rosbags.highlevel import AnyReader

from graph.harness import REPO, Launcher, Probe
from msgs_py import semantic
from msgs_py import topics as T
from vtdp_ros.graph.config import load_graph


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for its new parent to reap it counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat[stat.rfind(")") + 2] != "Z"


def _wait_gone(pids: dict[str, int], timeout_s: float) -> dict[str, int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and any(_alive(p) for p in pids.values()):
        time.sleep(0.05)
    return {name: pid for name, pid in pids.items() if _alive(pid)}


def _kill_leftovers(pids: dict[str, int]) -> None:
    for pid in pids.values():  # only if the test failed: never leave nodes behind
        if _alive(pid):
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _params_dirs(launcher_pid: int) -> list[Path]:
    return list(Path(tempfile.gettempdir()).glob(f"vtdp_graph_{launcher_pid}_*"))


def _node_pids(launcher: Launcher, config: str) -> dict[str, int]:
    return {p.name: launcher.pid_of(p.name) for p in load_graph(config).processes}


def test_kill_9_of_the_sim_launcher_takes_every_node_down(ros_processes: ProcessGroup) -> None:
    config = "config/graphs/sim.yaml"
    launcher = Launcher(ros_processes, config)
    pids: dict[str, int] = {}
    try:
        pids = _node_pids(launcher, config)
        assert launcher.wait_line(r"\[graph\] READY", 120), launcher.lines[-30:]
        assert len(_params_dirs(launcher.proc.pid)) == 1
        launcher.proc.kill()  # SIGKILL: the launcher runs no cleanup at all
        launcher.proc.wait()
        killed = time.monotonic()
        left = _wait_gone(pids, 5.0)
        assert not left, f"still running {time.monotonic() - killed:.1f} s after the launcher died: {left}"
        # its parameter folder outlives a kill -9; the next launcher's sweep removes it
        from launch_scripts.graph_runner import remove_stale_params_dirs

        stale = _params_dirs(launcher.proc.pid)
        assert len(stale) == 1 and set(stale) <= set(remove_stale_params_dirs())
        assert not _params_dirs(launcher.proc.pid)
    finally:
        _kill_leftovers(pids)


def test_kill_9_of_the_launcher_while_nodes_start(ros_processes: ProcessGroup, tmp_path: Path) -> None:
    """The launcher dies before its nodes have even imported rclpy (the getppid check's case)."""
    config = "config/graphs/real.yaml"
    # --drivers vendor: our driver nodes would try to reach the robot's (non-loopback) address
    launcher = Launcher(ros_processes, config, [f"recorder.out_dir={tmp_path}"], script="real_graph.py",
                        extra_args=["--drivers", "vendor"])
    pids: dict[str, int] = {}
    try:
        pids = _node_pids(launcher, config)
        launcher.proc.kill()
        launcher.proc.wait()
        left = _wait_gone(pids, 5.0)
        assert not left, f"still running 5 s after the launcher died: {left}"
    finally:
        _kill_leftovers(pids)
        for path in _params_dirs(launcher.proc.pid):
            subprocess.run(["rm", "-rf", str(path)], check=False)


def test_sigterm_of_the_launcher_stops_nodes_and_removes_its_params_folder(
    ros_processes: ProcessGroup, tmp_path: Path
) -> None:
    config = "config/graphs/real.yaml"
    launcher = Launcher(ros_processes, config, [f"recorder.out_dir={tmp_path}"], script="real_graph.py",
                        extra_args=["--startup-timeout-s", "3", "--drivers", "vendor"])
    pids: dict[str, int] = {}
    try:
        pids = _node_pids(launcher, config)
        assert launcher.wait_line(r"\[graph\] MISSING", 60), launcher.lines[-30:]  # nodes are up by now
        assert len(_params_dirs(launcher.proc.pid)) == 1
        launcher.proc.send_signal(signal.SIGTERM)
        assert launcher.proc.wait(timeout=30) == 0
        assert launcher.wait_line(r"\[graph\] SHUTDOWN SIGTERM", 5)
        assert not _params_dirs(launcher.proc.pid)
        assert not _wait_gone(pids, 5.0)
        assert not (tmp_path / ".vtdp.lock").exists()  # the recorder closed cleanly and released its folder
    finally:
        _kill_leftovers(pids)


_TORN_WRITER = """
import os, sys
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from vtdp_ros.graph.bagging import EpisodeBag
bag = EpisodeBag(sys.argv[1], "dead_episode", {"/vtdp/episode_events": "std_msgs/msg/String"})
for i in range(2500):
    bag.write("/vtdp/episode_events", i, serialize_message(String(data="x" * 1000)))
os._exit(9)
"""


def _episode_events(probe: Probe, kind: str) -> list[semantic.EpisodeEvent]:
    decoded = [semantic.decode(m, expected=semantic.EpisodeEvent) for m in probe.messages[T.EPISODE_EVENTS.name]]
    return [e for e in decoded if e.event == kind]


def test_sigterm_to_a_node_is_a_clean_exit(ros_processes: ProcessGroup, tmp_path: Path) -> None:
    torn = subprocess.run([sys.executable, "-c", _TORN_WRITER, str(tmp_path)], cwd=REPO, capture_output=True)
    assert torn.returncode == 9 and (tmp_path / ".partial" / "dead_episode").is_dir()
    probe = Probe("process_probe")
    probe.listen(T.EPISODE_EVENTS)
    logs = {name: tmp_path.parent / f"{tmp_path.name}_{name}.log" for name in ("recorder", "merger")}
    handles = {name: open(path, "w") for name, path in logs.items()}  # noqa: SIM115 - closed below
    try:
        recorder = ros_processes.start(
            [sys.executable, "-m", "vtdp_ros.nodes.recorder_node", "--ros-args", "-p", f"out_dir:={tmp_path}"],
            stdout=handles["recorder"], stderr=subprocess.STDOUT)
        merger = ros_processes.start([sys.executable, "-m", "vtdp_ros.nodes.twin_merger_node"],
                                     stdout=handles["merger"], stderr=subprocess.STDOUT)
        # the probe listens to the events too, so wait for the recorder's own subscription
        events = probe.publisher(T.EPISODE_EVENTS, wait_for_subscribers_s=60, subscriber_nodes=("recorder",))
        assert probe.spin_until(lambda: "twin_merger" in probe.node.get_node_names(), 60)
        events.publish(semantic.encode(semantic.EpisodeEvent("start", "episode_sigterm", task="none", seed=0)))
        assert probe.spin_until(lambda: _episode_events(probe, "recorder_opened"), 20)
        for proc in (recorder, merger):
            proc.send_signal(signal.SIGTERM)
        sent = time.monotonic()
        codes = [proc.wait(timeout=10) for proc in (recorder, merger)]
        seconds = time.monotonic() - sent
    finally:
        probe.close()
        for handle in handles.values():
            handle.close()
    text = {name: path.read_text() for name, path in logs.items()}
    assert codes == [0, 0] and seconds < 5, (codes, seconds, text)
    assert not any("Traceback" in t for t in text.values()), text
    # startup: the dead recorder's torn bag was repaired into rejected/
    assert "leftover .partial/dead_episode of a recorder that died: repaired" in text["recorder"]
    assert not (tmp_path / ".partial").exists() and not (tmp_path / ".vtdp.lock").exists()
    with AnyReader([tmp_path / "rejected" / "dead_episode"]) as reader:
        stamps = [t for _, t, _ in reader.messages()]
    assert 1000 <= len(stamps) < 2500 and stamps == list(range(len(stamps)))  # the chunks that reached the disk
    # shutdown mid-episode: closed into rejected/, a readable bag with the episode's connections
    with AnyReader([tmp_path / "rejected" / "episode_sigterm"]) as reader:
        assert {c.topic for c in reader.connections} >= {T.JOINT_STATES.name, T.POLICY_VISUAL.name}
        list(reader.messages())
