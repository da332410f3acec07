"""The simulated environment (thesis 4.5.1): the learned model as a stateless, batched game.

The one home of imagination: ``SimulatedEnv.imagine`` for whole plans (next z, reward, terminal;
``value`` where they end, ``policy``), ``SimulatedEnv.step(actions, state) -> state', reward, terminal`` for
one step, ``SimulatedEnv.observe`` to advance with real latents. The caller holds the state, so any
number of plans can start from one ``(z, h, c)``: rollback is free. For speed the LSTM cell is
written out with its two input matmuls fused into one over [z, a, h] and the gates reordered so
that one sigmoid covers three of them, in float32, bfloat16 or int8 (``precision``; ``auto``: what
this CPU does fast and faithfully, see :mod:`worldplan.planning.precision`), and only the head
rows planning needs (mixture weights, means, reward, terminal) are computed. ``imagine`` writes
every step into preallocated buffers, lets each plan start where its own computation begins
(plans that share a prefix with one already imagined skip it), and computes the first step's
product with a shared start state once for all plans: only the action columns differ.
"""

# TorchScript compiles the kernels below and reads typing.List / Optional, not list / X | None
# ruff: noqa: UP006, UP045

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import List, Optional  # noqa: UP035

import numpy as np
import torch

from worldplan.models.mdrnn import MDRNN
from worldplan.planning.precision import PRECISIONS, int8_reduce_range, resolve

__all__ = ["PRECISIONS", "Imagined", "LatentState", "SimulatedEnv"]


@dataclass
class LatentState:
    """B model states: latent z (B, N_z) and LSTM state h, c (B, hidden)."""

    z: torch.Tensor
    h: torch.Tensor
    c: torch.Tensor

    def __len__(self) -> int:
        return self.z.shape[0]

    def repeat(self, batch: int) -> LatentState:
        """One state (B = 1) copied to ``batch`` rows."""
        return LatentState(self.z.expand(batch, -1), self.h.expand(batch, -1), self.c.expand(batch, -1))

    def rows(self, index: torch.Tensor) -> LatentState:
        return LatentState(self.z[index], self.h[index], self.c[index])


@dataclass
class Imagined:
    """N imagined trajectories of T steps (``SimulatedEnv.imagine``). Row i is computed from step
    ``first[i]`` on; before it its states are those it was started from (at ``first[i]``) or
    unset, its rewards zero."""

    z: torch.Tensor  # (T + 1, N, N_z): z[t] is the latent before step t
    h: torch.Tensor  # (T + 1, N, hidden)
    c: torch.Tensor  # (T + 1, N, hidden)
    reward: torch.Tensor  # (T, N) predicted reward of step t
    terminal_logit: torch.Tensor  # (T, N)
    first: np.ndarray  # (N,) int, ascending
    disagreement: torch.Tensor  # (T, N) the ensemble members' spread on step t's reward (0 without an ensemble)
    latent_disagreement: torch.Tensor  # (T, N) their spread on the next latent (RMS over its dimensions)
    member_reward: torch.Tensor  # (T, N) the members' mean reward of step t (the model's own without an ensemble)

    def final(self) -> LatentState:
        """The N states after the last step."""
        return LatentState(self.z[-1], self.h[-1], self.c[-1])

    def terminal_prob(self) -> torch.Tensor:
        """(T, N) the chance the model gives that the game ends at each step."""
        return torch.sigmoid(self.terminal_logit)


def _packed_int8(weight: torch.Tensor, bias: torch.Tensor):
    """fbgemm's packed int8 weights (per-output-channel scales) for dynamic-quantised products."""
    with warnings.catch_warnings():  # torch marks its quantised tensors deprecated; the op is in 2.13
        warnings.simplefilter("ignore")
        scales = (weight.abs().amax(1) / 127).clamp_min(1e-12).double()
        q = torch.quantize_per_channel(weight, scales, torch.zeros(len(weight), dtype=torch.long), 0, torch.qint8)
        return torch.ops.quantized.linear_prepack(q, bias)


