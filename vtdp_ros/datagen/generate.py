"""VASK demo generation: per episode reset the scene, plan, execute while recording, filter, place the bag.

The planner is a callable ``(world, seed) -> SkillPlan``: the CLI passes one that renders the scene and asks
the VLM (or the loopback keyword planner); tests pass a fixed plan. A planning failure (PlanFailed) is an
entry without a bag; any other exception from the planner propagates (e.g. an unreachable endpoint).

Data safety: one run at a time per output folder (FolderLock, ``<out>/.vtdp.lock``; a stale lock is taken
over); under it, leftovers of a process that died while recording (``.partial/``) are repaired into
``rejected/`` with a manifest entry (reason ``interrupted``) or deleted. SIGINT/SIGTERM stop the run: the
open episode's bag is closed into ``rejected/`` and listed as ``interrupted``, then :class:`Interrupted`
propagates. An episode listed as ``interrupted`` is recorded again by a run over its seed (its old bag is
replaced); any other existing bag is refused, unless the run resumes (``resume``: episodes listed as finished
are not run again).

Scale: ``workers`` > 1 runs the episodes in worker processes (vtdp_ros.datagen.workers) while this process
keeps the lock, the manifest and the planner; each episode's scene comes from its own seed, so the demos do
not depend on the number of workers.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import re
import shutil
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from msgs_py.semantic import SkillPlan
from vtdp_ros.datagen import interrupts
from vtdp_ros.datagen.filtering import MANIFEST, REJECTED_DIR, Manifest, ManifestEntry, judge, place_bag
from vtdp_ros.datagen.interrupts import Interrupted
from vtdp_ros.datagen.lock import FolderLock
from vtdp_ros.datagen.recording import DatagenConfig, EpisodeInterrupted, record_episode
from vtdp_ros.graph.bagging import recover_partials

INTERRUPTED = "interrupted"  # reject reason: SIGINT/SIGTERM, or the process died while recording
__all__ = ["INTERRUPTED", "Interrupted", "PlanExecutorFactory", "PlanFailed", "Planner", "check_free", "episode_id",
           "generate", "run_planned"]


class PlanFailed(Exception):
    """The planner gave no valid plan for this episode (recorded as plan_failed, the run goes on)."""


Planner = Callable[[Any, int], SkillPlan]


def episode_id(task: str, seed: int) -> str:
    return f"{task}_seed{seed:05d}"


def check_free(out_dir: Path, ids: Iterable[str], manifest: Manifest | None = None) -> None:
    """FileExistsError when a bag of one of these episodes is already in ``out_dir`` (kept or rejected),
    unless ``manifest`` lists that episode as interrupted (it is recorded again)."""
    for eid in ids:
        if manifest is not None and manifest.entries.get(eid, {}).get("reject_reason") == INTERRUPTED:
            continue
        for path in (out_dir / eid, out_dir / REJECTED_DIR / eid):
            if path.exists():
                raise FileExistsError(f"episode bag exists already: {path} (choose another --out or --seed)")


_EPISODE_ID = re.compile(r"^(?P<task>.+)_seed(?P<seed>\d+)$")


def _recover(out_dir: Path, manifest: Manifest) -> None:
    """Leftovers of a process that died while recording: a readable bag into rejected/ with its entry."""
    for found in recover_partials(out_dir, out_dir / REJECTED_DIR):
        print(f"datagen: {out_dir / '.partial' / found.episode_id} left by a process that died while recording: "
              f"{found.action} ({found.detail})", file=sys.stderr, flush=True)
        if found.path is None:
            continue
        match = _EPISODE_ID.match(found.episode_id)
        steps = found.counts.get("/joint_states", 0)
        manifest.add(ManifestEntry(
            found.episode_id, match["task"] if match else "", int(match["seed"]) if match else -1,
            str(found.path.relative_to(out_dir)), False, INTERRUPTED, False, None, steps, None, None, [],
            failure=f"the recording process died; {found.action}: {found.detail}"))


def generate(task: str, episodes: int, seed: int, out_dir: Path, planner: Planner, config: DatagenConfig,
             executor_factory: Callable[[Any], Any], progress: Callable[[Iterable[int]], Iterable[int]] = iter,
             world: Any = None, *, workers: int = 1, resume: bool = False, pool: Any = None,
             torch_threads: int = 1) -> dict[str, Any]:
    """Record ``episodes`` episodes (seeds seed..seed+episodes-1) into ``out_dir``; returns the run's figures.

    ``workers`` 1 records in this process; more spawn that many worker processes
    (vtdp_ros.datagen.workers.LocalProcessExecutor, or ``pool``: any EpisodeExecutor). Planning stays here,
    so ``executor_factory`` must pickle for workers > 1. ``resume``: episodes of the seed range that the
    manifest lists as finished (any reason but ``interrupted``) are not run again; their entries count in the
    figures. Torch runs with ``torch_threads`` in every process, so an episode's figures do not depend on
    ``workers``."""
    from sim_bridge.world import SimWorld

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    out_dir = Path(out_dir)
    seeds = [seed + i for i in range(episodes)]
    with interrupts.handling_signals(), FolderLock(out_dir, "vtdp datagen run"):
        with interrupts.deferred():
            manifest = Manifest(out_dir, {"max_mean_contact_force_n": config.max_mean_contact_force_n,
                                          "max_peak_contact_force_n": config.max_peak_contact_force_n,
                                          "contact_threshold_n": config.contact_threshold_n})
            _recover(out_dir, manifest)
            _list_unlisted(out_dir, manifest)
        finished = _finished(manifest, task, seeds) if resume else {}
        todo = [s for s in seeds if s not in finished]
        check_free(out_dir, [episode_id(task, s) for s in todo], manifest)
        entries: list[ManifestEntry] = []
        started = time.perf_counter()
        own_world = world is None
        world = world if world is not None else SimWorld(seed=seed)
        try:
            with _torch_threads(torch_threads):
                if todo and workers == 1 and pool is None:
                    for index in progress(range(len(todo))):
                        entries.append(_one(world, task, todo[index], out_dir, planner, config, executor_factory,
                                            manifest))
                elif todo:
                    entries = _run_pool(world, task, todo, out_dir, planner, config, executor_factory, manifest,
                                        pool, workers, torch_threads, progress)
        finally:
            if own_world:
                world.close()
    seconds = time.perf_counter() - started
    ran = {e.seed: e for e in entries}
    final = [finished[s] if s in finished else ran[s] for s in seeds if s in finished or s in ran]
    figures = _figures(task, episodes, final, out_dir)
    kept_now = sum(e.kept for e in entries)
    figures.update({
        "seconds_per_episode": round(seconds / len(entries), 2) if entries else None,
        # accepted demos per hour of this run's recording wall time (after the planner is loaded)
        "kept_per_hour": round(kept_now * 3600.0 / seconds, 1) if entries and seconds > 0 else None,
        "workers": pool.workers if pool is not None else workers,
        "ran": len(entries), "resumed_finished": len(finished), "wall_s": round(seconds, 1)})
    return figures


def _figures(task: str, episodes: int, entries: list[ManifestEntry], out_dir: Path) -> dict[str, Any]:
    kept = [e for e in entries if e.kept]
    rejected: dict[str, int] = {}
    for entry in entries:
        if entry.reject_reason:
            rejected[entry.reject_reason] = rejected.get(entry.reject_reason, 0) + 1
    forces = [e.mean_contact_force_n for e in kept if e.mean_contact_force_n is not None]
    hand = [e.mean_hand_force_n for e in entries if e.mean_hand_force_n is not None]
    hand_kept = [e.mean_hand_force_n for e in kept if e.mean_hand_force_n is not None]
    return {"task": task, "episodes": episodes, "recorded": sum(e.bag is not None for e in entries),
            "kept": len(kept), "kept_rate": round(len(kept) / episodes, 4), "rejected": dict(sorted(rejected.items())),
            "mean_contact_force_n_kept": round(float(np.mean(forces)), 4) if forces else None,
            # whole hand (sim_bridge.contacts): mean over the episodes' contact-step means; stops: episodes ended
            "mean_hand_force_n": round(float(np.mean(hand)), 4) if hand else None,
            "mean_hand_force_n_kept": round(float(np.mean(hand_kept)), 4) if hand_kept else None,
            "protective_stops": sum(e.protective_stop for e in entries),
            # plans asked for after failed steps (--replan), and the kept demos that needed one
            "replans": sum(e.replans for e in entries), "kept_after_replan": sum(e.replans > 0 for e in kept),
            "out": str(out_dir), "manifest": str(out_dir / MANIFEST)}


def _finished(manifest: Manifest, task: str, seeds: list[int]) -> dict[int, ManifestEntry]:
    """Entries of the seed range that a resumed run does not record again (every reason but interrupted)."""
    names = {f.name for f in dataclasses.fields(ManifestEntry)}
    found: dict[int, ManifestEntry] = {}
    for seed in seeds:
        entry = manifest.entries.get(episode_id(task, seed))
        if entry is None or entry.get("reject_reason") == INTERRUPTED:
            continue
        try:
            found[seed] = ManifestEntry(**{k: v for k, v in entry.items() if k in names})
        except TypeError as error:
            raise ValueError(f"{manifest.path}: entry {episode_id(task, seed)} cannot be resumed from: "
                             f"{error}") from None
    return found


@contextlib.contextmanager
def _torch_threads(threads: int) -> Iterator[None]:
    """The same torch thread count in this process as in the workers (float reductions depend on it)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _run_pool(world: Any, task: str, seeds: list[int], out_dir: Path, planner: Planner, config: DatagenConfig,
              executor_factory: Callable[[Any], Any], manifest: Manifest, pool: Any, workers: int,
              torch_threads: int,
              progress: Callable[[Iterable[int]], Iterable[int]]) -> list[ManifestEntry]:
    """Plan here (in seed order), execute and record in the workers, K episodes in flight; the manifest is
    written here only. A signal: every running episode is told to stop and its interrupted entry is listed."""
    import concurrent.futures
    import pickle

    from vtdp_ros.datagen.workers import LocalProcessExecutor, WorkerDied, outcome_of

    try:
        pickle.dumps(executor_factory)
    except Exception as error:  # noqa: BLE001 - any pickling failure means the same thing
        raise ValueError(f"workers > 1 need an executor factory that pickles (a module-level class, e.g. "
                         f"vtdp_ros.datagen.generate.PlanExecutorFactory); {executor_factory!r} does not: "
                         f"{error}") from None
    own_pool = pool is None
    pool = pool if pool is not None else LocalProcessExecutor(workers, torch_threads)
    bar = iter(progress(range(len(seeds))))
    next(bar, None)
    entries: list[ManifestEntry] = []
    pending = collections.deque(seeds)
    in_flight: dict[Any, int] = {}
    stopping = False

    def take(outcome: Any) -> None:
        with interrupts.deferred():
            for entry in outcome.entries:
                manifest.add(entry)
                entries.append(entry)

    try:
        try:
            while pending or in_flight:
                while pending and len(in_flight) < pool.workers:
                    job = _plan(world, task, pending.popleft(), out_dir, planner, config, executor_factory, manifest)
                    if isinstance(job, ManifestEntry):
                        entries.append(job)
                        next(bar, None)
                    else:
                        in_flight[pool.submit(job)] = job.seed
                if not in_flight:
                    continue
                done, _ = concurrent.futures.wait(list(in_flight), return_when=concurrent.futures.FIRST_COMPLETED)
                for future in done:
                    in_flight.pop(future)
                    outcome = outcome_of(future)
                    take(outcome)
                    if outcome.interrupted_by is not None:  # a signal reached the worker: the run stops
                        raise Interrupted(outcome.interrupted_by)
                    next(bar, None)
        except Interrupted:
            stopping = True
            pool.interrupt()
            for future in list(in_flight):
                try:
                    take(outcome_of(future, timeout_s=30.0))
                except (WorkerDied, concurrent.futures.TimeoutError):
                    pass  # its bag stays under .partial/: the next run repairs it
            raise
    finally:
        if own_pool:
            # stopping: every answer is in; the workers' exit (seconds on a loaded machine) is not waited for,
            # they end with this process (PR_SET_PDEATHSIG)
            pool.shutdown(cancel=True, wait=not stopping)
    return entries


