"""Collection throughput with 1 and 2 worker processes, and the collector's memory against N.

    python benchmarks/speed/collect_speed.py            # 8 episodes x 400 steps per setting
    python benchmarks/speed/collect_speed.py --episodes 16 --steps 500
    python benchmarks/speed/collect_speed.py --executor ray   # the same on a local Ray cluster (2 CPUs)

Each setting runs ``worldplan collect`` end to end in a fresh process (worker start-up, episode
files written and fsynced, manifest) into a temporary directory. Prints env steps per second for
K=1 and K=2 and their ratio (issue bar: >= 1.5 on a 2-core machine), then the collecting
process's peak memory for N and 4N short episodes (it must not grow with N). With ``--executor
ray`` each run starts a local Ray cluster of 2 CPUs in its process (not counted) and collects on
K actors (their start-up counted).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile

CHILD = """
import json, resource, sys, time
from pathlib import Path
from worldplan.config import load_config
from worldplan.data.collector import collect
cfg = load_config(overrides=sys.argv[2:])
if cfg.executor.name == "ray":
    from worldplan.executors import init_ray
    init_ray(num_cpus=2)
report = collect(cfg, Path(sys.argv[1]), progress=False)
assert report.complete, report.failures
print(json.dumps({"steps": report.steps, "seconds": report.seconds,
                  "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def run(episodes: int, steps: int, workers: int, seed: int, executor: str) -> dict:
    with tempfile.TemporaryDirectory() as out:
        overrides = [f"collect.episodes={episodes}", f"collect.max_steps={steps}", f"collect.workers={workers}",
                     f"collect.seed={seed}", "collect.policy='brownian'", "collect.start='random'",
                     "env.time_limit=100000", f"executor.name='{executor}'"]
        result = subprocess.run([sys.executable, "-c", CHILD, out, *overrides], capture_output=True,
                                text=True, check=True)
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--executor", choices=("local", "ray"), default="local")
    parser.add_argument("--rounds", type=int, default=2, help="runs per worker count, interleaved (1, 2, 2, 1, ...)")
    parser.add_argument("--memory-episodes", type=int, default=10,
                        help="N of the memory check: N and 4N short episodes")
    args = parser.parse_args()
    if min(args.rounds, args.memory_episodes, args.episodes, args.steps) < 1:
        parser.error("--rounds, --memory-episodes, --episodes and --steps must be at least 1")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}; "
          f"executor {args.executor}")
    rates: dict[int, list[float]] = {1: [], 2: []}
    order = [(1, 2) if r % 2 == 0 else (2, 1) for r in range(args.rounds)]
    for workers in (k for pair in order for k in pair):  # interleaved, so drift in machine speed hits both alike
        r = run(args.episodes, args.steps, workers, seed=100, executor=args.executor)
        rates[workers].append(r["steps"] / r["seconds"])
        print(f"K={workers}: {r['steps']} steps in {r['seconds']:.1f} s = {rates[workers][-1]:.0f} env steps/s "
              f"(start-up and writing included)")
    mean = {k: sum(v) / len(v) for k, v in rates.items()}
    print(f"mean env steps/s: K=1 {mean[1]:.0f}, K=2 {mean[2]:.0f}; speed-up K=2 / K=1: {mean[2] / mean[1]:.2f}x")
    n = args.memory_episodes
    small, large = (run(count, 50, 2, seed=200, executor=args.executor) for count in (n, 4 * n))
    print(f"collector peak memory: {small['peak_rss_mib']:.0f} MiB for {n} episodes, "
          f"{large['peak_rss_mib']:.0f} MiB for {4 * n} episodes")


if __name__ == "__main__":
    main()