class _Linear:
    """x @ weight.T + bias in one precision: the arguments of :func:`_matmul`. At int8 the
    activations are quantised to 7 bits where the CPU lacks VNNI (:func:`int8_reduce_range`)."""

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor, precision: str):
        self.bias = bias.clone()
        self.reduce_range = precision == "int8" and int8_reduce_range()
        self.packed = _packed_int8(weight, bias) if precision == "int8" else None
        dtype = torch.bfloat16 if precision == "bfloat16" else torch.float32
        self.weight_t = None if precision == "int8" else weight.t().contiguous().to(dtype)

    def args(self) -> tuple:
        return self.packed, self.weight_t, self.bias, self.reduce_range


def _matmul(x: torch.Tensor, packed: Optional[torch.classes.quantized.LinearPackedParamsBase],
            weight_t: Optional[torch.Tensor], bias: torch.Tensor, reduce_range: bool) -> torch.Tensor:
    """x (B, in) float32 -> (B, out) float32: int8 with dynamic activation scales (7-bit with
    ``reduce_range``), bfloat16 or float32."""
    if packed is not None:
        return torch.ops.quantized.linear_dynamic(x, packed, reduce_range)
    assert weight_t is not None
    if weight_t.dtype == torch.bfloat16:
        return torch.mm(x.to(torch.bfloat16), weight_t).to(torch.float32) + bias
    return torch.addmm(bias, x, weight_t)


def _imagine_steps(x: torch.Tensor, c: torch.Tensor, heads: torch.Tensor, active: List[int], begin: int,
                   lstm_packed: Optional[torch.classes.quantized.LinearPackedParamsBase],
                   lstm_weight_t: Optional[torch.Tensor], lstm_bias: torch.Tensor, lstm_reduce_range: bool,
                   head_packed: Optional[torch.classes.quantized.LinearPackedParamsBase],
                   head_weight_t: Optional[torch.Tensor], head_bias: torch.Tensor, head_reduce_range: bool,
                   shared_gates: Optional[torch.Tensor], c_root: torch.Tensor, action_weight_t: torch.Tensor,
                   gumbel: Optional[torch.Tensor], noise: Optional[torch.Tensor], sigma_weight_t: torch.Tensor,
                   sigma_bias: torch.Tensor, temperature: float, log_sigma_min: float, log_sigma_max: float,
                   n_z: int, k: int, members: int, member_width: int, mixture_mean: bool) -> None:
    """Model steps ``begin`` .. len(active) - 1, in place. At step t the first ``active[t]`` rows
    advance: x[t] = [z, a, h] (T + 1, N, N_z + 3 + hidden) and c[t] (T + 1, N, hidden) give the
    gates (torch's i, f, g, o reordered to i, f, o, g), then c[t + 1], h (into x[t + 1]), the head
    rows [logits (K), reward, terminal, means (K N_z)], the next z into x[t + 1] and (reward,
    terminal logit) into heads[t] (T, N, 2; with ``members`` M > 0 ensemble members, whose rows [reward,
    latent (N_z)] x M follow in the same product, (T, N, 5): their spread on the reward and on the
    latent (RMS over dimensions), and their mean reward, after those two; with ``member_width`` 1 the
    members' rows are their rewards alone and the latent's spread stays 0). At step 0 with
    ``shared_gates`` (1, 4 hidden), the
    product of the one start state, only the action columns are multiplied. With ``gumbel``
    (T, N, K) and ``noise`` (T, N, N_z) the component and z are sampled at ``temperature``
    (Gumbel-max: the same law as sampling softmax(logits / temperature)); else the likeliest
    component's mean, or with ``mixture_mean`` the mixture's mean (the components' means weighed by
    softmax(logits))."""
    hid = c.shape[2]
    for t in range(begin, len(active)):
        n = active[t]
        if t == 0 and shared_gates is not None:
            gates = torch.addmm(shared_gates, x[0, :n, n_z: n_z + 3], action_weight_t)
            c_prev = c_root
        else:
            gates = _matmul(x[t, :n], lstm_packed, lstm_weight_t, lstm_bias, lstm_reduce_range)
            c_prev = c[t, :n]
        ifo = gates[:, : 3 * hid].sigmoid_()
        g = gates[:, 3 * hid:].tanh_()
        c_next = c[t + 1, :n]
        torch.mul(ifo[:, hid: 2 * hid], c_prev, out=c_next)
        c_next.addcmul_(ifo[:, :hid], g)
        h = ifo[:, 2 * hid:] * torch.tanh(c_next)
        x[t + 1, :n, n_z + 3:] = h
        out = _matmul(h, head_packed, head_weight_t, head_bias, head_reduce_range)
        logits = out[:, :k]
        if gumbel is not None:
            logits = logits / temperature + gumbel[t, :n]
        means = out[:, k + 2: k + 2 + k * n_z].reshape(-1, k, n_z)
        index = logits.argmax(1).view(-1, 1, 1).expand(-1, 1, n_z)
        if mixture_mean:
            z = torch.bmm(torch.softmax(logits, 1).unsqueeze(1), means).squeeze(1)
        else:
            z = torch.gather(means, 1, index).squeeze(1)
        if noise is not None:
            log_sigmas = torch.addmm(sigma_bias, h, sigma_weight_t).view(-1, k, n_z)
            log_sigma = torch.gather(log_sigmas, 1, index).squeeze(1).clamp(log_sigma_min, log_sigma_max)
            z = z + noise[t, :n] * log_sigma.exp() * temperature ** 0.5
        x[t + 1, :n, :n_z] = z
        heads[t, :n, :2] = out[:, k: k + 2]
        if members > 0:
            guesses = out[:, k + 2 + k * n_z:].reshape(-1, members, member_width)
            heads[t, :n, 2] = guesses[:, :, 0].var(1, unbiased=False).sqrt()
            if member_width > 1:
                heads[t, :n, 3] = guesses[:, :, 1:].var(1, unbiased=False).mean(1).sqrt()
            heads[t, :n, 4] = guesses[:, :, 0].mean(1)


