"""``worldplan benchmark``: many real tracks driven by an agent, in parallel, resumable.

Each finished trial is one JSON line in ``DIR/trials.jsonl`` (seed, score, steps, tiles, ms per
decision p50/p95, the full config, the git revision), appended by the parent alone, so a killed
run loses only the trials in flight and a rerun skips the finished ones. Workers load the models
once each and plan with one thread each.
"""

from __future__ import annotations

import multiprocessing as mp
import subprocess
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from tqdm import tqdm

from worldplan.config import Config, check_and_write_run_config
from worldplan.evaluation.episode import SIMPLE_TRACK_SEED
from worldplan.files import JsonLinesWriter, read_json_lines

TRIALS = "trials.jsonl"
_worker: dict[str, Any] = {}


def git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def trial_seeds(tracks: str, trials: int, first_seed: int) -> list[int]:
    """Track seed of each trial: the simple track every time, or random tracks first_seed + i."""
    return [SIMPLE_TRACK_SEED] * trials if tracks == "simple" else [first_seed + i for i in range(trials)]


def _init(cfg: Config, vae: str, mdrnn: str) -> None:
    """Once per worker process: the game, and the models loaded from disk."""
    import torch

    from worldplan.env import make_env
    from worldplan.models.checkpoint import load_world_model
    from worldplan.planning.simulated_env import SimulatedEnv

    torch.set_num_threads(1)
    vae_model, mdrnn_model = load_world_model(vae, mdrnn)
    model = SimulatedEnv(mdrnn_model, cfg.planner.temperature, cfg.planner.precision)
    _worker.update(cfg=cfg, env=make_env(cfg.env), vae=vae_model, mdrnn=mdrnn_model, model=model)


def _trial(index: int, seed: int) -> dict:
    """One trial: a fresh agent (planner seeded by planner.seed + trial index) on track ``seed``."""
    from dataclasses import replace

    from worldplan.evaluation.episode import run_episode
    from worldplan.planning.agent import seeded_agent

    cfg = _worker["cfg"]
    agent = seeded_agent(_worker["vae"], _worker["mdrnn"], _worker["model"],
                         replace(cfg.planner, seed=cfg.planner.seed + index))
    return {"trial": index} | run_episode(_worker["env"], agent, seed).summary()


def read_trials(path: Path) -> list[dict]:
    return read_json_lines(path)


def benchmark(cfg: Config, vae: Path, mdrnn: Path, out: Path, trials: int, tracks: str, workers: int,
              first_seed: int = 0, progress: bool = True) -> list[dict]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    check_and_write_run_config(out, cfg, ("env", "planner"))
    done = {t["trial"] for t in read_trials(out / TRIALS)}
    todo = [(i, s) for i, s in enumerate(trial_seeds(tracks, trials, first_seed)) if i not in done]
    extra = {"tracks": tracks, "planner": cfg.planner.name, "vae": str(vae), "mdrnn": str(mdrnn),
             "git": git_revision(), "config": cfg.to_dict()}
    if todo:
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(min(workers, len(todo)), mp_context=ctx, initializer=_init,
                                 initargs=(cfg, str(vae), str(mdrnn))) as pool, \
                JsonLinesWriter(out / TRIALS) as log:
            futures = [pool.submit(_trial, i, s) for i, s in todo]
            for future in tqdm(as_completed(futures), total=len(futures), unit="trial", disable=not progress):
                log.add(future.result() | extra)
    results = sorted(read_trials(out / TRIALS), key=lambda t: t["trial"])[:trials]
    plot(results, out / "scores.png")
    return results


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
