"""Worker-side state of the agent jobs (benchmark trials, planner test cases): the game and the
world model, set up once per worker by :func:`setup_agent_worker` (see :mod:`worldplan.executors`);
every task then builds a fresh, seeded agent on them, so a task's result does not depend on which
worker ran it or what ran there before."""

from __future__ import annotations

import time
from typing import Any

from worldplan.config import EnvConfig, PlannerConfig
from worldplan.models.checkpoint import ModelBytes, load_world_model

_state: dict[str, Any] = {}


def setup_agent_worker(env_cfg: EnvConfig, vae: ModelBytes, mdrnn: ModelBytes) -> None:
    start = time.perf_counter()
    from worldplan.env import make_env

    vae_model, mdrnn_model = load_world_model(vae, mdrnn)
    _state.update(env=make_env(env_cfg), vae=vae_model, mdrnn=mdrnn_model, simulators={},
                  setup_seconds=time.perf_counter() - start)


def take_setup_seconds() -> float:
    """Seconds this worker took to load the models and make the game: once, then 0."""
    return _state.pop("setup_seconds", 0.0)


def worker_env() -> Any:
    return _state["env"]


def worker_agent(cfg: PlannerConfig) -> Any:
    """A fresh agent seeded by ``cfg.seed`` on this worker's models (the batched simulator is kept
    per precision and temperature: it holds no state between episodes)."""
    from worldplan.planning.agent import seeded_agent
    from worldplan.planning.simulated_env import SimulatedEnv

    key = (cfg.temperature, cfg.precision)
    if key not in _state["simulators"]:
        _state["simulators"][key] = SimulatedEnv(_state["mdrnn"], cfg.temperature, cfg.precision)
    return seeded_agent(_state["vae"], _state["mdrnn"], _state["simulators"][key], cfg)


def model_payload(vae: Any, mdrnn: Any, planner: PlannerConfig | None = None) -> tuple[ModelBytes, ModelBytes]:
    """Read both checkpoints into memory and check here, in the parent, that they load and fit
    together (and have the value head ``planner`` needs), so a bad file is one clear error rather
    than every worker or every task failing."""
    from worldplan.planning.base import check_model
    from worldplan.planning.simulated_env import SimulatedEnv

    payload = ModelBytes.read(vae), ModelBytes.read(mdrnn)
    _, mdrnn_model = load_world_model(*payload)
    if planner is not None:
        check_model(planner, SimulatedEnv(mdrnn_model))
    return payload
