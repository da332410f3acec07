"""How a driver drives: speed, time on the grass, pedals and steering reversals, per track.

    python benchmarks/analyses/drive_stats.py --seeds 5000 5001 5002          # the shipped tuned RHEA and the expert
    python benchmarks/analyses/drive_stats.py --seeds 0 --steps 300 --drivers rhea
    python benchmarks/analyses/drive_stats.py --set expert.gas=0.3            # the expert with the planners' gas cap
    python benchmarks/analyses/drive_stats.py --drivers rhea --model DIR --out runs/drive_stats-DIR   # another model

Explains a score rather than repeating it: a low score from crawling (low speed, few tiles) looks
different from one from leaving the road (many steps with all four wheels on the grass). The
speed is the car's hull speed as Box2D reports it (the game's own units); "on grass" means no
wheel touches a road tile; "off road at" is the first step of the first 10 steps in a row on the
grass (-1: never); "stopped" is a speed under 1. Each track gets a fresh agent seeded by
``planner.seed``, so a track's row does not depend on the tracks before it. Prints one markdown
row per driver and track, and the means per driver; writes ``--out``/drive_stats.png (speed over
time) and drive_stats.json.
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from worldplan import pretrained
from worldplan.config import load_config
from worldplan.env.car_racing import make_env
from worldplan.evaluation.benchmark import DriveMeter
from worldplan.evaluation.episode import PolicyAgent, run_episode
from worldplan.executors import limit_threads
from worldplan.models.world_model import model_files
from worldplan.planning.agent import seeded_agent
from worldplan.planning.simulated_env import SimulatedEnv
from worldplan.policies import make_policy
from worldplan.training.figures import save_figure


class Recorder(DriveMeter):
    """The benchmark's driving record (``on_step`` of :func:`run_episode`), with the speed trace's
    percentiles and the first step off the road."""

    def first_off_road(self, steps: int = 10) -> int:
        """The first step of the first run of ``steps`` steps with no wheel on the road (-1: none)."""
        run = 0
        for t, grass in enumerate(self.grass):
            run = run + 1 if grass else 0
            if run == steps:
                return t - steps + 1
        return -1

    def stats(self) -> dict:
        speed, meter = np.array(self.speed), super().stats()
        return {"mean_speed": float(speed.mean()), "p90_speed": float(np.percentile(speed, 90)),
                "off_road_at": self.first_off_road(), "stopped_pct": 100.0 * float(np.mean(speed < 1.0)),
                "grass_pct": 100.0 * float(np.mean(self.grass))} | {
                    key: meter[key] for key in ("road_speed", "mean_gas", "brake_pct", "reversals_per_100")}


def _cell(column: str, value: float | None) -> str:
    if value is None:  # the road speed of a drive that never touched the road
        return "-"
    return f"{value:.2f}" if column == "mean_gas" else f"{value:.0f}" if column == "off_road_at" else f"{value:.1f}"


def _mean(values: list) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.mean(known)) if known else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[5000, 5001, 5002],
                        help="track seeds (default: tracks in neither the training data nor the benchmarks)")
    parser.add_argument("--drivers", nargs="+", default=["rhea", "expert"], choices=("rhea", "rmhc", "expert"))
    parser.add_argument("--steps", type=int, default=None, help="default: until the game ends")
    parser.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE")
    parser.add_argument("--model", type=Path, default=pretrained.FOLDER, metavar="DIR",
                        help="the planners' model directory (default: the shipped model)")
    parser.add_argument("--out", type=Path, default=Path("runs/drive_stats"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    limit_threads(1)  # as a benchmark worker plans: one thread (more only contend on a small CPU)
    rows, traces = [], {}
    for driver in args.drivers:
        tuned = pretrained.tuned_planner(driver) if driver != "expert" else None
        cfg = load_config(base_file=tuned, overrides=[*args.overrides] + ([f"planner.name='{driver}'"]
                                                                         if driver != "expert" else []))
        env = make_env(cfg.env)
        if driver != "expert":
            world = model_files(args.model).load()
        for seed in args.seeds:  # a fresh agent per track, as in `worldplan benchmark` and `play`
            agent = (PolicyAgent(make_policy("expert", cfg, env), 0) if driver == "expert" else
                     seeded_agent(world, SimulatedEnv(world.mdrnn, cfg.planner.temperature, cfg.planner.precision),
                                  cfg.planner))
            recorder = Recorder(env)
            result = run_episode(env, agent, seed, args.steps, on_step=recorder)
            rows.append({"driver": driver, "seed": seed, "score": result.score, "steps": result.steps,
                         "tiles": result.tiles_visited, "track_tiles": result.track_tiles} | recorder.stats())
            traces[f"{driver} {seed}"] = recorder.speed
            print(f"{driver} on track {seed}: score {result.score:.1f}, {result.tiles_visited}/{result.track_tiles} "
                  f"tiles, mean speed {rows[-1]['mean_speed']:.1f}, {rows[-1]['grass_pct']:.0f}% on grass", flush=True)
        env.close()
    columns = ["score", "tiles", "mean_speed", "road_speed", "p90_speed", "off_road_at", "stopped_pct", "grass_pct",
               "mean_gas", "brake_pct", "reversals_per_100"]
    print(f"\n{platform.machine()}; steps per track: {args.steps or 'the whole game'}")
    print("| driver | track | " + " | ".join(columns) + " |\n|" + " --- |" * (len(columns) + 2))
    for r in rows:
        print(f"| {r['driver']} | {r['seed']} | " + " | ".join(_cell(c, r[c]) for c in columns) + " |")
    for driver in args.drivers:
        mine = [r for r in rows if r["driver"] == driver]
        print(f"| {driver} | mean | " + " | ".join(_cell(c, _mean([r[c] for r in mine])) for c in columns) + " |")
    (args.out / "drive_stats.json").write_text(json.dumps({"overrides": args.overrides, "rows": rows,
                                                           "speed": traces}, indent=1))
    fig = Figure(figsize=(8, 3.2))
    ax = fig.add_subplot(1, 1, 1)
    for label, speed in traces.items():
        ax.plot(speed, lw=0.8, label=label, ls="--" if label.startswith("expert") else "-")
    ax.set_xlabel("step")
    ax.set_ylabel("car speed")
    ax.legend(fontsize=7, ncol=2)
    save_figure(fig, args.out / "drive_stats.png")
    print(f"wrote {args.out / 'drive_stats.png'}, {args.out / 'drive_stats.json'}")


if __name__ == "__main__":
    main()
