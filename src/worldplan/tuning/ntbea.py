"""N-Tuple Bandit Evolutionary Algorithm (Lucas, Liu, Perez-Liebana 2018, arXiv 1802.05991).

A model of the fitness landscape made of n-tuples: for each chosen subset of dimensions (by
default every single dimension and the full tuple) it keeps the exact count and sum of the
fitness of every value combination evaluated. A point's UCB value is its estimated mean (the
mean of the tuple means over the tuples that have seen it) plus the mean over all tuples of
``k * sqrt(ln(N + 1) / (n + epsilon))`` (N: evaluations so far, n: that combination's count, 0
when unseen). Taking the estimate only from seen tuples, rather than counting an unseen one as
0, keeps the search the same whatever the sign or offset of the fitness. Each step mutates the current point into
``neighbours`` neighbours (each dimension changes with probability ``mutation_p``, at least one
does), evaluates the one with the highest UCB and moves there. The recommendation is the
evaluated point whose estimated mean (no exploration term) is highest.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from worldplan.tuning.space import Point

Tuple = tuple[int, ...]  # indices of the dimensions a tuple covers


def default_tuples(n_dims: int) -> list[Tuple]:
    """Every 1-tuple and the full tuple."""
    return [(i,) for i in range(n_dims)] + ([tuple(range(n_dims))] if n_dims > 1 else [])


class Landscape:
    """Exact counts and sums per n-tuple value combination."""

    def __init__(self, n_dims: int, tuples: Sequence[Tuple] | None = None):
        self.tuples = list(tuples) if tuples is not None else default_tuples(n_dims)
        self.stats: list[dict[tuple, list[float]]] = [{} for _ in self.tuples]  # key -> [count, sum]
        self.evaluations = 0

    def _keys(self, point: Point):
        for stats, dims in zip(self.stats, self.tuples, strict=True):
            yield stats, tuple(point[d] for d in dims)

    def add(self, point: Point, fitness: float) -> None:
        self.evaluations += 1
        for stats, key in self._keys(point):
            entry = stats.setdefault(key, [0, 0.0])
            entry[0] += 1
            entry[1] += fitness

    def count(self, tuple_index: int, key: tuple) -> int:
        return int(self.stats[tuple_index].get(key, [0, 0.0])[0])

    def mean(self, point: Point) -> float:
        """Estimated fitness: the mean over the tuples that have seen this point's values."""
        means = [s[key][1] / s[key][0] for s, key in self._keys(point) if key in s]
        return sum(means) / len(means) if means else -math.inf

    def ucb(self, point: Point, k: float, epsilon: float) -> float:
        """:meth:`mean` (0 where no tuple has seen the point) plus the mean exploration bonus."""
        log_n = math.log(self.evaluations + 1)
        bonus = sum(k * math.sqrt(log_n / (stats.get(key, (0, 0.0))[0] + epsilon)) for stats, key in self._keys(point))
        mean = self.mean(point)
        return (mean if math.isfinite(mean) else 0.0) + bonus / len(self.tuples)


class NTBEA:
    """Ask/tell NTBEA over a discrete space of ``sizes``; all randomness comes from ``rng``."""

    def __init__(self, sizes: Sequence[int], rng: np.random.Generator, k: float = 2.0, epsilon: float = 0.5,
                 neighbours: int = 50, mutation_p: float = 0.5, tuples: Sequence[Tuple] | None = None):
        self.sizes, self.rng = tuple(sizes), rng
        self.k, self.epsilon, self.neighbours, self.mutation_p = k, epsilon, neighbours, mutation_p
        self.landscape = Landscape(len(self.sizes), tuples)
        self.current: Point | None = None
        self.evaluated: list[tuple[Point, float]] = []

    def _neighbour(self, point: Point) -> Point:
        mutable = [i for i, n in enumerate(self.sizes) if n > 1]
        if not mutable:
            return point
        change = [i for i in mutable if self.rng.random() < self.mutation_p] or [int(self.rng.choice(mutable))]
        out = list(point)
        for i in change:
            out[i] = int((point[i] + self.rng.integers(1, self.sizes[i])) % self.sizes[i])  # a different value
        return tuple(out)

    def ask(self) -> Point:
        """The next point to evaluate."""
        if self.current is None:
            return tuple(int(self.rng.integers(n)) for n in self.sizes)
        candidates = {self._neighbour(self.current) for _ in range(self.neighbours)}
        return max(sorted(candidates), key=lambda p: self.landscape.ucb(p, self.k, self.epsilon))

    def tell(self, point: Point, fitness: float) -> None:
        self.landscape.add(point, fitness)
        self.evaluated.append((point, fitness))
        self.current = point

    def best(self) -> Point:
        """The evaluated point with the highest estimated mean (works for any sign of fitness)."""
        if not self.evaluated:
            raise ValueError("nothing evaluated yet")
        return max(sorted({p for p, _ in self.evaluated}), key=self.landscape.mean)

    def run(self, evaluate: Callable[[Point], float], budget: int) -> Point:
        """Spend exactly ``budget`` evaluations (fewer if already spent) and recommend a point."""
        while len(self.evaluated) < budget:
            point = self.ask()
            self.tell(point, evaluate(point))
        return self.best()
