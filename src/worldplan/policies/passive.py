"""Passive policy: the car stands still (the thesis's "no movement" data)."""

from __future__ import annotations

import numpy as np

from worldplan.env.car_racing import NO_OP


class PassivePolicy:
    name = "passive"

    def reset(self, rng: np.random.Generator) -> None:
        pass

    def act(self, frame: np.ndarray) -> np.ndarray:
        return NO_OP.copy()
