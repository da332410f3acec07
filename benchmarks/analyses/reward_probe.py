"""What the world model predicts for a few fixed plans from real states: does it tell gas from
coasting from braking at planning horizons, and why does the planner stop for good?

    python benchmarks/analyses/reward_probe.py                       # the shipped model, expert driving, track 5
    python benchmarks/analyses/reward_probe.py --model DIR --after 5 60 200 --track 5
    python benchmarks/analyses/reward_probe.py --driver rhea --stalled 30 --track 5000 --steps 30 60 120 \
        --strip runs/reward_probe/stall5000.png              # where the tuned RHEA stalls

A driver drives the real track while the model's LSTM follows it (real frames, real actions,
float32): the expert for ``--after`` steps, or the shipped tuned RHEA (int8, as it plans) until
``--stalled`` steps in a row at a speed under 1. From that state each fixed plan (one action
held) is imagined for each of ``--steps`` model steps and its summed predicted reward printed.
``--strip`` writes what the model imagines under each plan (a row each, every tenth frame of
``max(--steps)``, after the VAE's reconstruction of the real frame: what the model sees) above
what the real game shows under the first plan (after the real frame), for the last probe. The
spread (standard deviation) of the green channel ahead of the car, in the real frame and in its
reconstruction, tells whether the VAE keeps the texture (the grass squares) that shows motion.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from worldplan import pretrained
from worldplan.config import load_config
from worldplan.env import make_env
from worldplan.env.privileged import PrivilegedView
from worldplan.models.world_model import WorldModel, model_files
from worldplan.planning.agent import seeded_agent
from worldplan.planning.simulated_env import LatentState, SimulatedEnv
from worldplan.policies import make_policy

PLANS = {"gas 0.3": (0, 0.3, 0), "gas 1": (0, 1, 0), "coast": (0, 0, 0), "brake": (0, 0, 1),
         "left + gas 0.3": (-1, 0.3, 0), "right + gas 0.3": (1, 0.3, 0)}


def imagine(model: SimulatedEnv, start: LatentState, action: tuple, steps: int) -> tuple[float, torch.Tensor]:
    """Hold ``action`` for ``steps`` model steps from ``start``: (summed predicted reward, z (steps, N_z))."""
    imagined = model.imagine(torch.tensor([action], dtype=torch.float32).expand(steps, 3)[None], start)
    return float(imagined.reward.sum()), imagined.z[1:, 0]


def drive_to_probe(env, cfg, model: SimulatedEnv, world: WorldModel, args, after: int | None):
    """Drive the track of ``args.track`` with ``args.driver`` (``expert`` or ``rhea``) until ``after``
    steps, or until ``args.stalled`` steps in a row below speed 1: (frame, model state, step)."""
    view = PrivilegedView(env)
    frame, _ = env.reset(seed=args.track)
    if args.driver == "rhea":
        agent = seeded_agent(world, SimulatedEnv(world.mdrnn, 0.0, cfg.planner.precision), cfg.planner)
        agent.reset()
    else:
        expert = make_policy("expert", cfg, env)
        expert.reset(np.random.default_rng(0))
        h = c = torch.zeros(1, model.mdrnn.hidden)
    still = 0
    for t in range(cfg.env.time_limit):
        if args.driver == "rhea":
            action = agent.act(frame)
            state = agent.state
        else:
            state = LatentState(world.vae.encode_frame(frame), h, c)
            action = expert.act(frame)
            synced = model.observe(state, torch.tensor(action, dtype=torch.float32)[None])
            h, c = synced.h, synced.c
        still = still + 1 if view.car().speed < 1 else 0
        if t == after or (after is None and still == args.stalled):
            return frame, state, t
        frame, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    raise SystemExit(f"track {args.track}: the episode ended before the probe point ({args.driver} driving)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=pretrained.FOLDER, metavar="DIR",
                        help="the model directory (default: the shipped model)")
    parser.add_argument("--track", type=int, default=5)
    parser.add_argument("--driver", choices=("expert", "rhea"), default="expert")
    parser.add_argument("--after", type=int, nargs="+", default=[5, 60, 200], help="probe after these many steps")
    parser.add_argument("--stalled", type=int, default=None,
                        help="instead: probe once the car has stood still (speed < 1) this many steps")
    parser.add_argument("--steps", type=int, nargs="+", default=[10, 30], help="imagined model steps per plan")
    parser.add_argument("--strip", type=Path, default=None, help="PNG of the imagined and real frames")
    args = parser.parse_args()
    if args.stalled is not None and args.stalled < 1:
        parser.error("--stalled must be at least 1")
    torch.set_num_threads(1)
    world = model_files(args.model).load()
    vae, model = world.vae, SimulatedEnv(world.mdrnn, 0.0, "float32")
    cfg = load_config(base_file=pretrained.tuned_planner("rhea"))  # the RHEA's; env and expert are the defaults
    env = make_env(cfg.env)
    for after in [None] if args.stalled is not None else args.after:
        frame, start, t = drive_to_probe(env, cfg, model, world, args, after)
        speed = PrivilegedView(env).car().speed
        print(f"track {args.track}, {args.driver}, step {t} (speed {speed:.1f}, score so far {env.score:.1f}):")
        seen = vae.decode_frames(start.z)[0]
        ahead = frame.shape[0] * 2 // 5  # the top 40% of the frame: what lies ahead, without the car
        print(f"  spread of the green channel ahead of the car: real {frame[:ahead, :, 1].std():.1f}, VAE "
              f"reconstruction {seen[:ahead, :, 1].std():.1f} (reconstruction MSE "
              f"{((frame / 255.0 - seen / 255.0) ** 2).mean():.5f} per pixel)")
        for steps in args.steps:
            row = ", ".join(f"{name} {imagine(model, start, a, steps)[0]:+.1f}" for name, a in PLANS.items())
            print(f"  {steps:3d} imagined steps: {row}")
    if args.strip is not None:
        write_strip(args.strip, env, model, vae, frame, start, max(args.steps))
    env.close()


def write_strip(path: Path, env, model: SimulatedEnv, vae, frame: np.ndarray, start: LatentState, steps: int) -> None:
    """One row per plan of imagined frames, then the real game under the first plan (the env is
    left where the probe stopped it)."""
    every, start_frame = 10, frame
    seen = vae.decode_frames(start.z)
    rows = [np.concatenate([*seen, *vae.decode_frames(imagine(model, start, a, steps)[1][every - 1::every])], axis=1)
            for a in PLANS.values()]
    real = []
    for t in range(steps):
        frame, *_ = env.step(np.array(next(iter(PLANS.values())), dtype=np.float32))
        if t % every == every - 1:
            real.append(frame)
    rows.append(np.concatenate([start_frame, *real], axis=1))
    path.parent.mkdir(parents=True, exist_ok=True)
    image = Image.fromarray(np.concatenate(rows, axis=0))
    image.resize((image.width * 2, image.height * 2), Image.NEAREST).save(path)
    print(f"rows: {', '.join(PLANS)} (imagined), then {next(iter(PLANS))} in the real game; every {every}th frame "
          f"-> {path}")


if __name__ == "__main__":
    main()
