"""MDRNN (thesis 4.4.2): an LSTM over [z_t, a_t] with a mixture-density head over z_{t+1}, a
reward head and a terminal logit.

The reward head learns one of two things (``reward_head``): ``expected``, the step's reward by
MSE (its expectation given the state), or ``tile_event``, the chance that the step reaches a new
tile by binary cross-entropy; the step's expected reward is then that chance times the tile's
reward plus the time penalty (two constants of the training data, kept in the architecture). The
game's rewards are sparse (+1000/N on a tile, -0.1 a frame), and a regression to them learns
the rare tile poorly where the car drives slowly; a classifier of the event keeps its sign right.
The game's -100 for leaving the playfield is no tile event: a tile_event head leaves that cost to
the terminal head (with a value, a planner loses the value past a terminal step).

One set of weights serves training and planning: :meth:`MDRNN.forward` runs the ``nn.LSTM`` over
whole sequences (teacher forcing), :meth:`MDRNN.step` advances one step with the very same LSTM
parameters and arithmetic (keeping an agent in sync with the real game); imagination, one step or
whole plans for any batch of trajectories, lives in
:class:`worldplan.planning.simulated_env.SimulatedEnv`, which reads the same parameters and the
head's layout from :meth:`MDRNN.head_rows`.

An optional value head V(z, h) (``value_hidden`` > 0) estimates the discounted return from a
state on; it is trained after the rest, on the frozen model's states along real episodes
(:mod:`worldplan.training.value`), and lets planners see past their horizon. An optional policy
head pi(z, h) (``policy_hidden`` > 0), fitted the same way to the actions a planner chose along its
own episodes (:mod:`worldplan.training.prior`), gives planners a plan to start from (a policy prior).

An optional ensemble (``ensemble`` = M > 0 members) knows where the model is unsure: M heads on
the LSTM state, one linear layer for all of them, each predicting the step's reward and the next
latent (a point, its mean), fitted after the rest on the frozen model's states with its own
bootstrap draw of the episodes (:mod:`worldplan.training.ensemble`). Where the members disagree,
the model has not seen enough to know; a planner can count that against a plan
(``planner.pessimism``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from worldplan.models.gmm import gmm_nll

ACTION_SIZE = 3


@dataclass
class MDRNNOutput:
    """Predictions for the next step; leading dims (B, T) for sequences, (B,) for one step."""

    mu: torch.Tensor  # (..., K, N_z)
    log_sigma: torch.Tensor  # (..., K, N_z), clamped
    log_pi: torch.Tensor  # (..., K), log-softmax normalised
    reward: torch.Tensor  # (...,) expected reward of the step
    terminal_logit: torch.Tensor  # (...,)
    reward_out: torch.Tensor  # (...,) the reward head's own output: the expected reward, or the tile-event logit


REWARD_HEADS = ("expected", "tile_event")


class MDRNN(nn.Module):
    def __init__(self, n_z: int, hidden: int = 256, gaussians: int = 5, log_sigma_min: float = -6.0,
                 log_sigma_max: float = 2.0, value_hidden: int = 0, reward_head: str = "expected",
                 tile_reward: float = 0.0, step_reward: float = 0.0, policy_hidden: int = 0, ensemble: int = 0):
        super().__init__()
        if reward_head not in REWARD_HEADS:
            raise ValueError(f"reward_head {reward_head!r} is not one of {', '.join(REWARD_HEADS)}")
        self.n_z, self.hidden, self.gaussians = n_z, hidden, gaussians
        self.log_sigma_min, self.log_sigma_max = log_sigma_min, log_sigma_max
        self.reward_head, self.tile_reward, self.step_reward = reward_head, float(tile_reward), float(step_reward)
        self.lstm = nn.LSTM(n_z + ACTION_SIZE, hidden, batch_first=True)
        self.head = nn.Linear(hidden, gaussians * (2 * n_z + 1) + 2)
        self.value_hidden = value_hidden
        self.value_head = (nn.Sequential(nn.Linear(n_z + hidden, value_hidden), nn.ELU(), nn.Linear(value_hidden, 1))
                           if value_hidden else None)
        self.policy_hidden = policy_hidden
        self.policy_head = (nn.Sequential(nn.Linear(n_z + hidden, policy_hidden), nn.ELU(),
                                          nn.Linear(policy_hidden, ACTION_SIZE)) if policy_hidden else None)
        self.ensemble = ensemble
        self.ensemble_head = nn.Linear(hidden, ensemble * (1 + n_z)) if ensemble else None

    def arch(self) -> dict:
        arch = {"n_z": self.n_z, "hidden": self.hidden, "gaussians": self.gaussians,
                "log_sigma_min": self.log_sigma_min, "log_sigma_max": self.log_sigma_max}
        if self.reward_head != "expected":
            arch |= {"reward_head": self.reward_head, "tile_reward": self.tile_reward, "step_reward": self.step_reward}
        arch |= {"value_hidden": self.value_hidden} if self.value_hidden else {}
        arch |= {"ensemble": self.ensemble} if self.ensemble else {}
        return arch | ({"policy_hidden": self.policy_hidden} if self.policy_hidden else {})

    def expected_reward(self, reward_out: torch.Tensor) -> torch.Tensor:
        """The reward head's output (any shape) -> the step's expected reward (same shape)."""
        if self.reward_head == "expected":
            return reward_out
        return torch.sigmoid(reward_out) * self.tile_reward + self.step_reward

    def head_rows(self) -> dict[str, slice]:
        """Where each prediction sits in the head's output: the one layout every reader uses."""
        k, n = self.gaussians, self.n_z
        logits = 2 * k * n
        return {"mu": slice(0, k * n), "log_sigma": slice(k * n, logits), "logits": slice(logits, logits + k),
                "reward": slice(logits + k, logits + k + 1), "terminal": slice(logits + k + 1, logits + k + 2)}

    def _split(self, out: torch.Tensor) -> MDRNNOutput:
        k, n, rows = self.gaussians, self.n_z, self.head_rows()
        lead = out.shape[:-1]
        mu = out[..., rows["mu"]].reshape(*lead, k, n)
        log_sigma = out[..., rows["log_sigma"]].reshape(*lead, k, n)
        log_sigma = log_sigma.clamp(self.log_sigma_min, self.log_sigma_max)
        log_pi = F.log_softmax(out[..., rows["logits"]], dim=-1)
        reward_out = out[..., rows["reward"]][..., 0]
        return MDRNNOutput(mu, log_sigma, log_pi, self.expected_reward(reward_out), out[..., rows["terminal"]][..., 0],
                           reward_out)

    def predict(self, h: torch.Tensor) -> MDRNNOutput:
        """The predictions from LSTM states h (..., hidden) after a step: the next latent's mixture,
        the step's reward and terminal (what :meth:`step` returns for the state it reaches)."""
        return self._split(self.head(h))

    def initial_state(self, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Zero (h, c), each (B, hidden)."""
        zeros = torch.zeros(batch, self.hidden, dtype=self.head.weight.dtype, device=self.head.weight.device)
        return zeros, zeros.clone()

    def forward(self, z: torch.Tensor, actions: torch.Tensor,
                state: tuple[torch.Tensor, torch.Tensor] | None = None) -> tuple[MDRNNOutput, tuple]:
        """Sequences: z (B, T, N_z), actions (B, T, 3) -> predictions for steps 1..T, final (h, c)."""
        if state is not None:
            state = (state[0].unsqueeze(0), state[1].unsqueeze(0))
        out, (h, c) = self.lstm(torch.cat([z, actions], dim=-1), state)
        return self._split(self.head(out)), (h.squeeze(0), c.squeeze(0))

    def step(self, z: torch.Tensor, action: torch.Tensor,
             state: tuple[torch.Tensor, torch.Tensor]) -> tuple[MDRNNOutput, tuple]:
        """One step for a batch with the sequence module's own weights (gate order i, f, g, o):
        z (B, N_z), action (B, 3), (h, c) each (B, hidden). What keeps an agent in sync with the
        real game (``SimulatedEnv.observe``); imagination runs the fast kernel of ``SimulatedEnv``."""
        h, c = self.cell(z, action, state)
        return self.predict(h), (h, c)

    def cell(self, z: torch.Tensor, action: torch.Tensor,
             state: tuple[torch.Tensor, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """The LSTM cell of :meth:`step`: (h, c) after one step, each (B, hidden)."""
        h, c = state
        gates = (F.linear(torch.cat([z, action], dim=-1), self.lstm.weight_ih_l0, self.lstm.bias_ih_l0)
                 + F.linear(h, self.lstm.weight_hh_l0, self.lstm.bias_hh_l0))
        i, f, g, o = gates.chunk(4, dim=-1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        return torch.sigmoid(o) * torch.tanh(c), c

    def follow(self, z: torch.Tensor, actions: torch.Tensor,
               state: tuple[torch.Tensor, torch.Tensor] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The LSTM states along real latents and actions, as an agent in sync with the game has
        them (the cell of :meth:`step`, one step at a time): z (B, >= T, N_z), actions (B, T, 3),
        the state before step 0 (default zero) -> h, c (B, T + 1, hidden), the state before each
        step and, last, after step T - 1. The one home of following a real episode: the agent
        (``SimulatedEnv.observe``, one step a frame), the value, the prior, the probes and
        ``worldplan horizon`` all see these states."""
        h, c = self.initial_state(len(actions)) if state is None else state
        hs, cs = [h], [c]
        for t in range(actions.shape[1]):
            h, c = self.cell(z[:, t], actions[:, t], (h, c))
            hs.append(h)
            cs.append(c)
        return torch.stack(hs, 1), torch.stack(cs, 1)

    def forward_open_loop(self, z: torch.Tensor, actions: torch.Tensor, steps: int,
                          every: int) -> tuple[MDRNNOutput, MDRNNOutput]:
        """Teacher-forced predictions of every step, and open-loop ones as a planner makes them.

        z, actions (B, L, .) -> (the :meth:`forward` predictions (B, L), the open-loop predictions
        (B, S, steps)): from each start s = 0, every, 2 every, ... with s + steps <= L, the LSTM state
        of the teacher-forced pass at s, then ``steps`` steps with the real actions, each fed the
        previous step's likeliest component mean (``SimulatedEnv`` at temperature 0); entry
        [b, i, j] predicts the latent after step s_i + j. The teacher-forced pass runs chunk by chunk
        (one chunk per start), so it yields the start states at no extra cost."""
        batch, length = z.shape[:2]
        if not 1 <= steps <= length:
            raise ValueError(f"open-loop steps ({steps}) must be 1 to the sequence length ({length})")
        inputs = torch.cat([z, actions], dim=-1)
        starts = open_loop_starts(length, steps, every)
        h, c = self.initial_state(batch)
        h, c = h[None], c[None]
        outs, roots = [], []
        for begin in range(0, length, every):
            roots.append((h[0], c[0]))
            out, (h, c) = self.lstm(inputs[:, begin:begin + every], (h, c))
            outs.append(out)
        teacher = self._split(self.head(torch.cat(outs, 1)))
        rows = len(starts) * batch
        h = torch.cat([roots[i][0] for i in range(len(starts))])  # (S B, hidden), start-major
        c = torch.cat([roots[i][1] for i in range(len(starts))])
        step_actions = open_loop_targets(actions, steps, every).transpose(0, 1).reshape(rows, steps, -1)  # (S B, ., 3)
        current = z[:, starts].transpose(0, 1).reshape(rows, -1)
        raw = []
        for j in range(steps):
            h, c = self.cell(current, step_actions[:, j], (h, c))
            out = self.head(h)
            raw.append(out)
            pred = self._split(out)
            best = pred.log_pi.argmax(-1)[:, None, None].expand(-1, 1, self.n_z)
            current = torch.gather(pred.mu, 1, best)[:, 0]
        open_loop = torch.stack(raw, 1).view(len(starts), batch, steps, -1).transpose(0, 1)
        return teacher, self._split(open_loop)

    def with_value_head(self, value_hidden: int) -> MDRNN:
        """A copy of this model with a fresh value head of ``value_hidden`` units (an existing
        one is replaced); the rest of the weights, a policy head included, are shared with this one."""
        model = MDRNN(**(self.arch() | {"value_hidden": value_hidden}))
        model.lstm, model.head, model.policy_head, model.ensemble_head = \
            self.lstm, self.head, self.policy_head, self.ensemble_head
        return model

    def with_policy_head(self, policy_hidden: int) -> MDRNN:
        """A copy of this model with a fresh policy head of ``policy_hidden`` units (an existing
        one is replaced); the rest of the weights, a value head included, are shared with this one."""
        model = MDRNN(**(self.arch() | {"policy_hidden": policy_hidden}))
        model.lstm, model.head, model.value_head, model.ensemble_head = \
            self.lstm, self.head, self.value_head, self.ensemble_head
        return model

    def with_ensemble(self, members: int) -> MDRNN:
        """A copy of this model with a fresh ensemble of ``members`` heads (an existing one is
        replaced); every other weight, value and policy heads included, is shared with this one."""
        model = MDRNN(**(self.arch() | {"ensemble": members}))
        model.lstm, model.head, model.value_head, model.policy_head = \
            self.lstm, self.head, self.value_head, self.policy_head
        return model

    def members(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The ensemble's predictions from LSTM states h (..., hidden) after a step: each member's
        reward of the step (..., M) and next latent (..., M, N_z). Raises ValueError without one."""
        if self.ensemble_head is None:
            raise ValueError("this MDRNN has no ensemble (train one with worldplan train-ensemble)")
        out = self.ensemble_head(h).unflatten(-1, (self.ensemble, 1 + self.n_z))
        return out[..., 0], out[..., 1:]

    def value(self, z: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """V(z, h): z (..., N_z), h (..., hidden) -> (...,) the discounted return expected from
        the state on. Raises ValueError for a model without a value head."""
        if self.value_head is None:
            raise ValueError("this MDRNN has no value head (train one with worldplan train-value)")
        return self.value_head(torch.cat([z, h], -1))[..., 0]

    def policy(self, z: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """pi(z, h): z (..., N_z), h (..., hidden) -> (..., 3) the action (steer in [-1, 1], gas
        and brake in [0, 1]) the planner it was distilled from would choose. Raises ValueError for
        a model without a policy head."""
        if self.policy_head is None:
            raise ValueError("this MDRNN has no policy head (train one with worldplan train-prior)")
        out = self.policy_head(torch.cat([z, h], -1))
        return torch.cat([torch.tanh(out[..., :1]), torch.sigmoid(out[..., 1:])], -1)


def reward_loss(pred: MDRNNOutput, reward: torch.Tensor, reward_head: str = "expected",
                reward_clip: float = 0.0) -> torch.Tensor:
    """The reward head's loss: MSE to the rewards (B, T), clipped above at ``reward_clip`` when it
    is > 0 (the thesis code's +3), or BCE to the tile events (a step whose reward is > 0)."""
    if reward_head == "tile_event":
        return F.binary_cross_entropy_with_logits(pred.reward_out, (reward > 0).float())
    return F.mse_loss(pred.reward, reward.clamp(max=reward_clip) if reward_clip > 0 else reward)


def tile_constants(rewards: torch.Tensor) -> dict[str, float]:
    """{"tile_reward", "step_reward"} of a ``tile_event`` head from training rewards (any shape):
    the time penalty is the commonest reward, a tile's reward the mean excess of the positive ones."""
    values, counts = torch.unique(rewards, return_counts=True)
    step = float(values[counts.argmax()])
    tiles = rewards[rewards > 0]
    return {"step_reward": step, "tile_reward": float(tiles.mean()) - step if len(tiles) else 0.0}


def open_loop_starts(length: int, steps: int, every: int) -> list[int]:
    """The start steps s_i of :meth:`MDRNN.forward_open_loop` in a window of ``length`` steps."""
    return list(range(0, length - steps + 1, every))


def open_loop_targets(x: torch.Tensor, steps: int, every: int) -> torch.Tensor:
    """x (B, L, ...) of every step, gathered as :meth:`MDRNN.forward_open_loop`'s open-loop entries:
    (B, S, steps, ...), entry [b, i, j] = x[b, s_i + j] (the actions it feeds, the targets it is scored on)."""
    starts = torch.tensor(open_loop_starts(x.shape[1], steps, every))
    return x[:, starts[:, None] + torch.arange(steps)[None]]


def mdrnn_loss(pred: MDRNNOutput, z_next: torch.Tensor, reward: torch.Tensor, terminal: torch.Tensor,
               gmm_weight: float = 1.0, reward_weight: float = 1.0, terminal_weight: float = 1.0,
               reward_head: str = "expected", reward_clip: float = 0.0) -> dict:
    """Weighted GMM NLL (per latent dimension) + reward loss (:func:`reward_loss`) + terminal BCE.

    z_next: (B, T, N_z); reward, terminal: (B, T). Returns {"loss", "gmm", "reward", "terminal"}."""
    gmm = gmm_nll(z_next, pred.mu, pred.log_sigma, pred.log_pi)
    reward_part = reward_loss(pred, reward, reward_head, reward_clip)
    terminal_bce = F.binary_cross_entropy_with_logits(pred.terminal_logit, terminal.float())
    loss = gmm_weight * gmm + reward_weight * reward_part + terminal_weight * terminal_bce
    return {"loss": loss, "gmm": gmm, "reward": reward_part, "terminal": terminal_bce}
