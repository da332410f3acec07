"""Worker-side state of the agent jobs (benchmark trials, planner test cases): the game and the
world model, set up once per worker by :func:`setup_agent_worker` (see :mod:`worldplan.executors`);
every task then builds a fresh, seeded agent on them, so a task's result does not depend on which
worker ran it or what ran there before."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from worldplan.config import EnvConfig, PlannerConfig
from worldplan.models.world_model import ModelFiles, ModelPayload

if TYPE_CHECKING:
    from worldplan.baselines.ppo_driver import PPOPayload

_state: dict[str, Any] = {}


def setup_agent_worker(env_cfg: EnvConfig, model: ModelPayload) -> None:
    start = time.perf_counter()
    from worldplan.env import make_env

    _state.update(env=make_env(env_cfg), world=model.load(), simulators={}, setup_seconds=time.perf_counter() - start)


def setup_ppo_worker(env_cfg: EnvConfig, checkpoint: PPOPayload) -> None:
    """A worker that drives a PPO checkpoint (``benchmark --ppo``) in place of a world model."""
    start = time.perf_counter()
    from worldplan.env import make_env

    _state.update(env=make_env(env_cfg), ppo=checkpoint.load(), setup_seconds=time.perf_counter() - start)


def take_setup_seconds() -> float:
    """Seconds this worker took to load the models and make the game: once, then 0."""
    return _state.pop("setup_seconds", 0.0)


def worker_env() -> Any:
    return _state["env"]


def worker_agent(cfg: PlannerConfig, member_latents: bool | None = None) -> Any:
    """A fresh agent seeded by ``cfg.seed`` on this worker's models (the batched simulator is kept
    per temperature, precision, member latents and imagined latent: it holds no state between
    episodes), or on a PPO worker the
    checkpoint's driver (``cfg`` unused: it acts deterministically)."""
    from worldplan.planning.agent import planning_model, seeded_agent

    if "ppo" in _state:
        from worldplan.baselines.ppo_driver import PPODriver

        return PPODriver(_state["ppo"])

    latents = cfg.latent_pessimism > 0 if member_latents is None else member_latents
    key = (cfg.temperature, cfg.precision, latents, cfg.imagined_latent)
    world = _state["world"]
    if key not in _state["simulators"]:
        _state["simulators"][key] = planning_model(world.mdrnn, cfg, latents)
    return seeded_agent(world, _state["simulators"][key], cfg)


def model_payload(model: ModelFiles, *planners: PlannerConfig) -> ModelPayload:
    """Read the model's parts into memory and check here, in the parent, that they load and fit
    together (and have the heads each of ``planners`` needs), so a bad file is one clear error
    rather than every worker or every task failing."""
    from worldplan.planning.base import check_model
    from worldplan.planning.budget import check_model_budget
    from worldplan.planning.simulated_env import SimulatedEnv

    payload = model.read()
    mdrnn = payload.load().mdrnn
    simulator = SimulatedEnv(mdrnn)
    for planner in planners:
        check_model(planner, simulator)
        check_model_budget(planner, mdrnn)
    return payload
