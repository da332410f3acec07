"""Why does the planner drive the wrong way round? Replay one benchmark trial and log each step.

    python benchmarks/analyses/wrong_way.py --seed 8000 --model benchmarks/models/road8 \
        --config src/worldplan/pretrained/rhea.toml --out benchmarks/results/road8/wrong_way-8000.json \
        --plot docs/img/wrong_way_8000.png

A benchmark trial of track ``first_seed + i`` plans with ``planner.seed + i``; ``--trial i``
gives that index (default: ``seed - 8000``, the selection tracks), so the replay drives the
trial's episode again (float32 planning reproduces it exactly; the score is checked against
``--record`` when given). Logged per step, from the simulator for measuring only (the agent
never sees it): the angle to the road, the wheels on the grass, the speed, the tiles driven; and
from the agent's model: V(z, h) of the state it plans from, the fitness of the plan it played
(predicted rewards + w gamma^T V at the plan's end), and the fitness of three fixed probe plans
from the same state (full lock left, full lock right and straight, each at half the gas cap), the
predicted rewards apart from the value term.

Reported: each wrong-way stretch (at least ``--min-steps`` road steps heading more than 90
degrees against the track), what the car did in the ``--before`` steps before it turned (wheels
on the grass, speed, yaw rate), and the model's numbers on the road the right way against the
wrong way at matched speeds.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from worldplan import pretrained
from worldplan.config import load_config
from worldplan.env import make_env
from worldplan.env.privileged import PROBE_LABELS, DriveLabels, PrivilegedView, wrong_way
from worldplan.evaluation.episode import run_episode
from worldplan.evaluation.records import load_run
from worldplan.executors import limit_threads
from worldplan.models.world_model import model_files
from worldplan.planning.agent import load_agent
from worldplan.planning.base import PlanEvaluator
from worldplan.planning.precision import resolve

PROBES = {"left": -1.0, "right": 1.0, "straight": 0.0}  # steer of every gene; the game's -1 is full left


def probe_genomes(horizon: int) -> np.ndarray:
    """(3, H, 2) exclusive-pedal genomes: full lock left, right and straight at half the gas cap."""
    genomes = np.zeros((len(PROBES), horizon, 2))
    genomes[:, :, 0] = np.array(list(PROBES.values()))[:, None]
    genomes[:, :, 1] = 0.5
    return genomes


def stretches(mask: np.ndarray, min_steps: int) -> list[tuple[int, int]]:
    """(start, end) of the runs of ``mask`` at least ``min_steps`` long, end exclusive."""
    runs, start = [], None
    for t, on in enumerate(np.append(mask, False)):
        if on and start is None:
            start = t
        elif not on and start is not None:
            if t - start >= min_steps:
                runs.append((start, t))
            start = None
    return runs


def replay(config: Path, overrides: list[str], model: Path, seed: int, trial: int, steps: int | None = None) -> dict:
    """Drive track ``seed`` as benchmark trial ``trial`` did with the model in the directory ``model``,
    logging every step (see the module doc)."""
    cfg = load_config(config_file=config, overrides=overrides)
    planner_cfg = replace(cfg.planner, seed=cfg.planner.seed + trial)
    if not planner_cfg.exclusive_gas_brake:
        raise SystemExit("the probe plans are written for planner.exclusive_gas_brake = true")
    agent = load_agent(model_files(model), planner_cfg)
    rewards_only = PlanEvaluator(replace(planner_cfg, value_weight=0.0, reuse_prefixes=False), agent.model,
                                 np.random.default_rng(0))
    with_value = PlanEvaluator(replace(planner_cfg, reuse_prefixes=False), agent.model, np.random.default_rng(0))
    probes = probe_genomes(planner_cfg.horizon)
    env = make_env(cfg.env)
    view = PrivilegedView(env)
    labels = DriveLabels(view)
    log: dict[str, list] = {k: [] for k in (*PROBE_LABELS, "yaw_rate", "tiles", "value", "played_fitness",
                                            "probe_fitness", "probe_rewards", "action")}

    def on_step(t: int, frame: np.ndarray, action: np.ndarray) -> None:
        if t == 0:
            labels.reset()
        for name, x in zip(PROBE_LABELS, labels(), strict=True):
            log[name].append(round(float(x), 4))
        log["yaw_rate"].append(round(view.car().angular_velocity, 4))
        log["tiles"].append(env.tiles[0])
        state = agent.planned_from
        log["value"].append(round(float(agent.model.value(state)[0]), 3) if agent.model.has_value else None)
        log["played_fitness"].append(round(float(agent.planner.last_fitness[0]), 3))
        log["probe_fitness"].append([round(float(x), 3) for x in with_value(probes, state)])
        log["probe_rewards"].append([round(float(x), 3) for x in rewards_only(probes, state)])
        log["action"].append([round(float(x), 3) for x in action])

    with torch.no_grad():
        result = run_episode(env, agent, seed, steps, on_step=on_step)
    env.close()
    return {"seed": seed, "trial": trial, "score": round(result.score, 3), "steps": result.steps,
            "tiles_visited": result.tiles_visited, "track_tiles": result.track_tiles,
            "precision": resolve(planner_cfg.precision), "model": str(model),
            "config": str(config), "set": list(overrides), "probes": list(PROBES), "log": log}


def summarise(run: dict, min_steps: int = 20, before: int = 60) -> dict:
    """The wrong-way stretches of a replay's log and how they began, and the model's numbers
    either way round on the road by speed band (terciles of the speed on the road)."""
    log = {k: np.array(v, dtype=float) for k, v in run["log"].items()}
    road = log["grass_wheels"] < 4
    backwards = wrong_way(log["angle"], ~road)
    events = []
    for start, end in stretches(backwards, min_steps):
        lead = slice(max(0, start - before), start)
        events.append({
            "start": start, "steps": end - start,
            "tiles_before": int(log["tiles"][start]), "tiles_gained": int(log["tiles"][end - 1] - log["tiles"][start]),
            "grass_steps_before": int((log["grass_wheels"][lead] == 4).sum()),
            "any_wheel_off_before": int((log["grass_wheels"][lead] > 0).sum()),
            "max_speed_before": round(float(log["speed"][lead].max()), 1) if start else None,
            "speed_at_turn": round(float(log["speed"][start]), 1),
            "max_abs_yaw_rate_before": round(float(np.abs(log["yaw_rate"][lead]).max()), 2) if start else None,
            "value": round(float(log["value"][start:end].mean()), 1),
            "played_fitness": round(float(log["played_fitness"][start:end].mean()), 2),
        })
    forward = ~backwards & road
    # matched speeds: compare the two directions within the speed band each backwards step lies in
    bands = np.quantile(log["speed"][road], [0, 1 / 3, 2 / 3, 1])
    by_band = []
    for lo, hi in zip(bands[:-1], bands[1:], strict=True):
        inside = (log["speed"] >= lo) & (log["speed"] <= hi)
        row = {"speed": [round(float(lo), 1), round(float(hi), 1)]}
        for name, mask in (("forward", forward & inside), ("backwards", backwards & inside)):
            row[name] = {"steps": int(mask.sum()),
                         "value": round(float(log["value"][mask].mean()), 1) if mask.any() else None,
                         "played_fitness": round(float(log["played_fitness"][mask].mean()), 2) if mask.any() else None,
                         "probe_rewards": [round(float(x), 2) for x in log["probe_rewards"][mask].mean(0)]
                         if mask.any() else None}
        by_band.append(row)
    return {"backwards_steps": int(backwards.sum()), "grass_steps": int((~road).sum()), "stretches": events,
            "by_speed": by_band}


def plot(run: dict, summary: dict, path: Path) -> None:
    from matplotlib.figure import Figure

    from worldplan.training.figures import save_figure

    log = {k: np.array(v, dtype=float) for k, v in run["log"].items()}
    t = np.arange(len(log["angle"]))
    fig = Figure(figsize=(10, 8))
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(t, np.degrees(np.abs(log["angle"])), lw=0.8)
    axes[0].axhline(90, color="0.5", ls=":")
    axes[0].set_ylabel("|angle to road| (deg)")
    axes[1].plot(t, log["speed"], lw=0.8, label="speed")
    axes[1].plot(t, log["grass_wheels"] * 10, lw=0.8, label="wheels on grass x 10")
    axes[1].legend(fontsize=7, loc="upper right")
    axes[2].plot(t, log["value"], lw=0.8, label="V(z, h)")
    axes[2].set_ylabel("value")
    probe_r = log["probe_rewards"]
    for i, name in enumerate(run["probes"]):
        axes[3].plot(t, probe_r[:, i], lw=0.6, label=f"probe {name}")
    axes[3].plot(t, log["played_fitness"], lw=0.8, color="black", label="played plan's fitness")
    axes[3].set_ylabel("predicted")
    axes[3].legend(fontsize=7, loc="upper right", ncol=2)
    axes[3].set_xlabel("step")
    for ax in axes:
        for event in summary["stretches"]:
            ax.axvspan(event["start"], event["start"] + event["steps"], color="tab:red", alpha=0.12)
    axes[0].set_title(f"track {run['seed']}: score {run['score']}, {run['tiles_visited']}/{run['track_tiles']} "
                      f"tiles; wrong way (red) {summary['backwards_steps']} road steps")
    save_figure(fig, path, dpi=100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, required=True, help="track seed")
    parser.add_argument("--trial", type=int, default=None, help="the trial's index (default: seed - 8000)")
    parser.add_argument("--model", type=Path, default=pretrained.FOLDER, metavar="DIR",
                        help="the model directory (default: the shipped model)")
    parser.add_argument("--config", type=Path, required=True)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--record", type=Path, help="a benchmark run (its directory) or compact record whose score "
                        "on the track to check")
    parser.add_argument("--steps", type=int, help="stop after this many steps (default: when the game ends)")
    parser.add_argument("--min-steps", type=int, default=20)
    parser.add_argument("--before", type=int, default=60)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--plot", type=Path)
    args = parser.parse_args()
    args.trial = args.seed - 8000 if args.trial is None else args.trial
    if args.trial < 0:
        parser.error("--trial is needed for a track below 8000")
    # as a benchmark worker plans (executor.threads, default 1): on a busy small CPU more threads only contend
    limit_threads(load_config(config_file=args.config, overrides=args.set).executor.threads)
    run = replay(args.config, args.set, args.model, args.seed, args.trial, args.steps)
    run["summary"] = summarise(run, args.min_steps, args.before)
    if args.record:
        recorded = [t["score"] for t in load_run(args.record)["trials"] if t["seed"] == args.seed]
        run["recorded_score"] = recorded[0] if recorded else None
        if run["recorded_score"] != run["score"]:
            print(f"warning: the replay scored {run['score']}, the record {run['recorded_score']}: not the same "
                  "episode (another precision, CPU or config?)", file=sys.stderr)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(run))
    if args.plot:
        plot(run, run["summary"], args.plot)
    print(json.dumps({k: v for k, v in run.items() if k != "log"}, indent=1))


if __name__ == "__main__":
    main()
