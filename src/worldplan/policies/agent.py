"""A planning agent as a collection policy: what the iterative trainer collects with."""

from __future__ import annotations

import numpy as np
import torch

from worldplan.config import PlannerConfig
from worldplan.models.world_model import ModelFiles
from worldplan.planning.agent import Agent, frames_per_decision, planning_model
from worldplan.planning.factory import make_planner


class AgentPolicy:
    """A planning agent as a collection policy (the iterative trainer's data), with Gaussian
    exploration noise on its actions and, with ``excursions`` > 0, excursions: at each step
    outside one, with that chance, a random action (steer uniform in [-1, 1], gas in [0, 1], no
    brake) is held for ``excursion_steps`` steps in place of the planner's, the agent's model synced
    with it. They take the car off the line the planner keeps, at its speed: onto the grass, into
    spins, which the agent's own driving seldom shows its next model. ``episode_meta()`` names the
    steps they played. (The Gaussian noise is played but not synced: the model follows the
    planned action there, as every earlier round's episodes were collected.) Each episode gets a
    fresh planner seeded from the episode's generator, so collected episodes are reproducible."""

    name = "agent"

    def __init__(self, model: ModelFiles, cfg: PlannerConfig, noise: float, excursions: float = 0.0,
                 excursion_steps: int = 15):
        torch.set_num_threads(1)  # collection runs one agent per worker process
        self.cfg, self.noise, self.excursions, self.excursion_steps = cfg, noise, excursions, excursion_steps
        world = model.load()
        self.model = planning_model(world.mdrnn, cfg)
        self.agent = Agent(world, self.model, make_planner(cfg, self.model, np.random.default_rng(0)),
                           hold=frames_per_decision(cfg))
        self._rng = np.random.default_rng(0)
        self._begin_episode()

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self.agent.planner = make_planner(self.cfg, self.model, np.random.default_rng(rng.integers(2**63)))
        self.model.generator = torch.Generator().manual_seed(int(rng.integers(2**63)))
        self.agent.reset()
        self._begin_episode()

    def _begin_episode(self) -> None:
        self._step, self._left, self._excursion = 0, 0, None
        self._played: list[list[int]] = []  # [first step, steps] of each excursion

    def act(self, frame: np.ndarray) -> np.ndarray:
        self._step += 1
        if self._left == 0 and self.excursions > 0 and self._rng.random() < self.excursions:
            self._excursion = np.array([self._rng.uniform(-1.0, 1.0), self._rng.uniform(0.0, 1.0), 0.0], np.float32)
            self._left = self.excursion_steps
            self._played.append([self._step - 1, 0])
        if self._left > 0:
            self._left -= 1
            self._played[-1][1] += 1
            return self.agent.act(frame, play=self._excursion)
        action = self.agent.act(frame) + self.noise * self._rng.standard_normal(3)
        return np.clip(action, [-1.0, 0.0, 0.0], [1.0, 1.0, 1.0]).astype(np.float32)

    def episode_meta(self) -> dict:
        """What the episode's record says of this policy: the excursions, where there may be any."""
        return {"excursions": [list(e) for e in self._played]} if self.excursions > 0 else {}
