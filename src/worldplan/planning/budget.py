"""What one decision of a planner costs, estimated before it starts from the planner's settings and
the model's sizes, and the refusal of a planner whose decisions could not finish or fit.

The config checks it with the sizes its ``mdrnn`` and ``vae`` sections would train (``worldplan
config``, a recipe's stages, before any work); a command that loads a model checks it again with
that model's own sizes (:func:`check_model_budget`)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from worldplan.config.schema import Config, ConfigError, PlannerConfig

# a lower bound of the time of one plan's model step on one core at the shipped model's size (512 LSTM
# units, N_z 64, 5 Gaussians; measured: 16 us for 8 plans in float32, 1-2 us in large batches), scaled
# by the products a step computes for other sizes
PLAN_STEP_SECONDS = 1e-6
DECISION_SECONDS_LIMIT = 600.0


@dataclass(frozen=True)
class ModelSizes:
    """The sizes of a world model that set what a plan's step costs."""

    n_z: int
    hidden: int
    gaussians: int

    @classmethod
    def of(cls, mdrnn) -> ModelSizes:
        """The sizes of a loaded MDRNN."""
        return cls(mdrnn.n_z, mdrnn.hidden, mdrnn.gaussians)

    @classmethod
    def configured(cls, cfg: Config) -> ModelSizes:
        """The sizes the config's ``vae`` and ``mdrnn`` sections would train."""
        return cls(cfg.vae.n_z, cfg.mdrnn.hidden, cfg.mdrnn.gaussians)

    def step_floats(self) -> int:
        """The float32 numbers a plan keeps per model step: the LSTM's h and c, its four gates, the
        latent and the mixture's logits, means and scales."""
        return 2 * self.hidden + self.n_z + 4 * self.hidden + 3 * self.gaussians * self.n_z

    def step_seconds(self) -> float:
        """The lower bound of one plan's model step, scaled from the shipped size by its products."""
        def products(s: ModelSizes) -> int:
            return 4 * s.hidden * (s.n_z + 3 + s.hidden) + s.hidden * (2 + s.gaussians * (2 * s.n_z + 1))
        return PLAN_STEP_SECONDS * products(self) / products(SHIPPED_SIZES)


SHIPPED_SIZES = ModelSizes(64, 512, 5)


def planner_budget(p: PlannerConfig, sizes: ModelSizes = SHIPPED_SIZES) -> dict[str, Any]:
    """An estimate of one decision's work before it starts: the model steps of all its plans, the
    plans imagined side by side in one batch (with their Monte Carlo rollouts) and the bytes that
    batch holds over its steps, with the keys that set each."""
    steps = p.horizon * p.action_repeat + (p.mc_rollouts * p.mc_length if p.mc_rollouts else 0)
    rollouts = max(1, p.mc_rollouts)
    if p.name in ("rhea", "rmhc"):
        batch, rounds, keys = (1 if p.name == "rmhc" else p.population) * rollouts, p.generations + 1, \
            ("planner.population", "planner.generations")
    elif p.name == "random_shooting":
        batch, rounds, keys = p.population * (p.generations + 1) * rollouts, 1, ("planner.population",
                                                                                 "planner.generations")
    elif p.name == "cem":
        batch, rounds, keys = p.population * rollouts, p.generations, ("planner.population", "planner.generations")
    elif p.name == "mcts":
        batch, rounds, keys = rollouts, p.mcts_iterations, ("planner.mcts_iterations", "planner.horizon")
    else:  # random, nothing: no model steps
        batch, rounds, keys = 0, 0, ()
    return {"model_steps": batch * rounds * steps, "batch": batch,
            "bytes": batch * (steps + 1) * sizes.step_floats() * 4,
            "seconds": batch * rounds * steps * sizes.step_seconds(),
            "keys": keys + (("planner.mc_rollouts",) if p.mc_rollouts else ()) + ("planner.horizon",)}


def _memory_bytes() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not offered on this platform
        return None


def check_planner_budget(p: PlannerConfig, sizes: ModelSizes = SHIPPED_SIZES, memory: int | None = None) -> None:
    """Refuse, before any work, a planner whose decisions could not finish or fit in a model of
    ``sizes``: over :data:`DECISION_SECONDS_LIMIT` a decision at the fastest measured step, or a
    batch holding over half of ``memory`` (default: this machine's). The message names the keys
    and the estimate."""
    budget = planner_budget(p, sizes)
    values = " x ".join(f"{key} = {_value_of(p, key)}" for key in budget["keys"])
    seconds = budget["seconds"]
    if seconds > DECISION_SECONDS_LIMIT:
        raise ConfigError(f"{values}: about {budget['model_steps']:.2g} model steps a decision, at least "
                          f"{seconds / 60:.0f} minutes each (limit {DECISION_SECONDS_LIMIT / 60:.0f}); lower "
                          f"{budget['keys'][0]}")
    memory = _memory_bytes() if memory is None else memory
    if memory and budget["bytes"] > memory / 2:
        raise ConfigError(f"{values}: {budget['batch']} plans in one batch hold about {budget['bytes'] / 2**30:.1f} "
                          f"GiB, over half of this machine's {memory / 2**30:.1f} GiB; lower {budget['keys'][0]}")


def _value_of(p: PlannerConfig, dotted: str) -> Any:
    return getattr(p, dotted.split(".")[1])


def check_model_budget(p: PlannerConfig, mdrnn) -> None:
    """:func:`check_planner_budget` at the sizes of the model the planner will plan in."""
    check_planner_budget(p, ModelSizes.of(mdrnn))
