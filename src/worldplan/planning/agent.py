"""An agent = VAE encoder + MDRNN kept in sync with the real game + a planner.

At each real frame: encode it to z (posterior mean), plan from (z, h, c) inside the model, play
the plan's first action, and advance (h, c) with z and that real action. The next z comes from
the next real frame. The agent sees frames only, never the game's internal state.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from worldplan.models.mdrnn import MDRNN
from worldplan.models.vae import ConvVAE, to_input
from worldplan.planning.base import Planner
from worldplan.planning.simulated_env import LatentState, SimulatedEnv


class Agent:
    def __init__(self, vae: ConvVAE, mdrnn: MDRNN, model: SimulatedEnv, planner: Planner):
        self.vae, self.mdrnn, self.model, self.planner = vae, mdrnn, model, planner
        self.reset()

    def reset(self) -> None:
        self.planner.reset()
        self.h, self.c = self.mdrnn.initial_state(1)
        self.decision_ms: list[float] = []
        self.z: torch.Tensor | None = None

    @torch.no_grad()
    def act(self, frame: np.ndarray) -> np.ndarray:
        """frame (64, 64, 3) uint8 -> action (3,) float32."""
        start = time.perf_counter()
        self.z = self.vae.encode(to_input(torch.from_numpy(np.ascontiguousarray(frame)[None])))[0]
        state = LatentState(self.z, self.h, self.c)
        action = np.asarray(self.planner.act(state), dtype=np.float32)
        synced = self.model.advance(state, torch.from_numpy(action)[None])
        self.h, self.c = synced.h, synced.c
        self.decision_ms.append((time.perf_counter() - start) * 1e3)
        return action
