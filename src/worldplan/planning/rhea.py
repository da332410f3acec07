"""Rolling Horizon Evolutionary Algorithm (thesis 2.4.3, 4.5) and RMHC, its population-1 case."""

from __future__ import annotations

from typing import Any

import numpy as np

from worldplan.config import PlannerConfig
from worldplan.planning.base import ForwardModel, PlanEvaluator, PlannerBase
from worldplan.planning.operators import CROSSOVERS, MUTATIONS, SELECTIONS, random_genomes, shift


class _Evolving(PlannerBase):
    """A population of genomes kept between decisions (shifted by one gene with the shift buffer)."""

    population_size = 1

    def __init__(self, cfg: PlannerConfig, model: ForwardModel, rng: np.random.Generator):
        self.evaluate = PlanEvaluator(cfg, model, rng)
        self.mutate = MUTATIONS[cfg.mutation]
        super().__init__(cfg, model, rng)

    def reset(self) -> None:
        super().reset()
        self.genomes: np.ndarray | None = None

    def _initial(self) -> np.ndarray:
        if self.cfg.shift_buffer and self.genomes is not None:
            return shift(self.genomes, self.rng, self.cfg.gene_correlation)
        return random_genomes(self.rng, self.population_size, self.cfg.horizon, self.evaluate.genes,
                              self.cfg.gene_correlation)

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
        genomes = self._initial()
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
        genome = self._initial()
        fitness = self.evaluate(genome, state)
        for _ in range(self.cfg.generations):
            child = self.mutate(genome, self.rng, self.cfg.gene_correlation)
            child_fitness = self.evaluate(child, state)
            if child_fitness[0] >= fitness[0]:
                genome, fitness = child, child_fitness
        return self._finish(genome, fitness)
