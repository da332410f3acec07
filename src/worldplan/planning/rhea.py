"""Rolling Horizon Evolutionary Algorithm (thesis 2.4.3, 4.5) and RMHC, its population-1 case."""

from __future__ import annotations

from typing import Any

import numpy as np

from worldplan.config import PlannerConfig
from worldplan.planning.base import ForwardModel, PlanEvaluator
from worldplan.planning.operators import CROSSOVERS, MUTATIONS, SELECTIONS, decode, random_genomes, shift


class RHEA:
    """Evolves ``population`` plans of ``horizon`` actions for ``generations`` generations per
    decision and plays the first action of the fittest. Elites keep their fitness; every
    generation's children are scored as one batch. ``population == 1`` is RMHC: the child of a
    mutation replaces the parent when it is at least as fit."""

    def __init__(self, cfg: PlannerConfig, model: ForwardModel, rng: np.random.Generator):
        self.cfg, self.rng = cfg, rng
        self.evaluate = PlanEvaluator(cfg, model, rng)
        self.mutate = MUTATIONS[cfg.mutation]
        self.cross = CROSSOVERS[cfg.crossover]
        self.select = SELECTIONS[cfg.selection]
        self.population_size = 1 if cfg.name == "rmhc" else cfg.population
        self.reset()

    def reset(self) -> None:
        self.genomes: np.ndarray | None = None
        self.last_plan = self.last_plans = self.last_fitness = self.last_evaluated = None

    def _initial(self) -> np.ndarray:
        if self.cfg.shift_buffer and self.genomes is not None:
            return shift(self.genomes, self.rng)
        return random_genomes(self.rng, self.population_size, self.cfg.horizon, self.evaluate.genes)

    def _children(self, genomes: np.ndarray, fitness: np.ndarray, n: int) -> np.ndarray:
        op = self.cfg.genetic_operator
        if op in ("crossover", "both"):
            parents = self.select(fitness, 2 * n, self.rng)
            children = self.cross(genomes[parents[:n]], genomes[parents[n:]], self.rng)
        else:
            children = genomes[self.select(fitness, n, self.rng)]
        if op in ("mutation", "both"):
            children = self.mutate(children, self.rng)
        return children

    def act(self, state: Any) -> np.ndarray:
        self.evaluate.clear()
        genomes = self._initial()
        fitness = self.evaluate(genomes, state)
        for _ in range(self.cfg.generations):
            if len(genomes) == 1:  # RMHC
                child = self.mutate(genomes, self.rng)
                child_fitness = self.evaluate(child, state)
                if child_fitness[0] >= fitness[0]:
                    genomes, fitness = child, child_fitness
                continue
            elites = np.argsort(-fitness, kind="stable")[: min(self.cfg.elitism, len(genomes) - 1)]
            children = self._children(genomes, fitness, len(genomes) - len(elites))
            genomes = np.concatenate([genomes[elites], children])
            fitness = np.concatenate([fitness[elites], self.evaluate(children, state)])
        order = np.argsort(-fitness, kind="stable")  # the fittest first
        self.genomes = genomes[order]
        plans = decode(self.genomes, self.cfg)
        self.last_plans, self.last_fitness, self.last_plan = plans, fitness[order], plans[0]
        self.last_evaluated = self.evaluate.scored_plans()
        return plans[0, 0]
