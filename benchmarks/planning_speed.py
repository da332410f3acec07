"""Planning speed on this CPU: ms per decision and latent steps per second.

    python benchmarks/planning_speed.py              # thesis setting and pop 16 / 20 generations
    python benchmarks/planning_speed.py --decisions 100

A model of the thesis's size (N_z 64, 512 LSTM units, 5 Gaussians; random weights: speed does
not depend on them) and RHEA with the thesis's best parameters. Each precision of the planning
step is timed in the same run, interleaved, as the median over decisions; the naive row steps
the MDRNN module itself (two matmuls, the full head). Then one agent drives a real track and its
whole-episode wall time is compared with the game alone.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import torch

from worldplan.config import EnvConfig, PlannerConfig
from worldplan.env import make_env
from worldplan.models.mdrnn import MDRNN
from worldplan.models.vae import ConvVAE
from worldplan.planning.agent import Agent
from worldplan.planning.factory import make_planner
from worldplan.planning.simulated_env import PRECISIONS, LatentState, SimulatedEnv


class NaiveModel:
    """The MDRNN's own one-step module as the planning model (the baseline being sped up)."""

    def __init__(self, mdrnn: MDRNN):
        self.mdrnn = mdrnn

    @torch.no_grad()
    def step(self, actions, state):
        pred, (h, c) = self.mdrnn.step(state.z, actions, (state.h, state.c))
        z = pred.mu[torch.arange(len(h)), pred.log_pi.argmax(-1)]
        return LatentState(z, h, c), pred.reward, pred.terminal_logit


def time_decisions(planner, state, decisions: int) -> list[float]:
    out = []
    for _ in range(decisions):
        start = time.perf_counter()
        planner.act(state)
        out.append((time.perf_counter() - start) * 1e3)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decisions", type=int, default=40, help="decisions timed per setting")
    parser.add_argument("--episode-steps", type=int, default=200, help="steps of the agent-vs-env comparison")
    args = parser.parse_args()
    torch.manual_seed(0)
    mdrnn = MDRNN(64, 512, 5).eval()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads")
    state = LatentState(torch.randn(1, 64), *mdrnn.initial_state(1))
    settings = [("thesis best: pop 8, horizon 10, 15 generations", PlannerConfig()),
                ("pop 16, horizon 10, 20 generations", PlannerConfig(population=16, generations=20))]
    models = {"naive": NaiveModel(mdrnn)} | {p: SimulatedEnv(mdrnn, 0.0, p) for p in PRECISIONS}
    print(f"{'setting':<48}{'model step':>12}{'ms/decision p50':>17}{'p95':>8}{'latent steps/s':>16}")
    for label, cfg in settings:
        times: dict[str, list[float]] = {name: [] for name in models}
        planners = {name: make_planner(cfg, model, np.random.default_rng(0)) for name, model in models.items()}
        for planner in planners.values():
            time_decisions(planner, state, 3)  # warm-up
            planner.evaluate.latent_steps = 0
        for _ in range(args.decisions // 5):  # interleaved blocks of 5 decisions
            for name, planner in planners.items():
                times[name] += time_decisions(planner, state, 5)
        for name, planner in planners.items():
            t = np.array(times[name])
            rate = planner.evaluate.latent_steps / (t.sum() / 1e3)  # trajectories x steps per second
            print(f"{label:<48}{name:>12}{np.median(t):>17.1f}{np.percentile(t, 95):>8.1f}{rate:>16.0f}")
    # whole episode: agent (thesis setting, int8) vs the game alone, same steps and actions count
    env = make_env(EnvConfig())
    frame, _ = env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(args.episode_steps):
        env.step(np.array([0.0, 0.2, 0.0]))
    env_alone = time.perf_counter() - start
    agent = Agent(ConvVAE(64).eval(), mdrnn, SimulatedEnv(mdrnn, 0.0, "int8"),
                  make_planner(PlannerConfig(), SimulatedEnv(mdrnn, 0.0, "int8")))
    frame, _ = env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(args.episode_steps):
        frame, *_ = env.step(agent.act(frame))
    with_agent = time.perf_counter() - start
    print(f"{args.episode_steps} real steps: game alone {env_alone:.1f} s, with the RHEA agent (int8) "
          f"{with_agent:.1f} s = {with_agent / env_alone:.1f}x the game alone; agent decision median "
          f"{np.median(agent.decision_ms):.1f} ms")


if __name__ == "__main__":
    main()
