"""A planning agent as a collection policy: what the iterative trainer collects with."""

from __future__ import annotations

import numpy as np
import torch

from worldplan.config import PlannerConfig
from worldplan.planning.agent import Agent, frames_per_decision
from worldplan.planning.factory import make_planner
from worldplan.planning.simulated_env import SimulatedEnv


class AgentPolicy:
    """A planning agent as a collection policy (the iterative trainer's data), with Gaussian
    exploration noise on its actions. Each episode gets a fresh planner seeded from the episode's
    generator, so collected episodes are reproducible."""

    name = "agent"

    def __init__(self, vae_path: str, mdrnn_path: str, cfg: PlannerConfig, noise: float):
        from worldplan.models.checkpoint import load_world_model

        torch.set_num_threads(1)  # collection runs one agent per worker process
        self.cfg, self.noise = cfg, noise
        vae, mdrnn = load_world_model(vae_path, mdrnn_path)
        self.model = SimulatedEnv(mdrnn, cfg.temperature, cfg.precision)
        self.agent = Agent(vae, mdrnn, self.model, make_planner(cfg, self.model, np.random.default_rng(0)),
                           hold=frames_per_decision(cfg))
        self._rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self.agent.planner = make_planner(self.cfg, self.model, np.random.default_rng(rng.integers(2**63)))
        self.model.generator = torch.Generator().manual_seed(int(rng.integers(2**63)))
        self.agent.reset()

    def act(self, frame: np.ndarray) -> np.ndarray:
        action = self.agent.act(frame) + self.noise * self._rng.standard_normal(3)
        return np.clip(action, [-1.0, 0.0, 0.0], [1.0, 1.0, 1.0]).astype(np.float32)
