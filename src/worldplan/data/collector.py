"""Parallel, resumable data collection: nothing lost, nothing duplicated.

Episode ``i`` of a dataset is fully determined by the config and ``i`` (track seed
``collect.seed + i``, its policy and start mode drawn from ``(seed, i)``), so a run can stop at
any moment and the same command continues where it stopped: finished episodes are kept, missing
ones are made, and the result is byte-identical to an uninterrupted run.

Workers write episode files themselves (atomically, see :mod:`worldplan.data.episode`) and send
back only a one-line summary, so the parent's memory does not grow with the number of episodes.
The parent alone appends to ``manifest.jsonl``; on start it reconciles the manifest with the
files on disk, removes temporary files of killed writers and sets aside damaged files.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import sys
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from worldplan.config import Config, check_and_write_run_config
from worldplan.data.episode import EpisodeFileError, episode_file, episode_index, read_meta, save_episode
from worldplan.data.rollout import rollout
from worldplan.files import TMP_PREFIX, JsonLinesWriter, write_atomic

MANIFEST = "manifest.jsonl"
WORKER_RETRIES = 1  # a task whose worker process died is run again this many times


@dataclass(frozen=True)
class EpisodeTask:
    """What episode ``index`` of a dataset is: its track seed, policy and start mode."""

    index: int
    seed: int
    policy: str
    start: str


TaskFn = Callable[[EpisodeTask, str], dict[str, Any]]  # (task, out_dir) -> manifest entry


def _draw(rng: np.random.Generator, weights: dict[str, float]) -> str:
    names = sorted(weights)
    p = np.array([weights[n] for n in names])
    return names[int(rng.choice(len(names), p=p / p.sum()))]


def plan_episodes(cfg: Config) -> list[EpisodeTask]:
    """The episodes of a dataset; episode ``i`` does not depend on how many there are."""
    c = cfg.collect
    tasks = []
    for i in range(c.episodes):
        rng = np.random.default_rng([c.seed, i])
        policy = _draw(rng, c.mix) if c.policy == "mixed" else c.policy
        start = _draw(rng, c.start_mix) if c.start == "mixed" else c.start
        tasks.append(EpisodeTask(index=i, seed=c.seed + i, policy=policy, start=start))
    return tasks


# ----------------------------------------------------------------------------------------------
# Worker side


@dataclass
class _Worker:
    cfg: Config
    env: Any
    policies: dict[str, Any] = field(default_factory=dict)


_worker: _Worker | None = None  # one per worker process, built by _init_worker
_started: Any = None  # queue on which workers announce (pid, index) before running a task


def _die_with_parent(parent_pid: int) -> None:
    """Linux: have the kernel kill this worker if the collecting process dies (even by SIGKILL);
    if it died already, before this worker got here, exit now."""
    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    if os.getppid() != parent_pid:
        os._exit(1)


def _init_worker(cfg: Config, started: Any, parent_pid: int) -> None:
    global _worker, _started
    _die_with_parent(parent_pid)
    from worldplan.env import make_env

    _worker = _Worker(cfg=cfg, env=make_env(cfg.env))
    _started = started


def _announce_and_run(run_task: TaskFn, task: EpisodeTask, out_dir: str) -> dict[str, Any]:
    """Tell the parent this worker now runs ``task`` (so a crash can be pinned on it), then run it."""
    _started.put((os.getpid(), task.index))
    return run_task(task, out_dir)


def run_episode_task(task: EpisodeTask, out_dir: str) -> dict[str, Any]:
    """Worker side: play episode ``task`` and write its file; return its manifest entry."""
    from worldplan.policies import make_policy

    assert _worker is not None, "worker not initialised"
    if task.policy not in _worker.policies:
        _worker.policies[task.policy] = make_policy(task.policy, _worker.cfg, _worker.env)
    rng = np.random.default_rng([_worker.cfg.collect.seed, task.index, 1])
    episode = rollout(_worker.env, _worker.policies[task.policy], task.seed, task.start,
                      _worker.cfg.collect.max_steps, rng)
    episode.meta["index"] = task.index
    name = episode_file(task.index)
    save_episode(episode, Path(out_dir) / name)
    m = episode.meta
    return {"index": task.index, "file": name, "seed": task.seed, "policy": task.policy,
            "start": task.start, "start_tile": m["start_tile"], "length": len(episode),
            "score": m["score"]}


# ----------------------------------------------------------------------------------------------
# Parent side


@dataclass
class CollectReport:
    """What a collection run did; ``failures`` holds ``(task, message)`` pairs."""

    out: Path
    requested: int
    present_before: int
    written: int = 0
    steps: int = 0
    seconds: float = 0.0
    failures: list[tuple[EpisodeTask, str]] = field(default_factory=list)
    set_aside: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return not self.failures and self.present_before + self.written >= self.requested


def _read_manifest(path: Path) -> dict[int, dict]:
    entries: dict[int, dict] = {}
    if not path.exists():
        return entries
    for line in path.read_text().splitlines():
        try:
            entry = json.loads(line)
            entries[int(entry["index"])] = entry
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            continue  # a line cut short by a kill; the file check below restores it
    return entries


def reconcile(out: Path) -> tuple[dict[int, dict], list[str]]:
    """Bring ``manifest.jsonl`` in line with the episode files in ``out``.

    Removes temporary files of interrupted writers, adds complete files the manifest missed,
    drops entries whose file is gone, and renames damaged files to ``*.bad`` (kept, never
    deleted) so that they are collected again. Returns (entries by index, names set aside).
    """
    for tmp in out.glob(f"{TMP_PREFIX}*"):
        tmp.unlink(missing_ok=True)
    listed = _read_manifest(out / MANIFEST)
    entries: dict[int, dict] = {}
    set_aside = []
    for path in sorted(out.glob("ep_*.npz")):
        index = episode_index(path.name)
        if index is None:
            continue
        try:
            meta = read_meta(path)
        except EpisodeFileError:
            path.rename(path.with_name(path.name + ".bad"))
            set_aside.append(path.name)
            continue
        entries[index] = listed.get(index) or {
            "index": index, "file": path.name, "seed": meta.get("seed"), "policy": meta.get("policy"),
            "start": meta.get("start"), "start_tile": meta.get("start_tile"), "length": meta["length"],
            "score": meta.get("score")}
    if entries != listed:
        text = "".join(json.dumps(entries[i]) + "\n" for i in sorted(entries))
        write_atomic(out / MANIFEST, text.encode())
    return entries, set_aside


def _drain(queue: Any) -> list[tuple[int, int]]:
    items = []
    while not queue.empty():
        items.append(queue.get())
    return items


def collect(cfg: Config, out: Path, progress: bool = True, run_task: TaskFn | None = None) -> CollectReport:
    """Make ``out`` hold episodes ``0 .. collect.episodes - 1``, running only the missing ones.

    ``run_task(task, out_dir) -> manifest entry`` runs in the worker processes (default: play the
    episode and write its file); it must be a module-level function so it can be pickled.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    check_and_write_run_config(out, cfg, ("env", "brownian", "expert", "collect"),
                               resumable=("collect.episodes", "collect.workers"))
    present, set_aside = reconcile(out)
    tasks = [t for t in plan_episodes(cfg) if t.index not in present]
    report = CollectReport(out=out, requested=cfg.collect.episodes,
                           present_before=sum(i < cfg.collect.episodes for i in present),
                           set_aside=set_aside)
    if not tasks:
        return report
    run = _Run(cfg, out, run_task or run_episode_task, report, progress)
    try:
        run.all(tasks)
    finally:
        run.close()
    return report


