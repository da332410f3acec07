"""``worldplan test-planner``: a planner from the forward, left, right, U- and S-turn starts of the
model tests, for a fixed number of real steps each; the summed reward is the fast fitness NTBEA
tunes with (thesis 5.1, 5.2). The expert's sum over the same
cases is reported as the reference a good driver reaches. Cases run on ``cfg.executor`` (local
processes or Ray), on workers that load the models once."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from worldplan.config import Config, PlannerConfig
from worldplan.evaluation.scenarios import Start, expert_actions, find_starts, play_actions
from worldplan.evaluation.workers import model_payload, setup_agent_worker, worker_agent, worker_env
from worldplan.executors import LocalPool, RayPool, Task, worker_pool
from worldplan.models.world_model import ModelFiles

CASES = ("straight", "left", "right", "u", "s")


def run_case(cfg: PlannerConfig, start: dict, steps: int) -> dict:
    """One case on a worker: a fresh agent from ``start`` for ``steps`` real steps."""
    from worldplan.evaluation.episode import run_episode

    result = run_episode(worker_env(), worker_agent(cfg), start["seed"], steps, start=start["tile"])
    return {"case": start["kind"], "reward": result.reward, "tiles": result.tiles_visited,
            "ms_per_decision_p50": float(np.median(result.decision_ms))}


def expert_reference(cfg: Config, starts: dict[str, Start], steps: int) -> float:
    from worldplan.env import make_env

    env = make_env(cfg.env)
    total = sum(play_actions(env, starts[c], expert_actions(cfg, starts[c], steps))[0] for c in CASES)
    env.close()
    return total


def run_planner_tests(cfg: Config, model: ModelFiles, steps: int = 100, workers: int = 2,
                      pool: LocalPool | RayPool | None = None) -> dict:
    """Run the five cases (on ``pool``, workers set up by :func:`planner_test_workers`, if given)
    and sum their rewards. ``failures`` lists the cases that failed after their retries; the
    total is then over the others only."""
    if pool is None:
        with planner_test_workers(cfg, model, workers) as own:
            return run_planner_tests(cfg, model, steps, workers, own)
    starts = find_starts(cfg.env)
    jobs = [Task((cfg.planner, asdict(starts[c]), steps), f"planner case {c}") for c in CASES]
    outcomes = sorted(pool.map(run_case, jobs), key=lambda o: o.index)
    cases = [o.result for o in outcomes if o.ok]
    return {"total": sum(c["reward"] for c in cases), "cases": cases, "steps": steps, "planner": cfg.planner.name,
            "failures": [o.error for o in outcomes if not o.ok]}


def planner_test_workers(cfg: Config, model: ModelFiles, workers: int = 2):
    """Workers with the game and the model, for one or many runs of the cases (tuning)."""
    return worker_pool(cfg.executor, min(workers, len(CASES)), setup_agent_worker,
                       (cfg.env, model_payload(model, cfg.planner)), key="--workers")
