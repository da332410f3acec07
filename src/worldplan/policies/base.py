"""The interface every collection policy implements: the collector does not care which."""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Policy(Protocol):
    """Maps the current frame to an action ``(steer, gas, brake)``.

    ``reset(rng)`` is called after every ``env.reset``; all randomness comes from ``rng``. A policy
    may also have ``episode_meta() -> dict``, merged into the recorded episode's ``meta`` (the
    agent's excursions).
    """

    name: str

    def reset(self, rng: np.random.Generator) -> None: ...

    def act(self, frame: np.ndarray) -> np.ndarray:
        """frame: (H, W, 3) uint8 -> action (3,) float32 within the action bounds."""
        ...
