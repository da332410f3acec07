"""Collection policies behind one interface, :class:`~worldplan.policies.base.Policy`.

May import: ``config``, ``env``, ``models``, ``planning`` (the planning agent as a policy).
"""

from __future__ import annotations

from worldplan.config import Config
from worldplan.env.car_racing import CarRacingEnv
from worldplan.policies.base import Policy
from worldplan.policies.brownian import BrownianPolicy
from worldplan.policies.passive import PassivePolicy


def make_policy(name: str, cfg: Config, env: CarRacingEnv) -> Policy:
    """Build the named policy; only the expert drivers are handed the privileged view of ``env``."""
    if name == "brownian":
        return BrownianPolicy(cfg.brownian)
    if name == "passive":
        return PassivePolicy()
    if name in ("expert", "noisy_expert"):
        from worldplan.env.privileged import PrivilegedView
        from worldplan.policies.expert import ExpertDriver

        return ExpertDriver(PrivilegedView(env), cfg.expert, noisy=name == "noisy_expert")
    if name == "agent":
        from worldplan.models.world_model import model_files
        from worldplan.policies.agent import AgentPolicy

        c = cfg.collect
        return AgentPolicy(model_files(c.agent_model), cfg.planner, c.agent_noise, c.agent_excursions,
                           c.agent_excursion_steps)
    raise ValueError(f"unknown policy {name!r}")


__all__ = ["Policy", "make_policy"]
