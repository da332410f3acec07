"""Optuna's TPE sampler behind the same ask/tell interface as NTBEA, over the same space."""

from __future__ import annotations

from collections.abc import Sequence

from worldplan.tuning.space import Point


class OptunaTuner:
    def __init__(self, sizes: Sequence[int], seed: int):
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self._optuna = optuna
        self.sizes = tuple(sizes)
        self.study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=seed))
        self.distributions = {f"d{i}": optuna.distributions.CategoricalDistribution(list(range(n)))
                              for i, n in enumerate(self.sizes)}
        self._pending: dict[Point, object] = {}
        self.evaluated: list[tuple[Point, float]] = []

    def ask(self) -> Point:
        trial = self.study.ask(self.distributions)
        point = tuple(int(trial.params[f"d{i}"]) for i in range(len(self.sizes)))
        self._pending[point] = trial
        return point

    def tell(self, point: Point, fitness: float) -> None:
        trial = self._pending.pop(point, None)
        if trial is None:  # a point this study did not propose (a resumed log that diverged)
            trial = self._optuna.trial.create_trial(params={f"d{i}": v for i, v in enumerate(point)},
                                                    distributions=self.distributions, value=fitness)
            self.study.add_trial(trial)
        else:
            self.study.tell(trial, fitness)
        self.evaluated.append((point, fitness))

    def best(self) -> Point:
        """The evaluated point with the highest fitness (TPE keeps no landscape model)."""
        return max(self.evaluated, key=lambda e: e[1])[0]
