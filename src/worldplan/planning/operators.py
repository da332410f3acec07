"""Evolutionary operators over plans, chosen by name (NTBEA sweeps these names).

A genome is an (H, G) float array in [-1, 1]: H time steps ("genes"), G = 2 numbers per step
(steer, pedal) with exclusive gas/brake, else 3 (steer, gas, brake). :func:`decode` turns
genomes into actions the game accepts. Every function takes the random generator it uses. Fresh
genes are uniform and independent, or with ``planner.gene_correlation`` correlated from one time
step to the next (new plans, the shift buffer's appended gene, and a mutation's fresh genes, each
continuing from the gene before it).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from worldplan.config import PlannerConfig


def _to_uniform(x: np.ndarray) -> np.ndarray:
    """Standard normal values -> [-1, 1], uniformly distributed (2 Phi(x) - 1)."""
    return 2.0 * torch.special.ndtr(torch.from_numpy(x)).numpy() - 1.0


def _to_normal(genes: np.ndarray) -> np.ndarray:
    """The inverse of :func:`_to_uniform` (genes at +-1 map to +-4.75 rather than infinity)."""
    return torch.special.ndtri(torch.from_numpy(np.clip((genes + 1.0) / 2.0, 1e-6, 1 - 1e-6))).numpy()


def _follow(previous: np.ndarray, noise: np.ndarray, correlation: float) -> np.ndarray:
    """One AR(1) step in normal space: rho x_{t-1} + sqrt(1 - rho^2) e_t."""
    return correlation * previous + np.sqrt(1.0 - correlation**2) * noise


def random_genomes(rng: np.random.Generator, n: int, horizon: int, genes: int, correlation: float = 0.0) -> np.ndarray:
    """(n, H, G), each gene uniform in [-1, 1]. With ``correlation`` rho > 0 consecutive genes
    are correlated: an AR(1) Gaussian sequence x_t = rho x_{t-1} + sqrt(1 - rho^2) e_t mapped
    through the normal CDF, so a plan steers and presses the pedal smoothly over several genes
    (temporally correlated sampling, as in iCEM's coloured noise) with the same marginals."""
    if correlation == 0.0:
        return rng.uniform(-1.0, 1.0, (n, horizon, genes))
    x = rng.standard_normal((n, horizon, genes))
    for t in range(1, horizon):
        x[:, t] = _follow(x[:, t - 1], x[:, t], correlation)
    return _to_uniform(x)


def decode(genomes: np.ndarray, cfg: PlannerConfig) -> np.ndarray:
    """(..., H, G) genomes -> (..., H, 3) float32 actions (steer, gas, brake).

    Exclusive (``cfg.exclusive_gas_brake``): pedal > 0 is gas, pedal < 0 is brake, scaled to at
    most ``cfg.gas_cap`` and ``cfg.brake_cap``; otherwise gas and brake map [-1, 1] onto
    [0, gas_cap] and [0, brake_cap]."""
    steer = genomes[..., 0]
    if cfg.exclusive_gas_brake:
        pedal = genomes[..., 1]
        gas, brake = np.maximum(pedal, 0.0) * cfg.gas_cap, np.maximum(-pedal, 0.0) * cfg.brake_cap
    else:
        gas, brake = (genomes[..., 1] + 1) / 2 * cfg.gas_cap, (genomes[..., 2] + 1) / 2 * cfg.brake_cap
    return np.stack([steer, gas, brake], -1).astype(np.float32)


def encode(actions: np.ndarray, cfg: PlannerConfig) -> np.ndarray:
    """(..., 3) actions (steer, gas, brake) -> (..., G) genes that :func:`decode` turns back into
    them, as near as the caps allow (clipped to [-1, 1]; a part whose cap is 0 counts as 0: the
    exclusive pedal gene leaves it out, a separate gene is -1)."""
    def share(x: np.ndarray, cap: float) -> np.ndarray:
        return x / cap if cap > 0 else np.zeros_like(x)

    steer, gas, brake = (np.asarray(actions, dtype=np.float64)[..., i] for i in range(3))
    if cfg.exclusive_gas_brake:
        genes = np.stack([steer, share(gas, cfg.gas_cap) - share(brake, cfg.brake_cap)], -1)
    else:
        genes = np.stack([steer, 2 * share(gas, cfg.gas_cap) - 1, 2 * share(brake, cfg.brake_cap) - 1], -1)
    return np.clip(genes, -1.0, 1.0)


# Every operator works on a batch: genomes (n, H, G) -> children (n, H, G), parents and fitness
# as arrays, so a whole generation is a handful of numpy calls.

# -- mutation: which genes (time steps) are resampled ------------------------------------------


def _resample(genomes: np.ndarray, mask: np.ndarray, rng: np.random.Generator, correlation: float = 0.0) -> np.ndarray:
    """Replace the genes where ``mask`` (n, H) is true with fresh uniform values: independent,
    or with ``correlation`` > 0 each continuing the AR(1) sequence from the gene before it (see
    :func:`random_genomes`; a plan's first gene is drawn afresh)."""
    if correlation == 0.0:
        fresh = rng.uniform(-1.0, 1.0, genomes.shape)
        return np.where(mask[..., None], fresh, genomes)
    child, noise = genomes.copy(), rng.standard_normal(genomes.shape)
    child[:, 0] = np.where(mask[:, :1], _to_uniform(noise[:, 0]), child[:, 0])
    for t in range(1, genomes.shape[1]):
        rows = mask[:, t]  # only the mutated genes are transformed (the planner's inner loop)
        if rows.any():
            child[rows, t] = _to_uniform(_follow(_to_normal(child[rows, t - 1]), noise[rows, t], correlation))
    return child


def mutate_uniform_1(genomes: np.ndarray, rng: np.random.Generator, correlation: float = 0.0) -> np.ndarray:
    """Resample exactly one gene of each genome."""
    n, h = genomes.shape[:2]
    return _resample(genomes, np.arange(h)[None] == rng.integers(h, size=(n, 1)), rng, correlation)


def mutate_uniform_all(genomes: np.ndarray, rng: np.random.Generator, correlation: float = 0.0) -> np.ndarray:
    """Resample each gene with probability 1 / H."""
    n, h = genomes.shape[:2]
    return _resample(genomes, rng.random((n, h)) < 1.0 / h, rng, correlation)


def mutate_uniform_subset(genomes: np.ndarray, rng: np.random.Generator, correlation: float = 0.0) -> np.ndarray:
    """Resample a random subset of 1 .. H genes of each genome."""
    n, h = genomes.shape[:2]
    ranks = np.argsort(rng.random((n, h)), axis=1).argsort(axis=1)  # a random permutation per row
    return _resample(genomes, ranks < rng.integers(1, h + 1, size=(n, 1)), rng, correlation)


# -- crossover: child i from parents a[i] and b[i] ---------------------------------------------


def crossover_uniform(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Each gene from either parent with equal chance."""
    return np.where((rng.random(a.shape[:2]) < 0.5)[..., None], a, b)


def crossover_one_point(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A prefix of ``a`` and the rest of ``b`` (cut in 1 .. H-1)."""
    n, h = a.shape[:2]
    if h < 2:
        return a.copy()
    cut = rng.integers(1, h, size=(n, 1))
    return np.where((np.arange(h)[None] < cut)[..., None], a, b)


def crossover_two_point(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``a`` with the stretch between two distinct cuts (in 1 .. H-1) taken from ``b``."""
    n, h = a.shape[:2]
    if h < 3:
        return crossover_one_point(a, b, rng)
    cuts = np.sort(np.argsort(rng.random((n, h - 1)), axis=1)[:, :2] + 1, axis=1)
    genes = np.arange(h)[None]
    inside = (genes >= cuts[:, :1]) & (genes < cuts[:, 1:])
    return np.where(inside[..., None], b, a)


# -- selection: indices of n parents, given the population's fitness (P,) ----------------------


def select_uniform(fitness: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    return rng.integers(len(fitness), size=n)


def select_tournament(fitness: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Each parent is the fittest of a random half of the population (at least 2)."""
    size = min(len(fitness), max(2, len(fitness) // 2))
    entrants = np.argsort(rng.random((n, len(fitness))), axis=1)[:, :size]
    return entrants[np.arange(n), np.argmax(fitness[entrants], axis=1)]


def select_rank(fitness: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Probability proportional to rank (the worst has rank 1)."""
    ranks = np.empty(len(fitness))
    ranks[np.argsort(fitness, kind="stable")] = np.arange(1, len(fitness) + 1)
    return rng.choice(len(fitness), size=n, p=ranks / ranks.sum())


def select_roulette(fitness: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Probability proportional to fitness shifted to be non-negative, plus 0.01 (so that
    all-negative or all-equal fitness still works)."""
    weights = fitness - fitness.min() + 0.01
    return rng.choice(len(fitness), size=n, p=weights / weights.sum())


MUTATIONS: dict[str, Callable] = {"uniform_1": mutate_uniform_1, "uniform_all": mutate_uniform_all,
                                  "uniform_subset": mutate_uniform_subset}
CROSSOVERS: dict[str, Callable] = {"uniform": crossover_uniform, "one_point": crossover_one_point,
                                   "two_point": crossover_two_point}
SELECTIONS: dict[str, Callable] = {"uniform": select_uniform, "tournament": select_tournament,
                                   "rank": select_rank, "roulette": select_roulette}


def shift(genomes: np.ndarray, rng: np.random.Generator, correlation: float = 0.0) -> np.ndarray:
    """Shift buffer: drop each plan's first gene and append a random one, which continues each
    plan's AR(1) sequence with ``correlation`` > 0 (see :func:`random_genomes`). (P, H, G) -> (P, H, G)."""
    if correlation == 0.0:
        fresh = rng.uniform(-1.0, 1.0, (genomes.shape[0], 1, genomes.shape[2]))
    else:
        noise = rng.standard_normal((genomes.shape[0], 1, genomes.shape[2]))
        fresh = _to_uniform(_follow(_to_normal(genomes[:, -1:]), noise, correlation))
    return np.concatenate([genomes[:, 1:], fresh], axis=1)