@dataclasses.dataclass(frozen=True)
class ReplanSpec:
    """What a process needs to replan an episode after a failed step, as ``vtdp vask run`` does: the planner
    backend (vtdp_ros.planner.backends.open_planner's name), the endpoint changes, the instruction and the
    task. Picklable, so the worker processes build their own backend (once per process)."""

    planner: str
    instruction: str
    task: str
    endpoint: tuple[tuple[str, Any], ...] = ()   # base_url / model / api_key_env / timeout_s changes, as pairs


_REPLAN_BACKENDS: dict[ReplanSpec, Any] = {}     # open backends of this process, by spec
_REPLAN_EXIT = contextlib.ExitStack()             # closes the backends this process opened, at exit


def _replan_backend(spec: ReplanSpec) -> Any:
    backend = _REPLAN_BACKENDS.get(spec)
    if backend is None:
        import threading

        from vtdp_ros.planner.backends import open_planner
        from vtdp_ros.planner.knowledge_base import load_vask_config
        from vtdp_ros.skills.library import load_skill_library

        if not _REPLAN_BACKENDS:
            # Closed before the interpreter joins non-daemon threads (the keyword fixture serves HTTP from one):
            # a plain atexit handler runs after that join, so a worker process would never exit.
            register = getattr(threading, "_register_atexit", None)
            if register is not None:
                register(_REPLAN_EXIT.close)
            else:  # pragma: no cover - CPython < 3.9; worker processes run their finalizers before the join
                from multiprocessing import util

                util.Finalize(None, _REPLAN_EXIT.close, exitpriority=10)
        backend = _REPLAN_EXIT.enter_context(open_planner(spec.planner, load_vask_config(), load_skill_library(),
                                                          **dict(spec.endpoint)))
        _REPLAN_BACKENDS[spec] = backend
    return backend


