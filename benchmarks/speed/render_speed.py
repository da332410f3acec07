"""The game's steps per second with the stock renderer and the fast one, in one process.

    python benchmarks/speed/render_speed.py                 # 4 rounds x 2 tracks x 300 steps per renderer
    python benchmarks/speed/render_speed.py --rounds 8 --steps 500

One process, one thread: the two renderers take turns (round by round, so drift in the machine's
speed hits both alike) on the same tracks with the same Brownian actions, and every frame of the
fast one is checked equal to the stock one's. Prints the steps per second of each (the zoom
frames of ``reset`` not counted) and their ratio, then the milliseconds of a fast ``reset`` (its 50
zoom frames stepped, only the last drawn) against the same reset drawing every zoom frame.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from worldplan.config import BrownianConfig, load_config  # noqa: E402
from worldplan.env import make_env  # noqa: E402
from worldplan.env.car_racing import NO_OP  # noqa: E402
from worldplan.planning.precision import cpu_summary  # noqa: E402
from worldplan.policies.brownian import BrownianPolicy  # noqa: E402


def drive(env, seed: int, steps: int) -> tuple[np.ndarray, float]:
    """Frames (steps + 1, 96, 96, 3) and the seconds the steps took."""
    policy = BrownianPolicy(BrownianConfig())
    env.reset(seed=seed, options={"start": "random"})
    policy.reset(np.random.default_rng(seed))
    frames = [env.raw_frame.copy()]
    started = time.perf_counter()
    for _ in range(steps):
        env.step(policy.act(frames[-1]))
        frames.append(env.raw_frame.copy())
    return np.stack(frames), time.perf_counter() - started


def reset_ms(env, seeds: range) -> tuple[float, float]:
    """Milliseconds of ``env.reset`` per track, and of the same reset with every zoom frame drawn."""
    game = env.env.unwrapped
    undrawn = drawn = 0.0
    for seed in seeds:
        started = time.perf_counter()
        env.reset(seed=seed)
        undrawn += time.perf_counter() - started
        started = time.perf_counter()
        game.reset(seed=seed)
        for _ in range(env.cfg.zoom_frames):
            last = game.step(NO_OP)[0]
        drawn += time.perf_counter() - started
        if not np.array_equal(env.raw_frame, last):
            raise SystemExit(f"track {seed}: the reset's settled frame differs from the game's with every frame drawn")
    return 1000 * undrawn / len(seeds), 1000 * drawn / len(seeds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--tracks", type=int, default=2)
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"cpu: {cpu_summary()}; {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}; "
          f"one process")
    envs = {}
    for renderer in ("stock", "fast"):
        cfg = load_config()
        cfg.env.renderer, cfg.env.time_limit = renderer, 100_000
        envs[renderer] = make_env(cfg.env)
    seconds = {r: 0.0 for r in envs}
    steps = 0
    for round_ in range(args.rounds):
        for track in range(args.tracks):
            seed = 100 + track
            stock, t_stock = drive(envs["stock"], seed, args.steps)
            fast, t_fast = drive(envs["fast"], seed, args.steps)
            if not np.array_equal(stock, fast):
                raise SystemExit(f"track {seed}: the fast renderer's frames differ from the stock game's")
            seconds["stock"] += t_stock
            seconds["fast"] += t_fast
            steps += args.steps
        print(f"round {round_ + 1}: stock {steps / seconds['stock']:.0f}, fast {steps / seconds['fast']:.0f} steps/s")
    rate = {r: steps / s for r, s in seconds.items()}
    print(f"{steps} steps each, every frame equal: stock {rate['stock']:.0f} steps/s, fast {rate['fast']:.0f} "
          f"steps/s, x{rate['fast'] / rate['stock']:.2f}")
    undrawn, drawn = reset_ms(envs["fast"], range(100, 100 + 2 * args.tracks))
    print(f"reset (fast renderer): {undrawn:.0f} ms with the zoom frames undrawn, {drawn:.0f} ms drawing each one, "
          f"x{drawn / undrawn:.2f}")


if __name__ == "__main__":
    main()
