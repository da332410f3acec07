"""Rolling Horizon Evolutionary Algorithm (thesis 2.4.3, 4.5) and RMHC, its population-1 case."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from worldplan.config import PlannerConfig
from worldplan.planning.base import ForwardModel, PlanEvaluator, PlannerBase
from worldplan.planning.operators import CROSSOVERS, MUTATIONS, SELECTIONS, decode, encode, random_genomes, shift


class _Evolving(PlannerBase):
    """A population of genomes kept between decisions (shifted by one gene with the shift buffer).
    With ``prior_plans`` k > 0 the k least fit of each decision's first population (the last rows:
    a kept population is sorted fittest first) give way to the plan the model's policy prior
    drives from the state, and k - 1 copies of it with Gaussian noise on the genes."""

    population_size = 1

    def __init__(self, cfg: PlannerConfig, model: ForwardModel, rng: np.random.Generator):
        self.evaluate = PlanEvaluator(cfg, model, rng)
        self.mutate = MUTATIONS[cfg.mutation]
        super().__init__(cfg, model, rng)

    def reset(self) -> None:
        super().reset()
        self.genomes: np.ndarray | None = None

    def _initial(self, state: Any) -> np.ndarray:
        if self.cfg.shift_buffer and self.genomes is not None:
            genomes = shift(self.genomes, self.rng, self.cfg.gene_correlation)
        else:
            genomes = random_genomes(self.rng, self.population_size, self.cfg.horizon, self.evaluate.genes,
                                     self.cfg.gene_correlation)
        if self.cfg.prior_plans:
            genomes[-self.cfg.prior_plans:] = self._prior_genomes(state, self.cfg.prior_plans)
        return genomes

    @torch.no_grad()
    def _prior_genomes(self, state: Any, k: int) -> np.ndarray:
        """(k, H, G): the plan of the policy prior, each of its actions (as the genes decode it:
        capped, gas or brake) chosen at the state the model reaches and held for ``action_repeat``
        steps, then k - 1 noisy copies of it."""
        genes = []
        for t in range(self.cfg.horizon):
            genes.append(encode(self.model.policy(state).numpy(), self.cfg))  # (1, G): within the caps
            if t + 1 < self.cfg.horizon:  # the state after the last action is never needed
                action = torch.from_numpy(decode(genes[-1], self.cfg))  # what the plan will be scored with
                for _ in range(self.cfg.action_repeat):
                    state, _, _ = self.model.step(action, state)
        plan = np.concatenate(genes)[None]  # (1, H, G)
        if k == 1:
            return plan
        noisy = plan + self.rng.normal(0.0, self.cfg.prior_noise, (k - 1, *plan.shape[1:]))
        return np.concatenate([plan, np.clip(noisy, -1.0, 1.0)])

    def _finish(self, genomes: np.ndarray, fitness: np.ndarray) -> np.ndarray:
        self.genomes = self._record(genomes, fitness, None)
        self.last_evaluated = self.evaluate.scored_plans()
        return self.last_plan[0]


class RHEA(_Evolving):
    """Evolves ``population`` plans of ``horizon`` actions for ``generations`` generations per
    decision and plays the first action of the fittest. Elites keep their fitness; every
    generation's children are scored as one batch."""

    def __init__(self, cfg: PlannerConfig, model: ForwardModel, rng: np.random.Generator):
        self.cross = CROSSOVERS[cfg.crossover]
        self.select = SELECTIONS[cfg.selection]
        self.population_size = cfg.population
        super().__init__(cfg, model, rng)

    def _children(self, genomes: np.ndarray, fitness: np.ndarray, n: int) -> np.ndarray:
        op = self.cfg.genetic_operator
        if op in ("crossover", "both"):
            parents = self.select(fitness, 2 * n, self.rng)
            children = self.cross(genomes[parents[:n]], genomes[parents[n:]], self.rng)
        else:
            children = genomes[self.select(fitness, n, self.rng)]
        if op in ("mutation", "both"):
            children = self.mutate(children, self.rng, self.cfg.gene_correlation)
        return children

    def act(self, state: Any) -> np.ndarray:
        self.evaluate.clear()
        genomes = self._initial(state)
        fitness = self.evaluate(genomes, state)
        for _ in range(self.cfg.generations):
            elites = np.argsort(-fitness, kind="stable")[: min(self.cfg.elitism, len(genomes) - 1)]
            children = self._children(genomes, fitness, len(genomes) - len(elites))
            genomes = np.concatenate([genomes[elites], children])
            fitness = np.concatenate([fitness[elites], self.evaluate(children, state)])
        return self._finish(genomes, fitness)


class RMHC(_Evolving):
    """Random mutation hill climbing: one plan; each generation the child of a mutation replaces
    it when at least as fit."""

    def act(self, state: Any) -> np.ndarray:
        self.evaluate.clear()
        genome = self._initial(state)
        fitness = self.evaluate(genome, state)
        for _ in range(self.cfg.generations):
            child = self.mutate(genome, self.rng, self.cfg.gene_correlation)
            child_fitness = self.evaluate(child, state)
            if child_fitness[0] >= fitness[0]:
                genome, fitness = child, child_fitness
        return self._finish(genome, fitness)