@contextlib.contextmanager
def sharing_replan_backend(spec: ReplanSpec | None, backend: Any) -> Iterator[None]:
    """Replan with ``backend`` (already open in this process) for ``spec`` during the block, instead of
    opening a second one (the in-process path plans and replans through the same backend)."""
    if spec is None or spec in _REPLAN_BACKENDS:
        yield
        return
    _REPLAN_BACKENDS[spec] = backend
    try:
        yield
    finally:
        _REPLAN_BACKENDS.pop(spec, None)


@dataclasses.dataclass(frozen=True)
class PlanExecutorFactory:
    """world -> PlanExecutor with the trained skills; a picklable factory for the worker processes.

    ``replan``: after a failed step the executor asks the planner again (``transitions.max_replans`` times at
    most, config/executor.yaml), through a backend of its own process; None: a failed step ends the episode."""

    executor_config: Path | None = None
    models_dir: Path | None = None
    replan: ReplanSpec | None = None

    def __call__(self, world: Any) -> Any:
        from sim_bridge.tasks.render import world_rgb
        from vtdp_ros.skills.executor import PlanExecutor, load_executor_config
        from vtdp_ros.skills.executor.transitions import transition_hooks
        from vtdp_ros.skills.library import load_skill_library

        config = load_executor_config(self.executor_config)
        executor = PlanExecutor(world, world.task, config, self.models_dir)
        if self.replan is not None and config.transitions.max_replans > 0:
            executor.replanner, _ = transition_hooks(_replan_backend(self.replan), self.replan.instruction,
                                                     load_skill_library(), self.replan.task, config.transitions,
                                                     world_rgb)
        return executor


