"""``worldplan test-planner``: a planner from the forward, left, right, U- and S-turn starts of the
model tests, for a fixed number of real steps each; the summed reward is the fast fitness NTBEA
tunes with (thesis 5.1, 5.2). Cases run in parallel processes; the expert's sum over the same
cases is reported as the reference a good driver reaches."""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np

from worldplan.config import Config
from worldplan.evaluation.scenarios import Start, expert_actions, find_starts, play_actions

CASES = ("straight", "left", "right", "u", "s")


def run_case(cfg: Config, vae: str, mdrnn: str, start: dict, steps: int) -> dict:
    """One case in a worker process: the agent from ``start`` for ``steps`` real steps."""
    import torch

    from worldplan.env import make_env
    from worldplan.evaluation.episode import run_episode
    from worldplan.planning.agent import load_agent

    torch.set_num_threads(1)
    env = make_env(cfg.env)
    result = run_episode(env, load_agent(vae, mdrnn, cfg.planner), start["seed"], steps, start=start["tile"])
    env.close()
    return {"case": start["kind"], "reward": result.reward, "tiles": result.tiles_visited,
            "ms_per_decision_p50": float(np.median(result.decision_ms))}


def expert_reference(cfg: Config, starts: dict[str, Start], steps: int) -> float:
    from worldplan.env import make_env

    env = make_env(cfg.env)
    total = sum(play_actions(env, starts[c], expert_actions(cfg, starts[c], steps))[0] for c in CASES)
    env.close()
    return total


def run_planner_tests(cfg: Config, vae: Path, mdrnn: Path, steps: int = 100, workers: int = 2,
                 pool: ProcessPoolExecutor | None = None) -> dict:
    """Run the five cases (on ``pool`` if given) and sum their rewards."""
    starts = find_starts(cfg.env)
    args = [(cfg, str(vae), str(mdrnn), asdict(starts[c]), steps) for c in CASES]
    own = pool is None
    if own:
        pool = ProcessPoolExecutor(min(workers, len(CASES)), mp_context=mp.get_context("spawn"))
    try:
        cases = list(pool.map(run_case, *zip(*args, strict=True)))
    finally:
        if own:
            pool.shutdown()
    return {"total": sum(c["reward"] for c in cases), "cases": cases, "steps": steps, "planner": cfg.planner.name}
