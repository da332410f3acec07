"""Parallel, resumable data collection: nothing lost, nothing duplicated.

Episode ``i`` of a dataset is fully determined by the config and ``i`` (track seed
``collect.seed + i``, its policy and start mode drawn from ``(seed, i)``), so a run can stop at
any moment and the same command continues where it stopped: finished episodes are kept, missing
ones are made, and the result is byte-identical to an uninterrupted run.

Workers (local processes or Ray actors, :mod:`worldplan.executors`) send each finished episode
back as its file's bytes; the parent writes it atomically (see :mod:`worldplan.data.episode`)
and then appends its line to ``manifest.jsonl``, so memory does not grow with the number of
episodes and remote workers need no shared disk. On start the parent reconciles the manifest
with the files on disk, removes temporary files of killed writers and sets aside damaged files.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from worldplan.config import Config
from worldplan.data.episode import (
    EpisodeFileError,
    check_episode_file,
    episode_bytes,
    episode_file,
    episode_index,
    validate,
)
from worldplan.data.rollout import rollout
from worldplan.executors import Task, check_local_workers, worker_pool
from worldplan.files import TMP_PREFIX, JsonLinesWriter, read_json_lines, set_aside_torn_tail, write_atomic
from worldplan.runs import check_and_write_run_config
from worldplan.tracks import refuse_test_range

MANIFEST = "manifest.jsonl"


@dataclass(frozen=True)
class EpisodeTask:
    """What episode ``index`` of a dataset is: its track seed, policy and start mode."""

    index: int
    seed: int
    policy: str
    start: str


TaskFn = Callable[[EpisodeTask], tuple[dict[str, Any], bytes]]  # task -> (manifest entry, file bytes)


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
    labeller: Any  # the probe's labels of every frame, recorded for measuring only
    policies: dict[str, Any] = field(default_factory=dict)


_worker: _Worker | None = None  # one per worker, built by _init_worker


def _init_worker(cfg: Config) -> None:
    global _worker
    from worldplan.env import make_env
    from worldplan.env.privileged import DriveLabels, PrivilegedView

    env = make_env(cfg.env)
    _worker = _Worker(cfg=cfg, env=env, labeller=DriveLabels(PrivilegedView(env)))


def run_episode_task(task: EpisodeTask) -> tuple[dict[str, Any], bytes]:
    """Worker side: play episode ``task``; return its manifest entry and its file's bytes (the
    parent writes the file, so a worker on another machine needs no shared disk)."""
    from worldplan.policies import make_policy

    assert _worker is not None, "worker not initialised"
    if task.policy not in _worker.policies:
        _worker.policies[task.policy] = make_policy(task.policy, _worker.cfg, _worker.env)
    rng = np.random.default_rng([_worker.cfg.collect.seed, task.index, 1])
    episode = rollout(_worker.env, _worker.policies[task.policy], task.seed, task.start,
                      _worker.cfg.collect.max_steps, rng, _worker.labeller)
    episode.meta["index"] = task.index
    name = episode_file(task.index)
    validate(episode, Path(name))
    m = episode.meta
    entry = {"index": task.index, "file": name, "seed": task.seed, "policy": task.policy,
             "start": task.start, "start_tile": m["start_tile"], "length": len(episode), "score": m["score"]}
    return entry, episode_bytes(episode)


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


def _read_manifest(path: Path) -> tuple[dict[int, dict], int]:
    """(the manifest's entries by episode index, its number of lines read): lines cut short by a
    kill, garbage or an index listed twice make the two differ, and the manifest is rewritten."""
    entries: dict[int, dict] = {}
    lines = read_json_lines(path)
    for entry in lines:
        try:
            entries[int(entry["index"])] = entry
        except (KeyError, TypeError, ValueError):
            continue  # garbage; the file check below restores what it should say
    return entries, len(lines)


def reconcile(out: Path) -> tuple[dict[int, dict], list[str]]:
    """Bring ``manifest.jsonl`` in line with the episode files in ``out``.

    Removes temporary files of interrupted writers, adds complete files the manifest missed,
    drops entries whose file is gone, and renames damaged files to ``*.bad`` (kept, never
    deleted) so that they are collected again. Returns (entries by index, names set aside).
    """
    for tmp in out.glob(f"{TMP_PREFIX}*"):
        tmp.unlink(missing_ok=True)
    set_aside_torn_tail(out / MANIFEST)  # a line a kill cut short is kept in manifest.jsonl.torn
    listed, lines = _read_manifest(out / MANIFEST)
    entries: dict[int, dict] = {}
    set_aside = []
    for path in sorted(out.glob("ep_*.npz")):
        index = episode_index(path.name)
        if index is None:
            continue
        try:
            meta = check_episode_file(path)  # contents too: finite actions and rewards, meta against arrays
        except EpisodeFileError:
            path.rename(path.with_name(path.name + ".bad"))
            set_aside.append(path.name)
            continue
        entries[index] = listed.get(index) or {
            "index": index, "file": path.name, "seed": meta.get("seed"), "policy": meta.get("policy"),
            "start": meta.get("start"), "start_tile": meta.get("start_tile"), "length": meta["length"],
            "score": meta.get("score")}
    if entries != listed or lines != len(listed):
        text = "".join(json.dumps(entries[i]) + "\n" for i in sorted(entries))
        write_atomic(out / MANIFEST, text.encode())
    return entries, set_aside


def collect(cfg: Config, out: Path, progress: bool = True, run_task: TaskFn | None = None) -> CollectReport:
    """Make ``out`` hold episodes ``0 .. collect.episodes - 1``, running only the missing ones.

    ``run_task(task) -> (manifest entry, file bytes)`` runs in the workers (default: play the
    episode); it must be a module-level function so it can be pickled. Workers run on
    ``cfg.executor`` (local processes or Ray); a task that fails or kills its worker is retried
    ``executor.retries`` times, then reported in ``CollectReport.failures`` with its seed.
    """
    out = Path(out)
    refuse_test_range(cfg.collect.seed, cfg.collect.episodes, "collecting data")
    check_local_workers(cfg.executor, min(cfg.collect.workers, cfg.collect.episodes), "collect.workers")
    out.mkdir(parents=True, exist_ok=True)
    check_and_write_run_config(out, cfg, ("env", "brownian", "expert", "collect"),
                               resumable=("collect.workers", "env.renderer"), growable=("collect.episodes",))
    present, set_aside = reconcile(out)
    tasks = [t for t in plan_episodes(cfg) if t.index not in present]
    report = CollectReport(out=out, requested=cfg.collect.episodes,
                           present_before=sum(i < cfg.collect.episodes for i in present),
                           set_aside=set_aside)
    if not tasks:
        return report
    run_task = run_task or run_episode_task
    bar = tqdm(total=report.requested - report.present_before, unit="ep", desc="collect", disable=not progress,
               dynamic_ncols=True)
    start = time.perf_counter()
    jobs = [Task((t,), _describe(t)) for t in tasks]
    try:
        with JsonLinesWriter(out / MANIFEST) as manifest, \
                worker_pool(cfg.executor, min(cfg.collect.workers, len(jobs)), _init_worker, (cfg,),
                            log=bar.write, key="collect.workers") as pool:
            for outcome in pool.map(run_task, jobs):
                if not outcome.ok:
                    report.failures.append((outcome.task.args[0], outcome.error))
                    continue
                entry, data = outcome.result
                write_atomic(out / entry["file"], data)
                manifest.add(entry)
                report.written += 1
                report.steps += entry["length"]
                bar.update(1)
                bar.set_postfix(steps_per_s=f"{report.steps / (time.perf_counter() - start):.0f}")
    finally:
        report.seconds = time.perf_counter() - start
        bar.close()
    return report


def _describe(task: EpisodeTask) -> str:
    return f"episode {task.index} (seed {task.seed}, {task.policy}, start {task.start})"