def _plan(world: Any, task: str, seed: int, out_dir: Path, planner: Planner, config: DatagenConfig,
          executor_factory: Callable[[Any], Any], manifest: Manifest) -> Any:
    """Reset the scene and plan: an EpisodeJob, or the plan_failed ManifestEntry (already listed)."""
    from vtdp_ros.datagen.workers import EpisodeJob

    eid = episode_id(task, seed)
    started = time.perf_counter()
    with interrupts.deferred():  # this episode's new entry replaces an interrupted one: so does its bag
        _drop_interrupted(out_dir, manifest, eid)
    world.reset(task=task, seed=seed)
    try:
        plan = planner(world, seed)
    except PlanFailed as error:
        entry = ManifestEntry(eid, task, seed, None, False, judge(False, None, None, 0, 0, planned=False), False,
                              None, 0, None, None, [], failure=str(error), seconds=time.perf_counter() - started)
        manifest.add(entry)
        return entry
    return EpisodeJob(task, seed, plan, out_dir, config, executor_factory)


def _one(world: Any, task: str, seed: int, out_dir: Path, planner: Planner, config: DatagenConfig,
         executor_factory: Callable[[Any], Any], manifest: Manifest) -> ManifestEntry:
    started = time.perf_counter()
    job = _plan(world, task, seed, out_dir, planner, config, executor_factory, manifest)
    if isinstance(job, ManifestEntry):
        return job
    return run_planned(world, task, seed, job.plan, out_dir, config, executor_factory, manifest.add, started)


