"""What planners need from a forward model, and what they offer to an agent."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import torch
import torch.nn.functional as F

from worldplan.config import ConfigError, PlannerConfig
from worldplan.planning.operators import decode
from worldplan.planning.simulated_env import LatentState


class State(Protocol):
    """B model states; the planner only copies and indexes them."""

    def __len__(self) -> int: ...

    def repeat(self, batch: int) -> State: ...

    def rows(self, index: torch.Tensor) -> State: ...


class ForwardModel(Protocol):
    """A batched, stateless model: ``SimulatedEnv``, or a toy model in the tests. It may also
    offer ``imagine`` (whole plans at once, see ``SimulatedEnv.imagine``), for planners with
    ``value_weight`` > 0 ``value(states) -> (B,)`` with ``has_value`` true, and for planners with
    ``prior_plans`` > 0 ``policy(states) -> (B, 3)`` actions with ``has_policy`` true."""

    def step(self, actions: torch.Tensor, state: Any) -> tuple[Any, torch.Tensor, torch.Tensor]:
        """actions (B, 3), B states -> next states, reward (B,), terminal logit (B,)."""
        ...


SEEDED = ("rhea", "rmhc")  # the planners whose populations a policy prior seeds


def check_model(cfg: PlannerConfig, model: ForwardModel) -> None:
    """A planner that weighs a value, or seeds its population with a policy prior, needs a model
    that has one (a ConfigError: one line, exit 2)."""
    if cfg.value_weight > 0 and not getattr(model, "has_value", False):
        raise ConfigError(f"planner.value_weight is {cfg.value_weight} but the world model has no value head; "
                         "train one with `worldplan train-value`, or set planner.value_weight = 0")
    ensemble = getattr(model, "has_ensemble", False) and hasattr(model, "imagine")
    for key in ("pessimism", "latent_pessimism"):
        if getattr(cfg, key) > 0 and not ensemble:
            raise ConfigError(f"planner.{key} is {getattr(cfg, key)} but the world model has no ensemble; train one "
                              f"with `worldplan train-ensemble`, or set planner.{key} = 0")
    if cfg.reward_source == "members" and not ensemble:
        raise ConfigError("planner.reward_source is 'members' but the world model has no ensemble; train one with "
                          "`worldplan train-ensemble`, or set planner.reward_source = 'model'")
    if cfg.prior_plans == 0:
        return
    if cfg.name not in SEEDED:
        raise ConfigError(f"planner.prior_plans seeds the populations of {' and '.join(SEEDED)}, not of "
                          f"{cfg.name}; set planner.prior_plans = 0")
    population = 1 if cfg.name == "rmhc" else cfg.population
    if cfg.prior_plans > population:
        raise ConfigError(f"planner.prior_plans is {cfg.prior_plans}, more than the population of {population}")
    if not getattr(model, "has_policy", False):
        raise ConfigError(f"planner.prior_plans is {cfg.prior_plans} but the world model has no policy head; "
                          "train one with `worldplan train-prior`, or set planner.prior_plans = 0")


class Planner(Protocol):
    """``act(state)`` returns the action (3,) to play now; ``last_*`` describe the last decision."""

    last_plan: np.ndarray | None  # (H, 3) the plan whose first action was played
    last_plans: np.ndarray | None  # (P, H, 3) every plan of the final population / sample
    last_fitness: np.ndarray | None  # (P,)
    last_evaluated: np.ndarray | None  # (N, H, 3) every plan scored for the last decision

    def reset(self) -> None: ...

    def act(self, state: Any) -> np.ndarray: ...


class PlannerBase:
    """What the planners share: their config, model and random generator, and the record of the
    last decision (``last_*``, None until one is made)."""

    def __init__(self, cfg: PlannerConfig, model: ForwardModel | None, rng: np.random.Generator):
        self.cfg, self.model, self.rng = cfg, model, rng
        self.reset()

    def reset(self) -> None:
        self.last_plan = self.last_plans = self.last_fitness = self.last_evaluated = None

    def _record(self, genomes: np.ndarray, fitness: np.ndarray, evaluated: np.ndarray | None = None) -> np.ndarray:
        """Keep (P, H, G) genomes sorted by ``fitness`` (P,), the fittest first, as the last
        decision's plans; returns the sorted genomes."""
        order = np.argsort(-fitness, kind="stable")
        plans = decode(genomes[order], self.cfg)
        self.last_plans, self.last_fitness, self.last_plan = plans, fitness[order], plans[0]
        self.last_evaluated = plans if evaluated is None else evaluated
        return genomes[order]


class NonFiniteFitness(ArithmeticError):
    """Plans scored NaN or infinite: the model or the planner's weights give no order to choose by."""


