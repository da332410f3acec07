import numpy as np
import pytest

from worldplan.config import PlannerConfig
from worldplan.tuning.ntbea import NTBEA, Landscape, default_tuples
from worldplan.tuning.space import thesis_space


def test_landscape_statistics_are_exact_on_a_hand_computed_case():
    land = Landscape(2)
    assert land.tuples == [(0,), (1,), (0, 1)]
    for point, fitness in [((0, 1), 3.0), ((0, 2), 5.0), ((1, 1), -1.0)]:
        land.add(point, fitness)
    assert land.stats[0] == {(0,): [2, 8.0], (1,): [1, -1.0]}
    assert land.stats[1] == {(1,): [2, 2.0], (2,): [1, 5.0]}
    assert land.stats[2][(0, 1)] == [1, 3.0]
    # mean of the tuple means: dim0=0 -> 4, dim1=1 -> 1, (0, 1) -> 3
    assert land.mean((0, 1)) == pytest.approx((4 + 1 + 3) / 3)
    # (1, 2): dim0=1 -> -1, dim1=2 -> 5, the full tuple unseen (left out of the mean)
    assert land.mean((1, 2)) == pytest.approx(2.0)
    k, eps, log_n = 2.0, 0.5, np.log(4)
    bonus = (k * np.sqrt(log_n / 2.5) + k * np.sqrt(log_n / 2.5) + k * np.sqrt(log_n / 1.5)) / 3
    assert land.ucb((0, 1), k, eps) == pytest.approx((4 + 1 + 3) / 3 + bonus)
    bonus_unseen_full = (k * np.sqrt(log_n / 1.5) + k * np.sqrt(log_n / 1.5) + k * np.sqrt(log_n / eps)) / 3
    assert land.ucb((1, 2), k, eps) == pytest.approx(2.0 + bonus_unseen_full)
    assert land.ucb((2, 0), k, eps) == pytest.approx(k * np.sqrt(log_n / eps))  # nothing seen: pure exploration


def _noisy_onemax(rng):
    return lambda point: float(sum(point) + rng.normal(0, 1.0))


def test_ntbea_beats_random_search_on_noisy_onemax():
    budget, wins_ntbea, wins_random = 150, 0, 0
    for seed in range(10):
        noise = np.random.default_rng(100 + seed)
        tuner = NTBEA([2] * 10, np.random.default_rng(seed), k=2.0, neighbours=50, mutation_p=0.1)
        best = tuner.run(_noisy_onemax(noise), budget)
        assert len(tuner.evaluated) == budget  # never more than the budget
        wins_ntbea += sum(best) >= 9
        rng = np.random.default_rng(seed)
        samples = [tuple(rng.integers(0, 2, 10)) for _ in range(budget)]
        scores = [_noisy_onemax(noise)(p) for p in samples]
        wins_random += sum(samples[int(np.argmax(scores))]) >= 9
    assert wins_ntbea >= 7 and wins_ntbea > wins_random


def test_budget_is_respected_and_resumed_runs_do_not_overspend():
    tuner = NTBEA([3, 3], np.random.default_rng(0))
    calls = []
    tuner.run(lambda p: calls.append(p) or 0.0, 7)
    tuner.run(lambda p: calls.append(p) or 0.0, 7)  # already spent
    assert len(calls) == 7


def test_best_point_with_all_negative_fitness():
    target = (2, 0, 1)
    tuner = NTBEA([3, 3, 3], np.random.default_rng(1), neighbours=20)
    best = tuner.run(lambda p: -float(sum(abs(a - b) for a, b in zip(p, target, strict=True))) - 10.0, 60)
    assert best == target


def test_custom_tuples_and_same_seed_same_run():
    assert default_tuples(1) == [(0,)]
    runs = []
    for _ in range(2):
        tuner = NTBEA([4, 4, 4], np.random.default_rng(3), tuples=[(0,), (1, 2)])
        tuner.run(lambda p: float(p[0] - p[1] * p[2]), 20)
        runs.append(tuner.evaluated)
    assert runs[0] == runs[1]


def test_thesis_space_maps_points_onto_planner_configs():
    space = thesis_space("rhea")
    assert space.sizes == (4, 5, 2, 1, 3, 5, 3, 4, 3)
    assert len(thesis_space("rmhc").dims) == 5
    valued = thesis_space("rhea", with_value=True)
    assert [d.name for d in valued.dims[-2:]] == ["value_weight", "gamma"] and 0.0 in valued.dims[-2].values
    cfg = space.apply((1, 3, 1, 0, 2, 3, 2, 1, 1), PlannerConfig())
    assert (cfg.horizon, cfg.generations, cfg.shift_buffer, cfg.population) == (10, 15, False, 8)
    assert (cfg.mutation, cfg.genetic_operator, cfg.selection, cfg.crossover) == (
        "uniform_subset", "both", "tournament", "one_point")
    assert space.point_of(space.values((1, 3, 1, 0, 2, 3, 2, 1, 1))) == (1, 3, 1, 0, 2, 3, 2, 1, 1)
