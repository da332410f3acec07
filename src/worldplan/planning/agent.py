"""An agent = VAE encoder + MDRNN kept in sync with the real game + a planner.

At each real frame: encode it to z (posterior mean), plan from (z, h, c) inside the model, play
the plan's first action, and advance (h, c) with z and that real action. The next z comes from
the next real frame. The agent sees frames only, never the game's internal state.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from worldplan.config import PlannerConfig
from worldplan.models.mdrnn import MDRNN
from worldplan.models.vae import ConvVAE
from worldplan.planning.base import Planner
from worldplan.planning.factory import make_planner
from worldplan.planning.simulated_env import LatentState, SimulatedEnv


class Agent:
    """``act(frame) -> action``; ``decision_ms`` holds the wall time of each decision and
    ``seconds`` its parts over the episode (encoding the frame, planning, syncing the model)."""

    def __init__(self, vae: ConvVAE, mdrnn: MDRNN, model: SimulatedEnv, planner: Planner):
        self.vae, self.mdrnn, self.model, self.planner = vae, mdrnn, model, planner
        self.reset()

    def reset(self) -> None:
        self.planner.reset()
        self.h, self.c = self.mdrnn.initial_state(1)
        self.decision_ms: list[float] = []
        self.seconds = {"encode": 0.0, "plan": 0.0, "sync": 0.0}
        self.z: torch.Tensor | None = None
        self.planned_from: LatentState | None = None  # the state of the last decision

    @torch.no_grad()
    def imagine(self, plan: np.ndarray) -> np.ndarray:
        """Decode what the model expects along ``plan`` (H, 3) from the last decision's state:
        (H, 64, 64, 3) uint8."""
        actions = torch.from_numpy(np.asarray(plan, dtype=np.float32))[None]
        return self.vae.decode_frames(self.model.imagine(actions, self.planned_from).z[1:, 0])

    @torch.no_grad()
    def act(self, frame: np.ndarray) -> np.ndarray:
        """frame (64, 64, 3) uint8 -> action (3,) float32."""
        start = time.perf_counter()
        self.z = self.vae.encode_frame(frame)
        state = self.planned_from = LatentState(self.z, self.h, self.c)
        encoded = time.perf_counter()
        action = np.asarray(self.planner.act(state), dtype=np.float32)
        planned = time.perf_counter()
        synced = self.model.observe(state, torch.from_numpy(action)[None])
        self.h, self.c = synced.h, synced.c
        end = time.perf_counter()
        self.seconds["encode"] += encoded - start
        self.seconds["plan"] += planned - encoded
        self.seconds["sync"] += end - planned
        self.decision_ms.append((end - start) * 1e3)
        return action


def seeded_agent(vae: ConvVAE, mdrnn: MDRNN, model: SimulatedEnv, cfg: PlannerConfig) -> Agent:
    """An agent whose planner and model sampling are seeded by ``cfg.seed``."""
    model.generator = torch.Generator().manual_seed(cfg.seed)
    return Agent(vae, mdrnn, model, make_planner(cfg, model, np.random.default_rng(cfg.seed)))


def load_agent(vae_path, mdrnn_path, cfg: PlannerConfig) -> Agent:
    """An agent from two checkpoints and a planner config (seeded by ``cfg.seed``)."""
    from worldplan.models.checkpoint import load_world_model

    vae, mdrnn = load_world_model(vae_path, mdrnn_path)
    return seeded_agent(vae, mdrnn, SimulatedEnv(mdrnn, cfg.temperature, cfg.precision), cfg)