def run_planned(world: Any, task: str, seed: int, plan: SkillPlan, out_dir: Path, config: DatagenConfig,
                executor_factory: Callable[[Any], Any], add: Callable[[ManifestEntry], None],
                started: float | None = None) -> ManifestEntry:
    """Execute ``plan`` in ``world`` (scene already reset to ``seed``) while recording; judge, place the bag and
    ``add`` its entry (the manifest's add here; a worker collects it for the parent). A signal: the bag is
    closed into rejected/, its ``interrupted`` entry added, then the interrupt propagates."""
    eid = episode_id(task, seed)
    started = time.perf_counter() if started is None else started
    skills = [s.skill for s in plan.steps]
    try:
        executor = executor_factory(world)
    except Exception as error:  # noqa: BLE001 - e.g. a missing checkpoint: an entry, then the next episode
        entry = ManifestEntry(eid, task, seed, None, False, judge(False, None, None, 0, 0, f"{error}"), False, None, 0,
                              None, None, skills, failure=f"{type(error).__name__}: {error}",
                              seconds=time.perf_counter() - started)
        add(entry)
        return entry
    with interrupts.deferred():  # from the bag's creation to its manifest entry: a signal waits for a whole step
        try:
            recording = record_episode(world, executor, plan, out_dir, eid, task, seed, config)
        except EpisodeInterrupted as stop:
            stopped = stop.recording
            add(ManifestEntry(
                eid, task, seed, str(stopped.bag_path.relative_to(out_dir)), False, INTERRUPTED, False, None,
                stopped.steps, stopped.mean_contact_force_n, stopped.peak_contact_force_n, skills,
                failure=stopped.error, seconds=time.perf_counter() - started))
            raise stop.interrupt from None
        result = recording.result
        success = bool(result.task_success) if result is not None else False
        hand = result.hand_forces() if result is not None else None
        hand_mean = hand.mean_hand_force_n if hand is not None and hand.contact_step_means_n else None
        hand_peak = hand.max_hand_force_n if hand is not None and hand.contact_step_means_n else None
        reason = judge(success, recording.mean_contact_force_n, recording.peak_contact_force_n,
                       config.max_mean_contact_force_n, config.max_peak_contact_force_n, recording.error,
                       hand_mean_n=hand_mean, hand_peak_n=hand_peak, max_hand_mean_n=config.max_mean_hand_force_n,
                       max_hand_peak_n=config.max_peak_hand_force_n)
        path = place_bag(out_dir, recording.bag_path, reason is None)
        entry = ManifestEntry(
            eid, task, seed, str(path.relative_to(out_dir)), reason is None, reason, success,
            result.control_steps if result is not None else None, recording.steps, recording.mean_contact_force_n,
            recording.peak_contact_force_n, skills,
            failure=recording.error if recording.error else (result.failure if result is not None else None),
            seconds=time.perf_counter() - started, mean_hand_force_n=hand_mean, peak_hand_force_n=hand_peak,
            protective_stop=bool(result is not None and result.protective_stop is not None),
            replans=result.replans if result is not None else 0)
        add(entry)
    return entry


def _list_unlisted(out_dir: Path, manifest: Manifest) -> None:
    """A finished bag without a manifest entry (a process killed between placing a bag and writing its entry,
    or while repairing one) is listed as interrupted, so the manifest names every bag in the folder."""
    from vtdp_ros.graph.bagging import read_counts

    listed = {entry.get("bag") for entry in manifest.entries.values()}
    folders = [out_dir, out_dir / REJECTED_DIR]
    for bag in sorted(p for folder in folders if folder.is_dir() for p in folder.iterdir()):
        rel = str(bag.relative_to(out_dir))
        if rel in listed or bag.name.startswith(".") or not (bag / "metadata.yaml").is_file():
            continue
        try:
            steps = read_counts(bag).get("/joint_states", 0)
        except Exception as error:  # noqa: BLE001 - left as it is, named on stderr
            print(f"datagen: {bag} is not listed in the manifest and cannot be read ({error})", file=sys.stderr)
            continue
        match = _EPISODE_ID.match(bag.name)
        print(f"datagen: {bag} was not listed in the manifest (a run died before writing its entry): listed as "
              f"{INTERRUPTED}", file=sys.stderr, flush=True)
        manifest.add(ManifestEntry(
            bag.name, match["task"] if match else "", int(match["seed"]) if match else -1, rel, False,
            INTERRUPTED, False, None, steps, None, None, [],
            failure="a run died after placing this bag, before writing its manifest entry"))


def _drop_interrupted(out_dir: Path, manifest: Manifest, eid: str) -> None:
    """An episode recorded again replaces its interrupted bag (check_free let only those through)."""
    entry = manifest.entries.get(eid)
    if entry is None or entry.get("reject_reason") != INTERRUPTED or not entry.get("bag"):
        return
    old = out_dir / entry["bag"]
    # the entry first: killed in between, the bag is unlisted and _list_unlisted lists it again
    manifest.entries[eid] = {**entry, "bag": None, "failure": f"{entry.get('failure')}; bag removed to record again"}
    manifest.write()
    if old.is_dir():
        shutil.rmtree(old)
    print(f"datagen: recording {eid} again (its bag {old} was interrupted)", file=sys.stderr, flush=True)
