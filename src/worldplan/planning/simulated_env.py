"""The simulated environment (thesis 4.5.1): a stateless, batched step of the learned model.

``SimulatedEnv.step(actions, state) -> state', reward, done`` over B trajectories at once. The
caller holds the state, so any number of plans can start from one ``(z, h, c)``: rollback is
free. For speed the step is the MDRNN's LSTM cell written out with its two input matmuls fused
into one, in float32, bfloat16 or int8 (``precision``), and only the head rows it needs (the
mixture weights, the chosen component's mean, reward, terminal) in float32.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from worldplan.models.mdrnn import MDRNN

PRECISIONS = ("float32", "bfloat16", "int8")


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


def _packed_int8(weight: torch.Tensor, bias: torch.Tensor):
    """An int8 linear (per-output-channel weight scales, dynamic activation quantisation) with
    fbgemm's packed weights; returns x (B, in) float -> (B, out) float."""
    with warnings.catch_warnings():  # torch marks its quantised tensors deprecated; the op is in 2.13
        warnings.simplefilter("ignore")
        scales = (weight.abs().amax(1) / 127).clamp_min(1e-12).double()
        q = torch.quantize_per_channel(weight, scales, torch.zeros(len(weight), dtype=torch.long), 0, torch.qint8)
        packed = torch.ops.quantized.linear_prepack(q, bias)
    return lambda x: torch.ops.quantized.linear_dynamic(x, packed)


def _lstm_linear(weight: torch.Tensor, bias: torch.Tensor, precision: str):
    """x (B, in) float32 -> x @ weight.T + bias (B, out) float32, computed in ``precision``."""
    if precision == "int8":
        return _packed_int8(weight, bias)
    if precision == "bfloat16":
        w, b = weight.bfloat16().contiguous(), bias.bfloat16()
        return lambda x: F.linear(x.bfloat16(), w, b).float()
    w, b = weight.contiguous(), bias.clone()
    return lambda x: F.linear(x, w, b)


class SimulatedEnv:
    """The learned model as an environment for planners; holds no episode state of its own.

    ``precision`` is that of the matmuls, the bulk of the cost: ``float32`` (exact), ``bfloat16``
    (the LSTM's) or ``int8`` (the LSTM's and the head's); gates and cell state stay float32."""

    def __init__(self, mdrnn: MDRNN, temperature: float = 0.0, precision: str = "float32",
                 generator: torch.Generator | None = None):
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        self.mdrnn, self.temperature, self.generator = mdrnn, temperature, generator
        self.n_z, self.k = mdrnn.n_z, mdrnn.gaussians
        self._row_index: dict[int, torch.Tensor] = {}
        lstm, head = mdrnn.lstm, mdrnn.head
        with torch.no_grad():
            # [z, a, h] @ W.T + b: one matmul for both LSTM input paths, gate rows reordered from
            # torch's (i, f, g, o) to (i, f, o, g) so that one sigmoid covers three gates
            hid = mdrnn.hidden
            order = torch.cat([torch.arange(0, 2 * hid), torch.arange(3 * hid, 4 * hid),
                               torch.arange(2 * hid, 3 * hid)])
            weight = torch.cat([lstm.weight_ih_l0, lstm.weight_hh_l0], 1)[order]
            self._lstm = _lstm_linear(weight, (lstm.bias_ih_l0 + lstm.bias_hh_l0)[order], precision)
            k, n = self.k, self.n_z
            w, b = head.weight.detach(), head.bias.detach()
            # head rows used in one matmul: log_pi logits (K), reward, terminal, then mu (K*N)
            rows = torch.cat([torch.arange(2 * k * n, 2 * k * n + k), torch.tensor([len(w) - 2, len(w) - 1]),
                              torch.arange(0, k * n)])
            w_head, b_head = w[rows].contiguous(), b[rows].clone()
            self._head = _packed_int8(w_head, b_head) if precision == "int8" else (
                lambda x, w=w_head, b=b_head: F.linear(x, w, b))
            self.w_sigma, self.b_sigma = w[k * n: 2 * k * n].contiguous(), b[k * n: 2 * k * n].clone()

    def _rows(self, batch: int) -> torch.Tensor:
        if batch not in self._row_index:
            self._row_index[batch] = torch.arange(batch)
        return self._row_index[batch]

    def initial_state(self, z: torch.Tensor) -> LatentState:
        """A fresh state for latent(s) z (B, N_z): zero LSTM state."""
        h, c = self.mdrnn.initial_state(z.shape[0])
        return LatentState(z, h, c)

    @torch.no_grad()
    def advance(self, state: LatentState, actions: torch.Tensor) -> LatentState:
        """The LSTM part of a step only (no prediction): used to keep the agent in sync with the
        real game, where the next z comes from the real frame. Exact float32, like training."""
        _, (h, c) = self.mdrnn.step(state.z, actions, (state.h, state.c))
        return LatentState(state.z, h, c)

    def step(self, actions: torch.Tensor, state: LatentState) -> tuple[LatentState, torch.Tensor, torch.Tensor]:
        """actions (B, 3), state of B rows -> next state, reward (B,), terminal logit (B,).

        Builds no autograd graph (all weights are detached copies), so it needs no ``no_grad``."""
        gates = self._lstm(torch.cat([state.z, actions, state.h], 1))
        hid = state.h.shape[1]
        ifo = torch.sigmoid(gates[:, : 3 * hid])
        c = torch.addcmul(ifo[:, hid: 2 * hid] * state.c, ifo[:, :hid], torch.tanh(gates[:, 3 * hid:]))
        h = ifo[:, 2 * hid:] * torch.tanh(c)
        out = self._head(h)  # (B, K + 2 + K * N_z)
        k = self.k
        logits = out[:, :k]
        mus = out[:, k + 2:].view(-1, k, self.n_z)
        rows = self._rows(len(h))
        if self.temperature <= 0:
            component = logits.argmax(1)
            z = mus[rows, component]
        else:
            probs = torch.softmax(logits / self.temperature, 1)
            component = torch.multinomial(probs, 1, generator=self.generator)[:, 0]
            log_sigmas = F.linear(h, self.w_sigma, self.b_sigma).view(-1, k, self.n_z)
            log_sigma = log_sigmas[rows, component].clamp(self.mdrnn.log_sigma_min, self.mdrnn.log_sigma_max)
            z = mus[rows, component] + torch.randn(mus.shape[::2], generator=self.generator) * log_sigma.exp() \
                * self.temperature ** 0.5
        return LatentState(z, h, c), out[:, k], out[:, k + 1]