def _describe(task: EpisodeTask) -> str:
    return f"episode {task.index} (seed {task.seed}, {task.policy}, start {task.start})"


class _Run:
    """One collection run: process pools, the manifest, the progress bar and the report.

    Worker deaths. When a worker process dies, the pool breaks and every episode then in flight
    is lost, the culprit and the innocent alike. Those episodes are run again one at a time, each
    alone on a pool of one worker: an episode that kills its worker while alone is the culprit,
    and after ``WORKER_RETRIES`` more tries it is reported as failed; the others simply complete.
    """

    def __init__(self, cfg: Config, out: Path, run_task: TaskFn, report: CollectReport, progress: bool):
        self.cfg, self.out, self.run_task, self.report = cfg, out, run_task, report
        self.manifest = JsonLinesWriter(out / MANIFEST)
        self.bar = tqdm(total=report.requested - report.present_before, unit="ep", desc="collect",
                        disable=not progress, dynamic_ncols=True)
        self.start = time.perf_counter()

    def close(self) -> None:
        self.report.seconds = time.perf_counter() - self.start
        self.bar.close()
        self.manifest.close()

    def all(self, tasks: list[EpisodeTask]) -> None:
        lost = self.pool(tasks, self.cfg.collect.workers)
        if lost:
            self.bar.write(f"a worker process died while running {', '.join(map(_describe, lost))}; "
                           f"running {'them' if len(lost) > 1 else 'it'} again one at a time")
        for task in lost:
            for attempt in range(1, WORKER_RETRIES + 2):
                if not self.pool([task], 1):
                    break
                message = f"worker process died while running {_describe(task)}, alone, {attempt} time(s)"
                if attempt > WORKER_RETRIES:
                    self.report.failures.append((task, message))
                    self.bar.write(f"{message}; giving up on it")

    def pool(self, tasks: list[EpisodeTask], workers: int) -> list[EpisodeTask]:
        """Run ``tasks``, on a fresh pool after each worker death; return the episodes that were
        in flight when a worker died (not run again here)."""
        lost: list[EpisodeTask] = []
        while tasks:
            in_flight, tasks = self._pool_once(tasks, workers)
            lost += in_flight
        return lost

    def _pool_once(self, tasks: list[EpisodeTask], workers: int) -> tuple[list[EpisodeTask], list[EpisodeTask]]:
        """One pool: returns (episodes lost in flight, episodes not started) if a worker died."""
        ctx = mp.get_context("spawn")
        started = ctx.SimpleQueue()
        pool = ProcessPoolExecutor(min(workers, len(tasks)), mp_context=ctx, initializer=_init_worker,
                                   initargs=(self.cfg, started, os.getpid()))
        futures: dict[Future, EpisodeTask] = {
            pool.submit(_announce_and_run, self.run_task, t, str(self.out)): t for t in tasks}
        done: set[int] = set()
        started_indices: set[int] = set()
        broken = False
        try:
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                started_indices.update(index for _, index in _drain(started))  # keep the pipe empty
                for future in finished:
                    task, error = futures[future], future.exception()
                    if isinstance(error, BrokenProcessPool):
                        broken = True
                        continue
                    done.add(task.index)
                    if error is None:
                        self._finished(future.result())
                    else:
                        message = f"{type(error).__name__}: {error}"
                        self.report.failures.append((task, message))
                        self.bar.write(f"{_describe(task)} failed: {message}")
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
        if not broken:
            return [], []
        started_indices.update(index for _, index in _drain(started))
        unfinished = [t for t in tasks if t.index not in done]
        in_flight = [t for t in unfinished if t.index in started_indices]
        if not in_flight:  # the workers died before running anything: starting them up fails
            for task in unfinished:
                self.report.failures.append((task, "worker processes died while starting up"))
            self.bar.write("worker processes died while starting up; no episode could run")
            return [], []
        return in_flight, [t for t in unfinished if t.index not in started_indices]

    def _finished(self, entry: dict[str, Any]) -> None:
        self.manifest.add(entry)
        self.report.written += 1
        self.report.steps += entry["length"]
        self.bar.update(1)
        self.bar.set_postfix(steps_per_s=f"{self.report.steps / (time.perf_counter() - self.start):.0f}")
