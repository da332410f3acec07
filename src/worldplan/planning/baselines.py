"""Baseline planners under the same interface: random shooting, CEM, MCTS, random, do-nothing."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from worldplan.config import PlannerConfig
from worldplan.planning.base import ForwardModel, PlanEvaluator, PlannerBase, check_model
from worldplan.planning.operators import decode, random_genomes


class RandomShooting(PlannerBase):
    """Score ``population * (generations + 1)`` random plans (RHEA's evaluation budget) in one
    batch; play the best one's first action."""

    def __init__(self, cfg: PlannerConfig, model: ForwardModel, rng: np.random.Generator):
        self.evaluate = PlanEvaluator(cfg, model, rng)
        super().__init__(cfg, model, rng)

    def act(self, state: Any) -> np.ndarray:
        self.evaluate.clear()
        n = self.cfg.population * (self.cfg.generations + 1)
        genomes = random_genomes(self.rng, n, self.cfg.horizon, self.evaluate.genes, self.cfg.gene_correlation)
        self._record(genomes, self.evaluate(genomes, state))
        return self.last_plan[0]


class CEM(PlannerBase):
    """Cross-entropy method (PlaNet style): ``generations`` rounds of sampling ``population``
    plans from a diagonal Gaussian over genomes, refitted to the best ``cem_elites``. The mean
    is shifted one step and kept as the next decision's start; the spread starts wide (1) again
    at each decision, since a spread carried over has collapsed onto the last plan and would
    freeze it (the planner then kept playing its first mean: the car stood still)."""

    def __init__(self, cfg: PlannerConfig, model: ForwardModel, rng: np.random.Generator):
        self.evaluate = PlanEvaluator(cfg, model, rng)
        super().__init__(cfg, model, rng)

    def reset(self) -> None:
        super().reset()
        self.mean = np.zeros((self.cfg.horizon, self.evaluate.genes))

    def act(self, state: Any) -> np.ndarray:
        self.evaluate.clear()
        elites = min(self.cfg.cem_elites, self.cfg.population)
        mean, std = self.mean, np.ones_like(self.mean)
        for _ in range(self.cfg.generations):
            genomes = np.clip(mean + std * self.rng.standard_normal((self.cfg.population, *mean.shape)), -1, 1)
            fitness = self.evaluate(genomes, state)
            best = genomes[np.argsort(-fitness, kind="stable")[:elites]]
            mean, std = best.mean(0), best.std(0) + 1e-3
        self.mean = np.concatenate([mean[1:], np.zeros((1, mean.shape[1]))])
        self._record(genomes, fitness, self.evaluate.scored_plans())
        self.last_plan = decode(mean[None], self.cfg)[0]  # CEM plays its mean, not its best sample
        return self.last_plan[0]


class _Node:
    __slots__ = ("state", "reward", "children", "visits", "value", "depth")

    def __init__(self, state: Any, reward: float, depth: int):
        self.state, self.reward, self.depth = state, reward, depth
        self.children: dict[int, _Node] = {}
        self.visits, self.value = 0, 0.0


class MCTS(PlannerBase):
    """UCT over a discretised action set: ``mcts_actions`` steering values times {gas, brake}.
    Nodes keep their model state, so each simulation steps the model once to expand and then
    rolls out randomly to the horizon. Plays the most visited root action."""

    def __init__(self, cfg: PlannerConfig, model: ForwardModel, rng: np.random.Generator):
        check_model(cfg, model)
        steer = np.linspace(-1, 1, cfg.mcts_actions)
        self.actions = np.array([[s, g, b] for s in steer for g, b in ((cfg.gas_cap, 0.0), (0.0, cfg.brake_cap))],
                                dtype=np.float32)
        super().__init__(cfg, model, rng)

    @torch.no_grad()
    def _step(self, state: Any, action: int) -> tuple[Any, float]:
        next_state, reward, _ = self.model.step(torch.from_numpy(self.actions[action][None]), state)
        return next_state, float(reward[0])

    @torch.no_grad()
    def _rollout(self, node: _Node) -> float:
        """Random actions from ``node`` to the horizon: their summed reward, plus with
        ``value_weight`` w > 0 the leaf's value w gamma^H V(s_H)."""
        state, total = node.state, 0.0
        for _ in range(self.cfg.horizon - node.depth):
            state, reward = self._step(state, int(self.rng.integers(len(self.actions))))
            total += reward
        if self.cfg.value_weight > 0:
            total += self.cfg.value_weight * self.cfg.gamma ** self.cfg.horizon * float(self.model.value(state)[0])
        return total

    def act(self, state: Any) -> np.ndarray:
        root = _Node(state, 0.0, 0)
        for _ in range(self.cfg.mcts_iterations):
            node, path = root, [root]
            while node.depth < self.cfg.horizon and len(node.children) == len(self.actions):
                log_n = math.log(node.visits + 1)
                node = max(node.children.values(), key=lambda c: c.value / c.visits
                           + self.cfg.mcts_exploration * math.sqrt(log_n / c.visits))
                path.append(node)
            if node.depth < self.cfg.horizon:
                untried = [a for a in range(len(self.actions)) if a not in node.children]
                action = untried[int(self.rng.integers(len(untried)))]
                child_state, reward = self._step(node.state, action)
                node.children[action] = node = _Node(child_state, reward, node.depth + 1)
                path.append(node)
            ret = self._rollout(node)
            for n in reversed(path):  # value = return from n's parent onwards, through n
                ret += n.reward
                n.visits += 1
                n.value += ret
        best_action, plan, node = None, [], root
        while node.children:
            action, node = max(node.children.items(), key=lambda kv: kv[1].visits)
            best_action = action if best_action is None else best_action
            plan.append(self.actions[action])
        self.last_plan = np.array(plan) if plan else None
        return self.actions[best_action].copy()


class RandomAgent(PlannerBase):
    """A uniformly random action each step (within the gas cap and gas/brake rule)."""

    def act(self, state: Any) -> np.ndarray:
        genes = 2 if self.cfg.exclusive_gas_brake else 3
        return decode(random_genomes(self.rng, 1, 1, genes), self.cfg)[0, 0]


class DoNothing(PlannerBase):
    """Always (0, 0, 0): the floor every planner must beat."""

    def act(self, state: Any) -> np.ndarray:
        return np.zeros(3, dtype=np.float32)