with warnings.catch_warnings():  # TorchScript is deprecated in favour of torch.compile, which needs a
    warnings.simplefilter("ignore")  # C++ toolchain at run time; it runs the step loop 1.6x faster than Python
    _matmul = torch.jit.script(_matmul)
    _imagine_steps = torch.jit.script(_imagine_steps)


class MDRNNHeads:
    """The optional heads of a planning model over ``self.mdrnn``: whether it has a value head,
    and V; whether it has a policy head, and pi."""

    mdrnn: MDRNN

    @property
    def has_value(self) -> bool:
        return self.mdrnn.value_head is not None

    @torch.no_grad()
    def value(self, state: LatentState) -> torch.Tensor:
        """V(z, h) of B states -> (B,), float32: the discounted return the model expects from each."""
        return self.mdrnn.value(state.z, state.h)

    @property
    def has_ensemble(self) -> bool:
        return self.mdrnn.ensemble_head is not None

    @property
    def has_policy(self) -> bool:
        return self.mdrnn.policy_head is not None

    @torch.no_grad()
    def policy(self, state: LatentState) -> torch.Tensor:
        """pi(z, h) of B states -> (B, 3) float32 actions: what the distilled planner would play."""
        return self.mdrnn.policy(state.z, state.h)


class SimulatedEnv(MDRNNHeads):
    """The learned model as an environment for planners; holds no episode state of its own.

    ``precision`` is that of the matmuls, the bulk of the cost (the LSTM's, and the head's at
    int8); gates and cell state stay float32. With an ensemble and ``member_latents`` False, the
    members' latents are not computed (``Imagined.latent_disagreement`` stays 0). At temperature 0
    the next z is the likeliest component's mean, or the mixture's mean with ``latent`` "mean"."""

    def __init__(self, mdrnn: MDRNN, temperature: float = 0.0, precision: str = "float32",
                 generator: torch.Generator | None = None, member_latents: bool = True, latent: str = "likeliest"):
        if latent not in ("likeliest", "mean"):
            raise ValueError(f"latent is {latent!r}: 'likeliest' or 'mean'")
        if latent == "mean" and temperature > 0:
            raise ValueError(f"the mixture's mean is imagined at temperature 0, not {temperature}: sampling draws a "
                             f"component")
        self.precision = resolve(precision)
        self.mdrnn, self.temperature, self.generator = mdrnn, temperature, generator
        self.latent = latent
        self.n_z, self.k, self.hidden = mdrnn.n_z, mdrnn.gaussians, mdrnn.hidden
        lstm, head = mdrnn.lstm, mdrnn.head
        with torch.no_grad():
            # gate rows reordered from torch's (i, f, g, o) to (i, f, o, g): one sigmoid for three
            hid = self.hidden
            order = torch.cat([torch.arange(0, 2 * hid), torch.arange(3 * hid, 4 * hid),
                               torch.arange(2 * hid, 3 * hid)])
            weight = torch.cat([lstm.weight_ih_l0, lstm.weight_hh_l0], 1).detach()[order]  # (4 hid, N_z + 3 + hid)
            self._lstm = _Linear(weight, (lstm.bias_ih_l0 + lstm.bias_hh_l0).detach()[order], self.precision)
            self._action_weight_t = weight[:, self.n_z: self.n_z + 3].t().contiguous()  # (3, 4 hid), float32
            w, b = head.weight.detach(), head.bias.detach()
            layout = {name: torch.arange(len(w))[part] for name, part in mdrnn.head_rows().items()}
            # the head rows planning reads, in one matmul: mixture logits (K), reward, terminal, means (K N_z),
            # and the ensemble's members, [reward, latent (N_z)] each
            rows = torch.cat([layout["logits"], layout["reward"], layout["terminal"], layout["mu"]])
            head_w, head_b = w[rows], b[rows]
            self.members = mdrnn.ensemble
            # each member's rows [reward, latent (N_z)]; without member_latents only the rewards: a planner that
            # counts no latent spread pays for M rows, not M (1 + N_z)
            self.member_width = 1 + self.n_z if member_latents else 1
            if self.members:
                ensemble_w, ensemble_b = mdrnn.ensemble_head.weight.detach(), mdrnn.ensemble_head.bias.detach()
                if not member_latents:
                    kept = torch.arange(self.members) * (1 + self.n_z)
                    ensemble_w, ensemble_b = ensemble_w[kept], ensemble_b[kept]
                head_w = torch.cat([head_w, ensemble_w])
                head_b = torch.cat([head_b, ensemble_b])
            self._head = _Linear(head_w, head_b, "int8" if self.precision == "int8" else "float32")
            self._sigma_weight_t = w[layout["log_sigma"]].t().contiguous()
            self._sigma_bias = b[layout["log_sigma"]].clone()

    def initial_state(self, z: torch.Tensor) -> LatentState:
        """A fresh state for latent(s) z (B, N_z): zero LSTM state."""
        h, c = self.mdrnn.initial_state(z.shape[0])
        return LatentState(z, h, c)

    @torch.no_grad()
    def observe(self, state: LatentState, actions: torch.Tensor) -> LatentState:
        """The LSTM part of a step with real latents: state (B rows, z the latent of the real
        frame just seen), actions (B, 3) -> the state after it, z unchanged (the next z comes from
        the next real frame). Exact float32 with the training module's arithmetic
        (``MDRNN.step``), whatever ``precision``: the agent stays in sync with the game."""
        _, (h, c) = self.mdrnn.step(state.z, actions, (state.h, state.c))
        return LatentState(state.z, h, c)

    def _buffers(self, batch: int, length: int, actions: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """x (T + 1, B, N_z + 3 + hidden) with the actions (B, T, 3) in place, c (T + 1, B, hidden),
        heads (T, B, 2) zeros ((T, B, 5) with an ensemble: its spreads on the reward and the latent, and its
        mean reward, too)."""
        x = torch.empty(length + 1, batch, self.n_z + 3 + self.hidden)
        x[:length, :, self.n_z: self.n_z + 3] = actions.transpose(0, 1)
        return x, torch.empty(length + 1, batch, self.hidden), torch.zeros(length, batch, 5 if self.members else 2)

    def _run(self, x, c, heads, active: list[int], begin: int, shared_gates: torch.Tensor | None,
             c_root: torch.Tensor) -> None:
        """Steps ``begin`` .. T - 1 of :func:`_imagine_steps`, with this model's weights and noise."""
        gumbel = noise = None
        if self.temperature > 0:
            length, batch = heads.shape[:2]
            uniform = torch.rand(length, batch, self.k, generator=self.generator).clamp_(1e-20, 1.0)
            gumbel = -torch.log(-torch.log(uniform))
            noise = torch.randn(length, batch, self.n_z, generator=self.generator)
        _imagine_steps(x, c, heads, active, begin, *self._lstm.args(), *self._head.args(), shared_gates, c_root,
                       self._action_weight_t, gumbel, noise, self._sigma_weight_t, self._sigma_bias,
                       float(self.temperature), self.mdrnn.log_sigma_min, self.mdrnn.log_sigma_max, self.n_z, self.k,
                       self.members, self.member_width, self.latent == "mean")

    def step(self, actions: torch.Tensor, state: LatentState) -> tuple[LatentState, torch.Tensor, torch.Tensor]:
        """actions (B, 3), state of B rows -> next state, reward (B,), terminal logit (B,).

        Builds no autograd graph (all weights are detached copies), so it needs no ``no_grad``."""
        batch, n_z = len(state), self.n_z
        x, c, heads = self._buffers(batch, 1, actions[:, None])
        x[0, :, :n_z], x[0, :, n_z + 3:], c[0] = state.z, state.h, state.c
        self._run(x, c, heads, [batch], 0, None, c[0])
        return LatentState(x[1, :, :n_z], x[1, :, n_z + 3:], c[1]), self.mdrnn.expected_reward(heads[0, :, 0]), \
            heads[0, :, 1]

    @torch.no_grad()
    def imagine(self, actions: torch.Tensor, root: LatentState, first: np.ndarray | None = None,
                starts: LatentState | None = None) -> Imagined:
        """Imagine N plans of T steps, actions (N, T, 3), from ``root``: one state all plans share
        (then its product with [z, h] at the first step is computed once), or N states.

        Row i is computed from model step ``first[i]`` on (ascending; default all 0): from
        ``root`` when it is 0, else from row i of ``starts``, its state at that step (any rows of
        ``starts`` whose ``first`` is 0 are ignored). ``first[i] == T`` leaves the row as given."""
        batch, length = actions.shape[:2]
        first = np.zeros(batch, dtype=np.int64) if first is None else np.asarray(first, dtype=np.int64)
        n_z = self.n_z
        x, c, heads = self._buffers(batch, length, actions)
        z, h = x[:, :, :n_z], x[:, :, n_z + 3:]
        from_root = int(np.searchsorted(first, 0, side="right"))
        z[0, :from_root], h[0, :from_root], c[0, :from_root] = root.z, root.h, root.c
        if from_root < batch:
            rows = torch.arange(from_root, batch)
            at = torch.from_numpy(first[from_root:])
            z[at, rows], h[at, rows], c[at, rows] = starts.z[from_root:], starts.h[from_root:], starts.c[from_root:]
        active = np.searchsorted(first, np.arange(length), side="right").tolist()  # rows computed at step t
        shared = None
        if from_root and len(root) == 1:  # every plan shares [z, 0, h] @ W of step 0; only the actions differ
            shared = _matmul(torch.cat([root.z, torch.zeros(1, 3), root.h], 1), *self._lstm.args())
        self._run(x, c, heads, active, int(first[0]) if batch else length, shared, root.c if shared is not None
                  else c[0])
        reward = heads[..., 0]
        if self.mdrnn.reward_head != "expected":  # steps before a row's first stay 0, as the planners expect
            computed = torch.arange(length)[:, None] >= torch.from_numpy(first)[None]
            reward = torch.where(computed, self.mdrnn.expected_reward(reward), 0.0)
        if self.members:
            spreads = (heads[..., 2], heads[..., 3], heads[..., 4])  # rows not computed stay 0, as buffered
        else:
            spreads = (torch.zeros_like(reward), torch.zeros_like(reward), reward)
        return Imagined(z, h, c, reward, heads[..., 1], first, *spreads)
