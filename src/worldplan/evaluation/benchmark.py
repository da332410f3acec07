"""``worldplan benchmark``: many real tracks driven by an agent, in parallel, resumable.

Each finished trial is one JSON line in ``DIR/trials.jsonl`` (seed, score, steps, tiles, ms per
decision p50/p95, the full config, the git revision), appended by the parent alone, so a killed
run loses only the trials in flight and a rerun skips the finished ones. Trials run on
``cfg.executor`` (local processes or a Ray cluster); the models travel to each worker once, and
each plans with ``executor.threads`` threads. A trial that fails after its retries is reported
and left out; the rerun tries it again.
"""

from __future__ import annotations

import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from tqdm import tqdm

from worldplan.config import Config, PlannerConfig, check_and_write_run_config
from worldplan.evaluation.episode import SIMPLE_TRACK_SEED
from worldplan.evaluation.workers import model_payload, setup_agent_worker, worker_agent, worker_env
from worldplan.executors import Task, worker_pool
from worldplan.files import JsonLinesWriter, read_json_lines

TRIALS = "trials.jsonl"


def git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def trial_seeds(tracks: str, trials: int, first_seed: int) -> list[int]:
    """Track seed of each trial: the simple track every time, or random tracks first_seed + i."""
    return [SIMPLE_TRACK_SEED] * trials if tracks == "simple" else [first_seed + i for i in range(trials)]


def _trial(cfg: PlannerConfig, index: int, seed: int) -> dict:
    """One trial on a worker: a fresh agent (planner seeded by planner.seed + trial index) on track
    ``seed``."""
    from worldplan.evaluation.episode import run_episode

    agent = worker_agent(replace(cfg, seed=cfg.seed + index))
    return {"trial": index} | run_episode(worker_env(), agent, seed).summary()


def read_trials(path: Path) -> list[dict]:
    return read_json_lines(path)


def benchmark(cfg: Config, vae: Path, mdrnn: Path, out: Path, trials: int, tracks: str, workers: int,
              first_seed: int = 0, progress: bool = True) -> tuple[list[dict], list[str]]:
    """Run the missing trials; returns (finished trials sorted by index, failure messages of the
    trials that failed after their retries: a rerun tries them again)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    check_and_write_run_config(out, cfg, ("env", "planner"))
    done = {t["trial"] for t in read_trials(out / TRIALS)}
    todo = [(i, s) for i, s in enumerate(trial_seeds(tracks, trials, first_seed)) if i not in done]
    failures: list[str] = []
    extra = {"tracks": tracks, "planner": cfg.planner.name, "vae": str(vae), "mdrnn": str(mdrnn),
             "git": git_revision(), "config": cfg.to_dict()}
    if todo:
        jobs = [Task((cfg.planner, i, s), f"trial {i} (track seed {s})") for i, s in todo]
        bar = tqdm(total=len(jobs), unit="trial", disable=not progress)
        with JsonLinesWriter(out / TRIALS) as log, \
                worker_pool(cfg.executor, min(workers, len(jobs)), setup_agent_worker,
                            (cfg.env, *model_payload(vae, mdrnn)), log=bar.write) as pool:
            for outcome in pool.map(_trial, jobs):
                bar.update(1)
                if outcome.ok:
                    log.add(outcome.result | extra)
                else:
                    failures.append(outcome.error)
        bar.close()
    results = sorted(read_trials(out / TRIALS), key=lambda t: t["trial"])[:trials]
    if results:
        plot(results, out / "scores.png")
    return results, failures


def describe(results: list[dict]) -> str:
    scores = np.array([r["score"] for r in results])
    ms = np.array([r["ms_per_decision_p50"] for r in results])
    first = results[0]
    return (f"{first.get('planner')} on {len(scores)} {first.get('tracks')} tracks: mean {scores.mean():.1f} +- "
            f"{scores.std():.1f} (min {scores.min():.1f}, max {scores.max():.1f}); median ms per decision "
            f"{np.median(ms):.1f}; git {first.get('git')}")


def plot(results: list[dict], path: Path) -> Path:
    scores = [r["score"] for r in results]
    fig = Figure(figsize=(8, 3.2))
    hist, box = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    hist.hist(scores, bins=min(20, max(5, len(scores) // 3)), color="tab:blue")
    hist.set_xlabel("score")
    hist.set_ylabel("trials")
    box.boxplot(scores, orientation="horizontal")
    box.set_xlabel("score")
    box.set_yticks([])
    fig.suptitle(describe(results).split(";")[0], fontsize=9)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    return path
