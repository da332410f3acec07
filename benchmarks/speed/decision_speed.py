"""What a decision costs when driving: the shipped planning agent against a PPO checkpoint, in one run.

    python benchmarks/speed/decision_speed.py --ppo runs/ppo/checkpoints/ppo-1000000.zip
    python benchmarks/speed/decision_speed.py --ppo FILE --steps 200 --rounds 3 \\
        --out benchmarks/results/ppo/decision-speed-DATE.json

Both drive the same real track (``--seed``) for ``--steps`` frames, one after the other, in
``--rounds`` interleaved rounds, on one torch thread (as a benchmark worker does), so that the
machine's load falls on both alike. A decision is what each agent computes when it chooses: the
planner's is encoding the frame and planning (``planner.precision`` as ``auto`` picks it here),
PPO's the grayscale stack and its policy's forward pass. They decide on different frames (the
shipped planner every ``action_repeat`` frames where it holds its actions, PPO every
``frame_skip``-th), so the table also gives the ms per real frame (the median decision times the
decisions a frame), and the ratio of both from this one run; each agent first drives a few frames
untimed. ``--model`` drives another world model; ``--out`` writes the rows as JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import numpy as np

from worldplan import pretrained
from worldplan.baselines.ppo_driver import PPOCheckpoint, PPODriver
from worldplan.config import load_config
from worldplan.env import make_env
from worldplan.evaluation.episode import run_episode
from worldplan.executors import limit_threads
from worldplan.files import shown_path
from worldplan.models.world_model import model_files
from worldplan.planning.agent import load_agent
from worldplan.planning.precision import cpu_summary, resolve

WARM_UP = 10  # frames each agent drives untimed first (TorchScript and torch tune their kernels on the first runs)


def drive_ms(env, agent, seed: int, steps: int) -> tuple[list[float], int]:
    """(ms of each decision, frames played) on ``steps`` frames of track ``seed``."""
    result = run_episode(env, agent, seed, max_steps=steps)
    return list(agent.decision_ms), result.steps


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ppo", type=Path, required=True, metavar="FILE", help="a checkpoint of worldplan train-ppo")
    parser.add_argument("--model", type=Path, default=pretrained.FOLDER, metavar="DIR",
                        help="the planning agent's model directory (default: the shipped one, with its rhea.toml)")
    parser.add_argument("--seed", type=int, default=20_000_000, help="the track both drive (not a test track)")
    parser.add_argument("--steps", type=int, default=100, help="real frames each agent drives a round")
    parser.add_argument("--rounds", type=int, default=2, help="interleaved rounds")
    parser.add_argument("--out", type=Path, metavar="FILE", help="write the rows as JSON")
    args = parser.parse_args(argv)
    limit_threads(1)
    files = model_files(args.model)
    cfg = load_config(config_file=files.planner_file("rhea"))
    agents = {"planner": load_agent(files, cfg.planner), "ppo": PPODriver(PPOCheckpoint(args.ppo).read().load())}
    env = make_env(cfg.env)
    for agent in agents.values():
        drive_ms(env, agent, args.seed, WARM_UP)
    timed = {name: {"ms": [], "frames": 0} for name in agents}
    for _ in range(args.rounds):
        for name, agent in agents.items():
            ms, frames = drive_ms(env, agent, args.seed, args.steps)
            timed[name]["ms"] += ms
            timed[name]["frames"] += frames
    env.close()
    rows = {name: {"decisions": len(t["ms"]), "frames": t["frames"],
                   "median_ms_per_decision": float(np.median(t["ms"])),
                   "ms_per_frame": float(np.median(t["ms"]) * len(t["ms"]) / t["frames"])}
            for name, t in timed.items()}
    ratio = rows["planner"]["ms_per_frame"] / rows["ppo"]["ms_per_frame"]
    print(f"{cpu_summary()}, one thread; the planner at {resolve(cfg.planner.precision)}; track {args.seed}, "
          f"{args.rounds} rounds of {args.steps} frames each")
    print(f"  {'agent':<8}{'decisions':>10}{'ms a decision':>15}{'ms a frame':>12}")
    for name, r in rows.items():
        print(f"  {name:<8}{r['decisions']:>10}{r['median_ms_per_decision']:>15.2f}{r['ms_per_frame']:>12.2f}")
    print(f"  the planner costs x{ratio:.1f} PPO's compute a real frame")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"cpu": cpu_summary(), "machine": platform.machine(), "threads": 1,
                                        "precision": resolve(cfg.planner.precision), "model": shown_path(args.model),
                                        "ppo": shown_path(args.ppo), "seed": args.seed, "steps": args.steps,
                                        "rounds": args.rounds, "rows": rows, "planner_over_ppo_per_frame": ratio},
                                       indent=1) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
