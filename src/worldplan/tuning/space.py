"""Search spaces: named, typed dimensions over planner config fields (thesis table 5.3)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from worldplan.config import PlannerConfig

Point = tuple[int, ...]  # one value index per dimension


@dataclass(frozen=True)
class Dimension:
    name: str  # a PlannerConfig field
    values: tuple[Any, ...]


@dataclass(frozen=True)
class SearchSpace:
    dims: tuple[Dimension, ...]

    @property
    def sizes(self) -> tuple[int, ...]:
        return tuple(len(d.values) for d in self.dims)

    def random_point(self, rng: np.random.Generator) -> Point:
        return tuple(int(rng.integers(n)) for n in self.sizes)

    def values(self, point: Point) -> dict[str, Any]:
        return {d.name: d.values[i] for d, i in zip(self.dims, point, strict=True)}

    def apply(self, point: Point, cfg: PlannerConfig) -> PlannerConfig:
        return replace(cfg, **self.values(point))

    def point_of(self, values: dict[str, Any]) -> Point:
        return tuple(d.values.index(values[d.name]) for d in self.dims)


_COMMON = (Dimension("horizon", (5, 10, 15, 20)), Dimension("generations", (1, 5, 10, 15, 20)),
           Dimension("shift_buffer", (True, False)), Dimension("fitness", ("total",)),
           Dimension("mutation", ("uniform_1", "uniform_all", "uniform_subset")))
_RHEA = (Dimension("population", (1, 2, 4, 8, 16)), Dimension("genetic_operator", ("crossover", "mutation", "both")),
         Dimension("selection", ("uniform", "tournament", "rank", "roulette")),
         Dimension("crossover", ("uniform", "one_point", "two_point")))


_VALUE = (Dimension("value_weight", (0.0, 0.25, 0.5, 1.0, 2.0)), Dimension("gamma", (0.95, 0.98, 0.99)))


_DRIVE = (Dimension("gas_cap", (0.25, 0.3, 0.35, 0.4)), Dimension("brake_cap", (0.15, 0.3, 0.5, 1.0)),
          Dimension("horizon", (10, 15, 20)), Dimension("generations", (3, 5, 7)),
          Dimension("mutation", ("uniform_1", "uniform_all", "uniform_subset")))
_DRIVE_RHEA = (Dimension("population", (8, 16, 24)),)
_DRIVE_VALUE = (Dimension("value_weight", (0.05, 0.1, 0.2, 0.4)), Dimension("gamma", (0.97, 0.99)))


def drive_space(planner: str, with_value: bool = False) -> SearchSpace:
    """Around the shipped planner (each of its values is one of the choices): the caps, horizon,
    generations and mutation, RHEA's population, and with a value head its weight and gamma."""
    if planner not in ("rhea", "rmhc"):
        raise ValueError(f"the drive search space is for rhea or rmhc, not {planner!r}")
    return SearchSpace(_DRIVE + (_DRIVE_RHEA if planner == "rhea" else ()) + (_DRIVE_VALUE if with_value else ()))


def thesis_space(planner: str, with_value: bool = False) -> SearchSpace:
    """Table 5.3: RMHC gets the first five dimensions, RHEA all nine; ``with_value`` (a world
    model with a value head) adds the value's weight and the discount."""
    if planner not in ("rhea", "rmhc"):
        raise ValueError(f"the thesis search space is for rhea or rmhc, not {planner!r}")
    return SearchSpace(_COMMON + (_RHEA if planner == "rhea" else ()) + (_VALUE if with_value else ()))


SPACES = {"thesis": thesis_space, "drive": drive_space}  # tune.space -> (planner, with_value) -> SearchSpace
