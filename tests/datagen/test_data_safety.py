"""Datagen data safety: SIGINT/SIGTERM mid-episode, kill -9 then a rerun, one run per folder (lock), torn
.partial bags repaired or deleted, the manifest never torn. Every bag left under the output folder is read
through with rosbags' AnyReader and listed in the manifest."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from msgs_py import topics as T
from vtdp_ros.datagen import interrupts
from vtdp_ros.datagen.filtering import MANIFEST, Manifest
from vtdp_ros.datagen.generate import INTERRUPTED, PlanFailed, generate
from vtdp_ros.datagen.lock import LOCK_NAME, FolderLock, FolderLocked
from vtdp_ros.datagen.recording import load_datagen_config
from vtdp_ros.graph.bagging import recover_partials

# a signal ends the run within seconds (measured 2-5 s; 12.7 s once with the suite on both cores at load ~9)
STOP_WITHIN_S = 20

REPO = Path(__file__).resolve().parents[2]
DATAGEN = [sys.executable, "-m", "vtdp_ros.cli", "datagen", "--task", "OS", "--loopback"]


# ---- helpers -------------------------------------------------------------------------------------
def _events(bag: Path) -> list[str]:
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == T.EPISODE_EVENTS.name]
        return [json.loads(reader.deserialize(raw, c.msgtype).data)["event"]
                for c, _, raw in reader.messages(connections=conns)]


def _check_folder(out: Path) -> dict[str, dict]:
    """Every .mcap under ``out`` reads through and is listed in the manifest; no leftovers. Entries by id."""
    entries = {e["episode_id"]: e for e in json.loads((out / MANIFEST).read_text())["episodes"]}
    listed = {str(out / e["bag"]) for e in entries.values() if e["bag"]}
    bags = sorted({p.parent for p in out.rglob("*.mcap")})
    for bag in bags:
        with AnyReader([bag]) as reader:
            assert sum(1 for _ in reader.messages()) > 0, bag
        assert str(bag) in listed, f"{bag} not in the manifest"
    assert {str(b) for b in bags} == listed
    assert not (out / ".partial").exists() and not (out / LOCK_NAME).exists()
    assert not list(out.glob(".*.tmp"))
    return entries


def _start(out: Path, seed: int, episodes: int) -> subprocess.Popen:
    return subprocess.Popen([*DATAGEN, "--seed", str(seed), "--episodes", str(episodes), "--out", str(out)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_partial(out: Path, proc: subprocess.Popen, timeout_s: float = 150.0,
                  not_in: frozenset[str] = frozenset()) -> str:
    """Episode id of the first bag being recorded (``.partial/<id>`` exists) not in ``not_in``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        partial = out / ".partial"
        found = [p.name for p in partial.iterdir() if p.name not in not_in] if partial.is_dir() else []
        if found:
            return found[0]
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        time.sleep(0.01)
    proc.kill()
    raise AssertionError("no episode bag started")


def _stop(proc: subprocess.Popen, sig: int) -> tuple[float, str]:
    sent = time.monotonic()
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    return time.monotonic() - sent, err


# ---- real runs (subprocess `vtdp datagen`) ---------------------------------------------------------
def test_sigterm_mid_episode_and_a_second_run_is_refused(tmp_path):
    out = tmp_path / "os"
    run = _start(out, 1, 3)
    try:
        _wait_partial(out, run)
        second = subprocess.run([*DATAGEN, "--seed", "40", "--out", str(out)], cwd=REPO, capture_output=True,
                                text=True, timeout=120)
        assert second.returncode == 2, second.stderr[-1500:]
        assert "another vtdp datagen run is writing into" in second.stderr and f"pid {run.pid}" in second.stderr
        # the episode open now (the first, or a later one if the refused run took long)
        eid = _wait_partial(out, run)
        seconds, err = _stop(run, signal.SIGTERM)
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    assert run.returncode == 128 + signal.SIGTERM and seconds < STOP_WITHIN_S, (run.returncode, seconds, err[-1500:])
    assert "interrupted by SIGTERM" in err and "Traceback" not in err
    entries = _check_folder(out)
    assert entries[eid]["reject_reason"] == INTERRUPTED and entries[eid]["bag"] == f"rejected/{eid}"
    assert _events(out / "rejected" / eid) == ["start", "abort"]
    assert "OS_seed00040" not in entries


def test_sigint_as_an_episode_starts(tmp_path):
    out = tmp_path / "os"
    run = _start(out, 2, 2)
    try:
        eid = _wait_partial(out, run)
        seconds, err = _stop(run, signal.SIGINT)  # Ctrl-C just as the bag is created
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    assert run.returncode == 128 + signal.SIGINT and seconds < STOP_WITHIN_S, (run.returncode, seconds, err[-1500:])
    assert "interrupted by SIGINT" in err and "Traceback" not in err
    entries = _check_folder(out)
    assert list(entries) == [eid] and entries[eid]["reject_reason"] == INTERRUPTED
    assert _events(out / "rejected" / eid)[-1] == "abort"


