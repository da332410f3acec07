"""An agent = VAE encoder + MDRNN kept in sync with the real game + a planner.

At each real frame: encode it to z (posterior mean), plan from (z, h, c) inside the model, play
the plan's first action, and advance (h, c) with z and that real action. The next z comes from
the next real frame. With ``planner.hold_actions`` the agent plans once every ``action_repeat``
frames and plays each planned action for that many frames, as the model imagined it. The agent
sees frames only, never the game's internal state.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from worldplan.config import PlannerConfig
from worldplan.models.world_model import ModelFiles, WorldModel
from worldplan.planning.base import Planner
from worldplan.planning.budget import check_model_budget
from worldplan.planning.factory import make_planner
from worldplan.planning.simulated_env import LatentState, SimulatedEnv


class Agent:
    """``act(frame) -> action``; ``decision_ms`` holds the wall time of each decision (a frame
    that planned: every frame, or one in ``action_repeat`` with ``hold_actions``) and ``seconds``
    its parts over the episode (encoding the frame, planning, syncing the model)."""

    def __init__(self, world: WorldModel, model: SimulatedEnv, planner: Planner, hold: int = 1):
        self.world, self.model, self.planner, self.hold = world, model, planner, hold
        self.vae, self.mdrnn = world.vae, world.mdrnn
        self.reset()

    @property
    def precision(self) -> str:
        """The matmul precision the agent plans in (its simulator's)."""
        return self.model.precision

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """A new episode (``rng`` unused: the planner was seeded when the agent was made)."""
        self.planner.reset()
        self.h, self.c = self.mdrnn.initial_state(1)
        self.decision_ms: list[float] = []
        self.seconds = {"encode": 0.0, "plan": 0.0, "sync": 0.0}
        self.z: torch.Tensor | None = None
        self.planned_from: LatentState | None = None  # the state of the last decision
        self.state: LatentState | None = None  # the model's state at the last frame seen
        self.held: np.ndarray | None = None  # the planned action being held, and its frames still to play
        self.held_frames = 0

    @torch.no_grad()
    def imagine(self, plan: np.ndarray) -> np.ndarray:
        """Decode what the model expects along ``plan`` (H, 3) from the last decision's state:
        (H, 64, 64, 3) uint8."""
        actions = torch.from_numpy(np.asarray(plan, dtype=np.float32))[None]
        return self.vae.decode_frames(self.model.imagine(actions, self.planned_from).z[1:, 0])

    @torch.no_grad()
    def act(self, frame: np.ndarray, play: np.ndarray | None = None) -> np.ndarray:
        """frame (64, 64, 3) uint8 -> action (3,) float32. With ``play`` (3,), the agent plans
        nothing and plays it (an exploring collector's own action), the model synced with it; the
        next frame plans afresh."""
        start = time.perf_counter()
        self.z = self.vae.encode_frame(frame)
        state = self.state = LatentState(self.z, self.h, self.c)
        encoded = time.perf_counter()
        decides = play is None and self.held_frames == 0
        if play is not None:
            action, self.held_frames = np.asarray(play, dtype=np.float32), 0
        else:
            if decides:
                self.planned_from = state
                self.held = np.asarray(self.planner.act(state), dtype=np.float32)
                self.held_frames = self.hold
            action = self.held
            self.held_frames -= 1
        planned = time.perf_counter()
        synced = self.model.observe(state, torch.from_numpy(action)[None])
        self.h, self.c = synced.h, synced.c
        end = time.perf_counter()
        self.seconds["encode"] += encoded - start
        self.seconds["plan"] += planned - encoded
        self.seconds["sync"] += end - planned
        if decides:
            self.decision_ms.append((end - start) * 1e3)
        return action.copy()


def frames_per_decision(cfg: PlannerConfig) -> int:
    """Real frames each planned action is played for: ``action_repeat`` with ``hold_actions``, else 1."""
    return cfg.action_repeat if cfg.hold_actions else 1


def planning_model(mdrnn, cfg: PlannerConfig, member_latents: bool | None = None) -> SimulatedEnv:
    """The simulator a planner of ``cfg`` plans in (its temperature, latent and precision): an ensemble's
    members' latents are computed only where ``cfg`` counts their spread (``latent_pessimism``), or
    where ``member_latents`` asks for them (a measurement that records it)."""
    latents = cfg.latent_pessimism > 0 if member_latents is None else member_latents
    return SimulatedEnv(mdrnn, cfg.temperature, cfg.precision, member_latents=latents, latent=cfg.imagined_latent)


def seeded_agent(world: WorldModel, model: SimulatedEnv, cfg: PlannerConfig) -> Agent:
    """An agent whose planner and model sampling are seeded by ``cfg.seed``; ``model`` plans in ``world``."""
    model.generator = torch.Generator().manual_seed(cfg.seed)
    return Agent(world, model, make_planner(cfg, model, np.random.default_rng(cfg.seed)), hold=frames_per_decision(cfg))


def load_agent(model: ModelFiles | WorldModel, cfg: PlannerConfig) -> Agent:
    """An agent planning in ``model`` (a model's files, or a loaded model) with a planner config
    (seeded by ``cfg.seed``)."""
    world = model.load() if isinstance(model, ModelFiles) else model
    check_model_budget(cfg, world.mdrnn)
    return seeded_agent(world, planning_model(world.mdrnn, cfg), cfg)
