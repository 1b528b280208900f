"""Worker processes for `vtdp datagen --workers K`, behind a small executor interface (no cluster engine).

:class:`EpisodeExecutor` is the contract: ``submit(job) -> Future[EpisodeOutcome]``, ``interrupt()`` (ask the
running episodes to stop: each closes its bag into ``rejected/`` and reports an ``interrupted`` entry) and
``shutdown()``. :class:`LocalProcessExecutor` implements it with a ``concurrent.futures.ProcessPoolExecutor``
(spawned processes: a fresh interpreter, no inherited PyBullet client or signal state); a cluster backend
would implement the same three methods.

Every worker owns one SimWorld for its lifetime and runs whole episodes: reset the scene to the job's seed,
execute the (already planned) plan while recording, judge, place the bag. The parent keeps the manifest, the
folder lock and the planner: a worker never writes the manifest, so there is one writer. An episode depends
only on its seed and plan (``SimWorld.reset`` reseeds every random stream; torch runs with the same thread
count in every process), so the demos do not depend on K.

Lifetime: a worker dies with the parent even after a SIGKILL (vtdp_ros.graph.lifetime: PR_SET_PDEATHSIG +
watchdog), closing an open bag into ``rejected/`` on the way when it can. No worker starts ROS: recording
through the graph with K graphs (each in a ROS domain of its own) is vtdp_ros.datagen.graph.
"""

from __future__ import annotations

import abc
import concurrent.futures
import dataclasses
import multiprocessing
import os
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Any

from msgs_py.semantic import SkillPlan

__all__ = ["EpisodeExecutor", "EpisodeJob", "EpisodeOutcome", "LocalProcessExecutor", "WorkerDied"]


class WorkerDied(RuntimeError):
    """A worker process ended without answering (killed, out of memory): its episode is repaired or listed as
    interrupted by the next run into the folder."""


@dataclasses.dataclass(frozen=True)
class EpisodeJob:
    """One episode for a worker: the scene (task, seed), the validated plan, where and how to record it."""

    task: str
    seed: int
    plan: SkillPlan
    out_dir: Path
    config: Any                                  # vtdp_ros.datagen.recording.DatagenConfig
    executor_factory: Callable[[Any], Any]       # world -> executor; must pickle (a module-level class)


@dataclasses.dataclass
class EpisodeOutcome:
    """What a worker sends back: the episode's manifest entries (0 or 1), whether a signal stopped it."""

    seed: int
    entries: list[Any]                           # vtdp_ros.datagen.filtering.ManifestEntry
    interrupted_by: int | None = None            # signal number when SIGINT/SIGTERM stopped the episode
    cancelled: bool = False                      # a stop came before the episode started: nothing recorded
    worker_pid: int = 0


class EpisodeExecutor(abc.ABC):
    """Where episodes run: local processes here; a cluster backend implements the same contract."""

    workers: int

    @abc.abstractmethod
    def submit(self, job: EpisodeJob) -> concurrent.futures.Future:
        """Start ``job``; the future's result is an :class:`EpisodeOutcome` (or :class:`WorkerDied`)."""

    @abc.abstractmethod
    def interrupt(self) -> None:
        """Ask every running episode to stop (its bag is closed into rejected/, its entry says interrupted)."""

    @abc.abstractmethod
    def shutdown(self, cancel: bool = False, wait: bool = True) -> None:
        """Release the workers; ``cancel`` drops jobs that have not started; ``wait`` for them to exit."""

    def __enter__(self) -> EpisodeExecutor:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.shutdown(cancel=True)


# ---- worker side (runs in the spawned processes) -----------------------------------------------------
_WORKER: dict[str, Any] = {"world": None, "stopping": False}


def _idle_signal(_signum: int, _frame: Any) -> None:
    # between episodes: remember the stop, never die here (a dead worker breaks the pool and every other
    # worker's answer with it)
    _WORKER["stopping"] = True


def _init_worker(parent_pid: int, torch_threads: int) -> None:
    os.environ["OMP_NUM_THREADS"] = str(torch_threads)
    os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _idle_signal)
    from vtdp_ros.graph import lifetime

    os.environ[lifetime.LAUNCHER_PID_ENV] = str(parent_pid)
    lifetime.die_with_launcher()
    import torch

    torch.set_num_threads(torch_threads)
    from sim_bridge.world import SimWorld

    _WORKER["world"] = SimWorld(seed=0)


def run_job(job: EpisodeJob) -> EpisodeOutcome:
    """Reset the worker's world to the job's scene and record the episode (vtdp_ros.datagen.generate)."""
    from vtdp_ros.datagen import generate, interrupts

    pid = os.getpid()
    if _WORKER["stopping"]:
        return EpisodeOutcome(job.seed, [], cancelled=True, worker_pid=pid)
    entries: list[Any] = []
    try:
        with interrupts.handling_signals():
            world = _WORKER["world"]
            world.reset(task=job.task, seed=job.seed)
            generate.run_planned(world, job.task, job.seed, job.plan, Path(job.out_dir), job.config,
                                 job.executor_factory, entries.append)
    except interrupts.Interrupted as stop:
        _WORKER["stopping"] = True
        return EpisodeOutcome(job.seed, entries, interrupted_by=stop.signum, worker_pid=pid)
    return EpisodeOutcome(job.seed, entries, worker_pid=pid)


# ---- parent side --------------------------------------------------------------------------------------
class LocalProcessExecutor(EpisodeExecutor):
    """K spawned worker processes on this machine (concurrent.futures.ProcessPoolExecutor)."""

    def __init__(self, workers: int, torch_threads: int = 1) -> None:
        if not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        if not isinstance(torch_threads, int) or torch_threads < 1:
            raise ValueError(f"torch_threads must be an integer >= 1, got {torch_threads!r}")
        self.workers = workers
        self._pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker,
            initargs=(os.getpid(), torch_threads))

    def submit(self, job: EpisodeJob) -> concurrent.futures.Future:
        return self._pool.submit(run_job, job)

    def _signal(self, signum: int) -> None:
        for process in list((getattr(self._pool, "_processes", None) or {}).values()):
            if process.is_alive() and process.pid is not None:
                try:
                    os.kill(process.pid, signum)
                except ProcessLookupError:
                    pass

    def interrupt(self) -> None:
        # SIGTERM reaches only this process when sent by pid (a terminal's Ctrl-C reaches the whole group)
        self._signal(signal.SIGTERM)

    def shutdown(self, cancel: bool = False, wait: bool = True) -> None:
        """``wait=False`` after a stop: the answers are in, so the workers are ended (SIGKILL) rather than waited
        for (freeing a worker's memory takes tens of seconds on a loaded machine, and the interpreter's exit would
        wait for it); a worker that did not answer leaves its bag under .partial/ for the next run to repair."""
        if not wait:
            self._signal(signal.SIGKILL)
        self._pool.shutdown(wait=wait, cancel_futures=cancel)


def outcome_of(future: concurrent.futures.Future, timeout_s: float | None = None) -> EpisodeOutcome:
    """The future's outcome; a dead worker process becomes :class:`WorkerDied` naming what happened."""
    try:
        return future.result(timeout=timeout_s)
    except concurrent.futures.process.BrokenProcessPool as error:
        raise WorkerDied(f"a datagen worker process ended without answering ({error}); run the same command "
                         "again with --resume: its episode is repaired or listed as interrupted") from None