def test_kill_9_mid_episode_then_rerun_on_the_same_seed(tmp_path):
    out = tmp_path / "os"
    run = _start(out, 7, 1)
    try:
        _wait_partial(out, run)
        time.sleep(1.0)
    finally:
        run.kill()  # SIGKILL: no cleanup at all (lock, open bag under .partial/)
        run.communicate()
    assert (out / LOCK_NAME).is_file() and (out / ".partial" / "OS_seed00007").is_dir()
    rerun = subprocess.run([*DATAGEN, "--seed", "7", "--episodes", "1", "--json", "--out", str(out)], cwd=REPO,
                           capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert "taking over the stale lock" in rerun.stderr and "Traceback" not in rerun.stderr
    assert "left by a process that died while recording" in rerun.stderr
    entries = _check_folder(out)
    assert entries["OS_seed00007"]["reject_reason"] != INTERRUPTED  # recorded again, in full
    assert json.loads(rerun.stdout.strip().splitlines()[-1])["recorded"] == 1


# ---- in-process: lock, recovery, manifest ----------------------------------------------------------
@pytest.fixture(scope="module")
def world():
    from sim_bridge.world import SimWorld

    with SimWorld(seed=0) as w:
        yield w


def _no_plan(world, seed):
    raise PlanFailed("no plan (test)")


def _generate(out: Path, world, seed: int = 0, episodes: int = 1) -> dict:
    return generate("OS", episodes, seed, out, _no_plan, load_datagen_config(), lambda w: None, world=world)


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _write_lock(out: Path, pid: int, **extra) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / LOCK_NAME).write_text(json.dumps({"pid": pid, "host": socket.gethostname(), "what": "vtdp datagen run",
                                             "started": "2026-01-01T00:00:00+00:00", **extra}))


def test_live_lock_refuses_and_stale_lock_is_taken_over(tmp_path, world, capsys):
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        _write_lock(tmp_path, sleeper.pid)
        with pytest.raises(FolderLocked, match=rf"another vtdp datagen run is writing into .*pid {sleeper.pid}"):
            _generate(tmp_path, world)
        assert not (tmp_path / MANIFEST).exists()
    finally:
        sleeper.kill()
        sleeper.wait()
    _write_lock(tmp_path, _dead_pid())
    figures = _generate(tmp_path, world)
    assert figures["rejected"] == {"plan_failed": 1}
    assert "taking over the stale lock" in capsys.readouterr().err
    assert not (tmp_path / LOCK_NAME).exists()  # released at the end


def test_lock_of_a_reused_pid_is_stale(tmp_path):
    _write_lock(tmp_path, os.getpid(), start_ticks=1)  # this pid, but a process started at another time
    warnings = []
    with FolderLock(tmp_path, "test", warn=warnings.append) as lock:
        assert lock.took_over and lock.took_over["start_ticks"] == 1
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
    assert warnings and not (tmp_path / LOCK_NAME).exists()
    _write_lock(tmp_path, os.getpid(), host="elsewhere")
    with pytest.raises(FolderLocked, match="another host"):
        FolderLock(tmp_path).acquire()


_TORN_WRITER = """
import os, sys
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from vtdp_ros.graph.bagging import EpisodeBag
bag = EpisodeBag(sys.argv[1], sys.argv[2], {"/vtdp/episode_events": "std_msgs/msg/String"})
for i in range(int(sys.argv[3])):
    bag.write("/vtdp/episode_events", i, serialize_message(String(data="x" * 1000)))
os._exit(9)  # dies like kill -9: no summary, no metadata.yaml
"""


def _torn(out: Path, eid: str, messages: int) -> None:
    proc = subprocess.run([sys.executable, "-c", _TORN_WRITER, str(out), eid, str(messages)], cwd=REPO,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True, text=True)
    assert proc.returncode == 9, proc.stderr[-1000:]


def test_torn_partial_is_repaired_into_rejected_and_listed(tmp_path, world, capsys):
    _torn(tmp_path, "OS_seed00003", 3000)  # ~3 MB: complete 1 MB chunks reached the disk
    _torn(tmp_path, "OS_seed00004", 5)  # nothing reached the disk
    (tmp_path / ".partial" / "OS_seed00005").mkdir()
    (tmp_path / ".partial" / "OS_seed00005" / "OS_seed00005.mcap").write_bytes(os.urandom(4000))
    with pytest.raises(Exception):  # noqa: B017 - the torn bag really is unreadable as it is
        with AnyReader([tmp_path / ".partial" / "OS_seed00003"]) as reader:
            list(reader.messages())
    _write_lock(tmp_path, _dead_pid())
    _generate(tmp_path, world, seed=10)
    err = capsys.readouterr().err
    assert "OS_seed00003 left by a process that died while recording: repaired" in err
    assert "OS_seed00004 left by a process that died while recording: deleted" in err
    entries = _check_folder(tmp_path)
    repaired = entries["OS_seed00003"]
    assert repaired["reject_reason"] == INTERRUPTED and repaired["bag"] == "rejected/OS_seed00003"
    assert repaired["task"] == "OS" and repaired["seed"] == 3 and "repaired" in repaired["failure"]
    with AnyReader([tmp_path / "rejected" / "OS_seed00003"]) as reader:
        stamps = [t for _, t, _ in reader.messages()]
    assert 1000 <= len(stamps) < 3000 and stamps == list(range(len(stamps)))  # a prefix, in order
    assert "OS_seed00004" not in entries and "OS_seed00005" not in entries


