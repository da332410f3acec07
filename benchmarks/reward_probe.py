"""What the world model predicts for a few fixed plans from real states: does it tell gas from
coasting from braking at planning horizons?

    python benchmarks/reward_probe.py                       # the shipped model, track 5
    python benchmarks/reward_probe.py --vae V --mdrnn M --after 5 60 200 --track 5

The expert drives the real track for ``--after`` steps while the model's LSTM follows it (real
frames, real actions, float32, as the agent syncs); then each fixed plan (one action held) is
imagined for 10 and 30 steps from that state and its summed predicted reward printed.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from worldplan import pretrained
from worldplan.config import load_config
from worldplan.env import make_env
from worldplan.models.checkpoint import load_world_model
from worldplan.planning.simulated_env import LatentState, SimulatedEnv
from worldplan.policies import make_policy

PLANS = {"gas 0.3": (0, 0.3, 0), "gas 1": (0, 1, 0), "coast": (0, 0, 0), "brake": (0, 0, 1),
         "left + gas 0.3": (-1, 0.3, 0), "right + gas 0.3": (1, 0.3, 0)}


def imagined_return(model: SimulatedEnv, start: LatentState, action: tuple, steps: int) -> float:
    state, total = LatentState(start.z.clone(), start.h.clone(), start.c.clone()), 0.0
    actions = torch.tensor([action], dtype=torch.float32)
    for _ in range(steps):
        state, reward, _ = model.step(actions, state)
        total += float(reward[0])
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vae", default=pretrained.VAE)
    parser.add_argument("--mdrnn", default=pretrained.MDRNN)
    parser.add_argument("--track", type=int, default=5)
    parser.add_argument("--after", type=int, nargs="+", default=[5, 60, 200])
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = load_config()
    vae, mdrnn = load_world_model(args.vae, args.mdrnn)
    model = SimulatedEnv(mdrnn, 0.0, "float32")
    env = make_env(cfg.env)
    for after in args.after:
        expert = make_policy("expert", cfg, env)
        frame, _ = env.reset(seed=args.track)
        expert.reset(np.random.default_rng(0))
        h = c = torch.zeros(1, mdrnn.hidden)
        for _ in range(after):
            action = expert.act(frame)
            synced, _, _ = model.step(torch.tensor(action, dtype=torch.float32)[None],
                                      LatentState(vae.encode_frame(frame), h, c))
            h, c = synced.h, synced.c
            frame, *_ = env.step(action)
        start = LatentState(vae.encode_frame(frame), h, c)
        for steps in (10, 30):
            row = ", ".join(f"{name} {imagined_return(model, start, a, steps):+.1f}" for name, a in PLANS.items())
            print(f"after {after:3d} expert steps, {steps} imagined steps: {row}")
    env.close()


if __name__ == "__main__":
    main()
