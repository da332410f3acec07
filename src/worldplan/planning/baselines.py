"""Baseline planners under the same interface: random shooting, CEM, MCTS, random, do-nothing."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from worldplan.config import PlannerConfig
from worldplan.planning.base import ForwardModel, PlanEvaluator, PlannerBase
from worldplan.planning.operators import decode, encode, random_genomes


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
    __slots__ = ("children", "visits", "value", "depth")

    def __init__(self, depth: int):
        self.depth = depth
        self.children: dict[int, _Node] = {}
        self.visits, self.value = 0, 0.0


class MCTS(PlannerBase):
    """UCT over a discretised action set: ``mcts_actions`` steering values times {gas, brake}.
    Each simulation is one plan of ``horizon`` actions from the root: the tree's path (UCB
    selection, then one untried action), then random actions of the set. It is scored by the
    shared plan evaluator, as every other planner's plans are (the same rewards, discounting,
    action repeat, terminal weighting and value; the tree's path is imagined once and reused),
    and its fitness is backed up along the path: the children of a node share its prefix, so
    comparing their mean fitness compares the returns from the node on (discounted and weighed by
    the chance of no terminal, so deep differences are smaller beside the fixed exploration term).
    The evaluator remembers every plan of the decision to reuse prefixes, which grows with the
    square of ``mcts_iterations``: cheap at tens to hundreds. Plays the most visited root action."""

    def __init__(self, cfg: PlannerConfig, model: ForwardModel, rng: np.random.Generator):
        self.evaluate = PlanEvaluator(cfg, model, rng)
        steer = np.linspace(-1, 1, cfg.mcts_actions)
        self.actions = np.array([[s, g, b] for s in steer for g, b in ((cfg.gas_cap, 0.0), (0.0, cfg.brake_cap))],
                                dtype=np.float32)
        self.genes = encode(self.actions, cfg)  # (A, G): decode gives the actions back
        super().__init__(cfg, model, rng)

    def _simulate(self, root: _Node, state: Any) -> None:
        """One simulation: select and expand a path, finish it with random actions, score the
        plan, back its fitness up the path."""
        node, path, chosen = root, [root], []
        while node.depth < self.cfg.horizon and len(node.children) == len(self.actions):
            log_n = math.log(node.visits + 1)
            action, node = max(node.children.items(), key=lambda kv: kv[1].value / kv[1].visits
                               + self.cfg.mcts_exploration * math.sqrt(log_n / kv[1].visits))
            path.append(node)
            chosen.append(action)
        if node.depth < self.cfg.horizon:
            untried = [a for a in range(len(self.actions)) if a not in node.children]
            action = untried[int(self.rng.integers(len(untried)))]
            node.children[action] = node = _Node(node.depth + 1)
            path.append(node)
            chosen.append(action)
        rollout = self.rng.integers(len(self.actions), size=self.cfg.horizon - len(chosen))
        fitness = float(self.evaluate(self.genes[np.concatenate([chosen, rollout]).astype(int)][None], state)[0])
        for n in path:
            n.visits += 1
            n.value += fitness

    def act(self, state: Any) -> np.ndarray:
        self.evaluate.clear()
        root = _Node(0)
        for _ in range(self.cfg.mcts_iterations):
            self._simulate(root, state)
        best_action, plan, node = None, [], root
        while node.children:
            action, node = max(node.children.items(), key=lambda kv: kv[1].visits)
            best_action = action if best_action is None else best_action
            plan.append(self.actions[action])
        self.last_plan = np.array(plan) if plan else None
        self.last_evaluated = self.evaluate.scored_plans()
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