class PlanEvaluator:
    """Scores genomes by the reward the model predicts, all of them as one batch per step.

    With a model that has ``imagine`` (``SimulatedEnv``) and ``cfg.reuse_prefixes``, the states
    along every plan scored since the last :meth:`clear` (from the same start state) are kept: a
    new plan starts from the state where it first differs from the one it shares the longest
    prefix with (a child of crossover or mutation shares its parent's genes up to the first
    change), and a plan already scored costs nothing. At float32 and temperature 0 this changes
    no fitness (with temperature > 0 a shared prefix keeps the noise it was imagined with)."""

    def __init__(self, cfg: PlannerConfig, model: ForwardModel, rng: np.random.Generator):
        check_model(cfg, model)
        self.cfg, self.model, self.rng = cfg, model, rng
        self.genes = 2 if cfg.exclusive_gas_brake else 3
        self.latent_steps = 0  # trajectories x model steps computed, for the speed figures
        self.scored: list[np.ndarray] = []  # genomes scored since the last clear(), for plots
        self.reuse = cfg.reuse_prefixes and hasattr(model, "imagine")
        # the ensemble's rewards and disagreement come from whole imagined plans: a planner that reads them
        # always imagines them
        self.pessimistic = cfg.pessimism > 0 or cfg.latent_pessimism > 0
        self.by_members = cfg.reward_source == "members"
        self._clear_memory(None)

    def clear(self) -> None:
        self.scored = []
        self._clear_memory(None)

    def _clear_memory(self, root: Any) -> None:
        self._root = root  # the start state the memory's plans were imagined from
        self._known: np.ndarray | None = None  # (M, H, G) every genome imagined, batch after batch
        self._entry_ends: list[int] = []  # per scored batch: where its rows end in _known
        self._imagined: list[Any] = []  # per scored batch: Imagined
        self._returns: list[tuple] = []  # per scored batch: return, log chance of no terminal before step t

    def scored_plans(self) -> np.ndarray:
        """(N, H, 3) actions of every plan scored since the last clear()."""
        return decode(np.concatenate(self.scored), self.cfg)

    def actions(self, genomes: np.ndarray) -> np.ndarray:
        """(B, H, G) -> (B, H * action_repeat, 3) actions as played in the model."""
        actions = decode(genomes, self.cfg)
        return np.repeat(actions, self.cfg.action_repeat, axis=-2)

    @torch.no_grad()
    def __call__(self, genomes: np.ndarray, state: Any) -> np.ndarray:
        """(B, H, G) genomes from one state -> fitness (B,): the predicted rewards (discounted
        with ``fitness = "discounted"``), plus with ``value_weight`` w > 0 the value of the state
        where the plan ends, w gamma^T V(s_T), every step weighed by the chance that the model
        predicts no terminal before it; with ``pessimism`` (and ``latent_pessimism``) lambda > 0,
        each step's reward less lambda times the ensemble's disagreement there; with
        ``reward_source = "members"`` each step pays the ensemble members' mean reward instead of
        the reward head's."""
        self.scored.append(genomes)
        actions = torch.from_numpy(self.actions(genomes))
        batch, length = actions.shape[:2]
        if self.reuse or self.pessimistic or self.by_members:
            if not self.reuse:
                self._clear_memory(None)  # each batch imagined whole, as without prefix reuse
            fitness, log_alive, final = self._imagine(genomes, actions, state)
        else:
            s, rewards, terminals = state.repeat(batch), [], []
            for t in range(length):
                s, reward, terminal = self.model.step(actions[:, t], s)
                rewards.append(reward)
                terminals.append(terminal)
            self.latent_steps += batch * length
            nothing_before = torch.zeros(batch)
            returns, log_alive = self._accumulate(torch.stack(rewards), torch.stack(terminals),
                                                  np.zeros(batch, dtype=np.int64), nothing_before, nothing_before)
            fitness, log_alive, final = returns[-1], log_alive[-1], s
        if self.cfg.value_weight > 0:
            fitness = fitness + self.cfg.value_weight * self.cfg.gamma ** length * log_alive.exp() \
                * self.model.value(final)
        if self.cfg.mc_rollouts:
            fitness += self._discounts(length + 1)[-1] * self._monte_carlo(final)
        scores = fitness.double().numpy()
        if not np.isfinite(scores).all():
            raise NonFiniteFitness(f"{int((~np.isfinite(scores)).sum())} of {len(scores)} plans have a fitness that "
                                   f"is not finite (planner.value_weight {self.cfg.value_weight:g}): the model's "
                                   f"predictions overflow, so no plan can be chosen")
        return scores

    def _accumulate(self, rewards: torch.Tensor, terminal_logits: torch.Tensor, first: np.ndarray,
                    before_return: torch.Tensor, before_log_alive: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Rewards and terminal logits (T, B) of steps computed from ``first`` (B,) on, and what
        came before it -> return before each step and log chance of no terminal before it, each
        (T + 1, B). The terminal mask applies only with a value (value_weight > 0)."""
        length, batch = rewards.shape
        weights = self._discounts(length)[:, None].expand(length, batch)
        log_alive = before_log_alive.expand(length + 1, batch).clone()
        if self.cfg.value_weight > 0:
            computed = torch.arange(length)[:, None] >= torch.from_numpy(first)[None]
            survive = torch.where(computed, F.logsigmoid(-terminal_logits), 0.0)
            log_alive[1:] += torch.cumsum(survive, 0)
            weights = weights * log_alive[:-1].exp()
        returns = before_return.expand(length + 1, batch).clone()
        returns[1:] += torch.cumsum(rewards * weights, 0)
        return returns, log_alive

    def _imagine(self, genomes: np.ndarray, actions: torch.Tensor, root: Any) -> tuple[torch.Tensor, torch.Tensor, Any]:
        """Return and log chance of no terminal over the whole plan (B,) and final states of
        ``genomes`` through ``model.imagine``, each plan started after its longest prefix shared
        with a plan in memory."""
        if root is not self._root:
            self._clear_memory(root)
        batch, length = actions.shape[:2]
        shared, entry, row = self._longest_prefixes(genomes)
        first = shared * self.cfg.action_repeat  # model steps whose states are known
        order = np.argsort(first, kind="stable")
        first, entry, row = first[order], entry[order], row[order]
        starts, before_return, before_log_alive = self._states_at(first, entry, row, batch)
        imagined = self.model.imagine(actions[order], root, first, starts)
        self.latent_steps += int((length - first).sum())
        rewards = imagined.member_reward if self.by_members else imagined.reward
        if self.pessimistic:  # each step pays for what the ensemble does not agree on
            rewards = rewards - self.cfg.pessimism * imagined.disagreement \
                - self.cfg.latent_pessimism * imagined.latent_disagreement
        returns, log_alive = self._accumulate(rewards, imagined.terminal_logit, first, before_return,
                                              before_log_alive)
        self._known = genomes[order] if self._known is None else np.concatenate([self._known, genomes[order]])
        self._entry_ends.append(len(self._known))
        self._imagined.append(imagined)
        self._returns.append((returns, log_alive))
        unsort = torch.from_numpy(np.argsort(order))
        return returns[-1, unsort], log_alive[-1, unsort], imagined.final().rows(unsort)

    def _longest_prefixes(self, genomes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For each genome: genes shared with the plan in memory of the longest common prefix,
        and that plan's (batch entry, row); (0, -1, -1) when memory is empty."""
        batch = len(genomes)
        if self._known is None:
            return np.zeros(batch, dtype=np.int64), np.full(batch, -1), np.full(batch, -1)
        same = (genomes[:, None] == self._known[None]).all(-1)  # (B, M, H)
        prefix = np.cumprod(same, axis=2).sum(2)  # (B, M) genes shared from the start
        best = prefix.argmax(1)
        ends = np.array(self._entry_ends)
        entry = np.searchsorted(ends, best, side="right")
        row = best - np.concatenate([[0], ends])[entry]
        return prefix[np.arange(batch), best].astype(np.int64), entry, row

    def _states_at(self, first: np.ndarray, entry: np.ndarray, row: np.ndarray,
                   batch: int) -> tuple[Any, torch.Tensor, torch.Tensor]:
        """The remembered states at model step ``first`` of each plan's prefix source, with the
        return and the log chance of no terminal before it (B,); rows with ``first == 0`` start
        from the root."""
        before_return, before_log_alive = torch.zeros(batch), torch.zeros(batch)
        if not self._imagined:
            return None, before_return, before_log_alive
        some = self._imagined[0]
        z, h, c = (torch.empty(batch, x.shape[-1]) for x in (some.z, some.h, some.c))
        for e in np.unique(entry[first > 0]):
            mine = np.flatnonzero((entry == e) & (first > 0))
            at, rows = torch.from_numpy(first[mine]), torch.from_numpy(row[mine])
            source, (returns, log_alive) = self._imagined[e], self._returns[e]
            z[mine], h[mine], c[mine] = source.z[at, rows], source.h[at, rows], source.c[at, rows]
            before_return[mine], before_log_alive[mine] = returns[at, rows], log_alive[at, rows]
        return LatentState(z, h, c), before_return, before_log_alive

    def _discounts(self, length: int) -> torch.Tensor:
        """(length,) weights of the steps' rewards: ones, or gamma^t for discounted fitness."""
        gamma = self.cfg.gamma if self.cfg.fitness == "discounted" else 1.0
        return gamma ** torch.arange(length, dtype=torch.float32)

    def _monte_carlo(self, final: Any) -> torch.Tensor:
        """Mean return of ``mc_rollouts`` random continuations of ``mc_length`` steps per plan."""
        batch, m = len(final), self.cfg.mc_rollouts
        s = final.rows(torch.arange(batch).repeat_interleave(m))
        genomes = self.rng.uniform(-1, 1, (batch * m, self.cfg.mc_length, self.genes))
        actions = torch.from_numpy(self.actions(genomes))
        rewards = []
        for t in range(actions.shape[1]):
            s, reward, _ = self.model.step(actions[:, t], s)
            rewards.append(reward)
        self.latent_steps += batch * m * actions.shape[1]
        return (torch.stack(rewards, 1) @ self._discounts(actions.shape[1])).view(batch, m).mean(1)
