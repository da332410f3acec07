"""Brownian random policy (thesis 4.3): ``a_{t+1} = clip(a_t + sqrt(dt) * N(0, 1))``."""

from __future__ import annotations

import numpy as np

from worldplan.config import BrownianConfig
from worldplan.env.car_racing import ACTION_HIGH, ACTION_LOW


class BrownianPolicy:
    """Each action component follows a clipped Brownian motion, so consecutive actions are close.

    With ``exclusive_gas_brake`` the walk runs over ``(steer, pedal)`` with ``pedal`` in [-1, 1];
    ``pedal > 0`` is gas, ``pedal < 0`` is brake, so gas and brake are never pressed together;
    ``pedal_bias`` shifts the pedal before that split (the walk is the same, only read higher).
    """

    name = "brownian"

    def __init__(self, cfg: BrownianConfig):
        self.cfg = cfg
        self._rng = np.random.default_rng(0)
        self._state = np.zeros(3)

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if self.cfg.exclusive_gas_brake:
            return np.array([-1.0, -1.0]), np.array([1.0, 1.0])
        return ACTION_LOW.astype(np.float64), ACTION_HIGH.astype(np.float64)

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        low, high = self._bounds()
        self._state = rng.uniform(low, high)

    def act(self, frame: np.ndarray) -> np.ndarray:
        low, high = self._bounds()
        step = np.sqrt(self.cfg.dt) * self._rng.standard_normal(low.shape)
        self._state = np.clip(self._state + step, low, high)
        if self.cfg.exclusive_gas_brake:
            steer, pedal = self._state
            pedal = min(max(pedal + self.cfg.pedal_bias, -1.0), 1.0)
            return np.array([steer, max(pedal, 0.0), max(-pedal, 0.0)], dtype=np.float32)
        return self._state.astype(np.float32)