def test_unlisted_bag_is_listed_and_replaced_by_a_rerun(tmp_path, world, capsys):
    """A run killed between placing a bag and writing its entry: the next run lists it; a rerun of that
    seed replaces it (here the rerun's planning fails: the entry has no bag, and no bag is left)."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from vtdp_ros.graph.bagging import EpisodeBag

    bag = EpisodeBag(tmp_path, "OS_seed00020", {"/joint_states": "std_msgs/msg/String"})
    bag.write("/joint_states", 1, serialize_message(String(data="y")))
    bag.finish()
    _generate(tmp_path, world, seed=30)
    assert "was not listed in the manifest" in capsys.readouterr().err
    entries = _check_folder(tmp_path)
    assert entries["OS_seed00020"]["reject_reason"] == INTERRUPTED and entries["OS_seed00020"]["recorded_steps"] == 1
    _generate(tmp_path, world, seed=20)
    entries = _check_folder(tmp_path)
    assert entries["OS_seed00020"]["reject_reason"] == "plan_failed" and not (tmp_path / "OS_seed00020").exists()


def test_recover_moves_a_closed_partial_and_skips_finished_ones(tmp_path):
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from vtdp_ros.graph.bagging import EpisodeBag

    bag = EpisodeBag(tmp_path, "ep1", {"/a": "std_msgs/msg/String"})
    bag.write("/a", 1, serialize_message(String(data="y")))
    bag.abandon()  # closed, left under .partial/
    done = EpisodeBag(tmp_path, "ep2", {"/a": "std_msgs/msg/String"})
    done.write("/a", 1, serialize_message(String(data="z")))
    done.finish()
    (tmp_path / ".partial" / "ep2").mkdir()  # a stale copy of a finished episode
    found = {r.episode_id: r for r in recover_partials(tmp_path, tmp_path / "rejected")}
    assert found["ep1"].action == "moved" and found["ep1"].counts == {"/a": 1}
    assert found["ep2"].action == "deleted" and (tmp_path / "ep2").is_dir()
    assert not (tmp_path / ".partial").exists()
    with pytest.raises(FileExistsError, match="stale partial"):
        (tmp_path / ".partial" / "ep3").mkdir(parents=True)
        EpisodeBag(tmp_path, "ep3", {"/a": "std_msgs/msg/String"})


def test_bad_manifest_is_a_clear_error(tmp_path, world):
    (tmp_path / MANIFEST).write_text("{not json")
    with pytest.raises(ValueError, match=r"manifest.json: not a datagen manifest"):
        _generate(tmp_path, world)


def test_manifest_write_leaves_no_tmp_and_is_whole(tmp_path):
    manifest = Manifest(tmp_path, {"max_mean_contact_force_n": 5.0})
    manifest.write()
    assert json.loads((tmp_path / MANIFEST).read_text())["episodes"] == [] and not list(tmp_path.glob(".*.tmp"))


def test_signals_are_deferred_while_files_are_written():
    # What was installed before (a background job started by a non-interactive shell ignores SIGINT).
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    with interrupts.handling_signals():
        with pytest.raises(interrupts.Interrupted) as raised:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)  # the handler raises at once outside deferred()
        assert raised.value.exit_code == 143
    with interrupts.handling_signals():
        reached = []
        with pytest.raises(interrupts.Interrupted, match="SIGINT"):
            with interrupts.deferred():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.2)
                reached.append("after the signal")  # not interrupted mid-write
                assert interrupts.pending()
                interrupts.check()  # a safe point: raises here
                reached.append("never")
        assert reached == ["after the signal"]
    with interrupts.handling_signals():  # an executing episode: at once, but never inside a bag write
        reached = []
        with pytest.raises(interrupts.Interrupted, match="SIGTERM"):
            with interrupts.deferred(), interrupts.responsive():
                with interrupts.deferred():
                    os.kill(os.getpid(), signal.SIGTERM)
                    time.sleep(0.2)
                    reached.append("write finished")
                reached.append("never")
        assert reached == ["write finished"]
    assert {sig: signal.getsignal(sig) for sig in before} == before  # handlers restored
