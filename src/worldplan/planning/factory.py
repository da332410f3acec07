"""Planners by name."""

from __future__ import annotations

import numpy as np

from worldplan.config import PlannerConfig
from worldplan.planning.base import ForwardModel, Planner
from worldplan.planning.baselines import CEM, MCTS, DoNothing, RandomAgent, RandomShooting
from worldplan.planning.rhea import RHEA, RMHC

PLANNER_CLASSES = {"rhea": RHEA, "rmhc": RMHC, "random_shooting": RandomShooting, "cem": CEM, "mcts": MCTS,
                   "random": RandomAgent, "nothing": DoNothing}


def make_planner(cfg: PlannerConfig, model: ForwardModel, rng: np.random.Generator | None = None) -> Planner:
    """The planner ``cfg.name``; its randomness comes from ``rng`` (default: seeded by ``cfg.seed``)."""
    rng = rng if rng is not None else np.random.default_rng(cfg.seed)
    if cfg.name == "rhea" and cfg.population == 1:  # a population of one is hill climbing
        return RMHC(cfg, model, rng)
    return PLANNER_CLASSES[cfg.name](cfg, model, rng)
