"""What planners need from a forward model, and what they offer to an agent."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import torch

from worldplan.config import PlannerConfig
from worldplan.planning.operators import decode


class State(Protocol):
    """B model states; the planner only copies and indexes them."""

    def __len__(self) -> int: ...

    def repeat(self, batch: int) -> State: ...

    def rows(self, index: torch.Tensor) -> State: ...


class ForwardModel(Protocol):
    """A batched, stateless model: ``SimulatedEnv``, or a toy model in the tests."""

    def step(self, actions: torch.Tensor, state: Any) -> tuple[Any, torch.Tensor, torch.Tensor]:
        """actions (B, 3), B states -> next states, reward (B,), terminal logit (B,)."""
        ...


class Planner(Protocol):
    """``act(state)`` returns the action (3,) to play now; ``last_*`` describe the last decision."""

    last_plan: np.ndarray | None  # (H, 3) the plan whose first action was played
    last_plans: np.ndarray | None  # (P, H, 3) every plan of the final population / sample
    last_fitness: np.ndarray | None  # (P,)
    last_evaluated: np.ndarray | None  # (N, H, 3) every plan scored for the last decision

    def reset(self) -> None: ...

    def act(self, state: Any) -> np.ndarray: ...


class PlanEvaluator:
    """Scores genomes by the reward the model predicts, all of them as one batch per step."""

    def __init__(self, cfg: PlannerConfig, model: ForwardModel, rng: np.random.Generator):
        self.cfg, self.model, self.rng = cfg, model, rng
        self.genes = 2 if cfg.exclusive_gas_brake else 3
        self.latent_steps = 0  # trajectories x model steps taken, for the speed figures
        self.scored: list[np.ndarray] = []  # genomes scored since the last clear(), for plots

    def clear(self) -> None:
        self.scored = []

    def scored_plans(self) -> np.ndarray:
        """(N, H, 3) actions of every plan scored since the last clear()."""
        return decode(np.concatenate(self.scored), self.cfg)

    def actions(self, genomes: np.ndarray) -> np.ndarray:
        """(B, H, G) -> (B, H * action_repeat, 3) actions as played in the model."""
        actions = decode(genomes, self.cfg)
        return np.repeat(actions, self.cfg.action_repeat, axis=-2)

    @torch.no_grad()
    def __call__(self, genomes: np.ndarray, state: Any) -> np.ndarray:
        """(B, H, G) genomes from one state -> fitness (B,)."""
        self.scored.append(genomes)
        actions = torch.from_numpy(self.actions(genomes))
        batch, length = actions.shape[:2]
        s = state.repeat(batch)
        rewards = []
        for t in range(length):
            s, reward, _ = self.model.step(actions[:, t], s)
            rewards.append(reward)
        self.latent_steps += batch * length
        fitness = torch.stack(rewards, 1) @ self._discounts(length)
        if self.cfg.mc_rollouts:
            fitness += self._discounts(length + 1)[-1] * self._monte_carlo(s)
        return fitness.double().numpy()

    def _discounts(self, length: int) -> torch.Tensor:
        """(length,) weights of the steps' rewards: ones, or gamma^t for discounted fitness."""
        gamma = self.cfg.gamma if self.cfg.fitness == "discounted" else 1.0
        return gamma ** torch.arange(length, dtype=torch.float32)

    def _monte_carlo(self, final: Any) -> torch.Tensor:
        """Mean return of ``mc_rollouts`` random continuations of ``mc_length`` steps per plan."""
        batch, m = len(final), self.cfg.mc_rollouts
        s = final.rows(torch.arange(batch).repeat_interleave(m))
        genomes = self.rng.uniform(-1, 1, (batch * m, self.cfg.mc_length, self.genes))
        actions = torch.from_numpy(self.actions(genomes))
        rewards = []
        for t in range(actions.shape[1]):
            s, reward, _ = self.model.step(actions[:, t], s)
            rewards.append(reward)
        self.latent_steps += batch * m * actions.shape[1]
        return (torch.stack(rewards, 1) @ self._discounts(actions.shape[1])).view(batch, m).mean(1)
