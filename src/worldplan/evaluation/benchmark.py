"""``worldplan benchmark``: many real tracks driven by an agent, in parallel, resumable.

Each finished trial is one JSON line in ``DIR/trials.jsonl`` (seed, score, steps, tiles, ms per
decision p50/p95, the full config, the git revision, the sha256 of both model files), appended by
the parent alone, so a killed run loses only the trials in flight and a rerun skips the finished
ones; a rerun with other model bytes (a retrained file at the same path), other tracks or fewer
trials is refused, and one run at a time writes into a directory. The game is drawn by
``env.renderer`` (the fast renderer by default: the same frames as gymnasium's own code, which
``--set env.renderer='stock'`` drives instead). Trials run on
``cfg.executor`` (local processes or a Ray cluster); the models travel to each worker once, and
each plans with ``executor.threads`` threads. A trial that fails after its retries is reported
and left out; the rerun tries it again.
"""

from __future__ import annotations

import subprocess
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from tqdm import tqdm

from worldplan.baselines.ppo_driver import PPOCheckpoint, check_fits, describe_checkpoint
from worldplan.config import Config, ConfigError, PlannerConfig
from worldplan.env.privileged import PROBE_LABELS, DriveLabels, PrivilegedView, all_on_grass, wrong_way
from worldplan.evaluation.episode import SIMPLE_TRACK_SEED
from worldplan.evaluation.records import read_trials
from worldplan.evaluation.workers import (
    model_payload,
    setup_agent_worker,
    setup_ppo_worker,
    take_setup_seconds,
    worker_agent,
    worker_env,
)
from worldplan.executors import Task, check_local_workers, worker_pool
from worldplan.files import JsonLinesWriter, write_json_atomic
from worldplan.models.world_model import ModelFiles
from worldplan.planning.precision import cpu_summary
from worldplan.runs import check_and_write_run_config
from worldplan.training.figures import save_figure

TRIALS = "trials.jsonl"
TIMING = "timing.json"  # where the last run's time went (time_breakdown)


def git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def check_same_models(trials: list[dict], hashes: dict[str, str], out: Path) -> None:
    """Refuse to add trials of other weights to a run (trials from before hashes were recorded pass)."""
    for trial in trials:
        for key, value in hashes.items():
            if trial.get(key, value) != value:
                raise ConfigError(f"{out} holds trials of a {key.split('_')[0]} with sha256 {trial[key][:12]}..., "
                                  f"not {value[:12]}...; use another --out, or the same model files to resume")


def trial_seeds(tracks: str, trials: int, first_seed: int) -> list[int]:
    """Track seed of each trial: the simple track every time, or random tracks first_seed + i."""
    return [SIMPLE_TRACK_SEED] * trials if tracks == "simple" else [first_seed + i for i in range(trials)]


class DriveMeter:
    """How the car drove, read from the simulator for the record only (the agent never sees it):
    the car's speed, whether all four wheels are on the grass, and the action, each step."""

    def __init__(self, env):
        self.view = PrivilegedView(env)
        self.labels = DriveLabels(self.view)
        self._angle, self._grass = PROBE_LABELS.index("angle"), PROBE_LABELS.index("grass_wheels")
        self.speed, self.grass, self.angle, self.actions = [], [], [], []

    def __call__(self, t: int, frame: np.ndarray, action: np.ndarray) -> None:
        if t == 0:
            self.labels.reset()  # the episode's track
        labels = self.labels()
        self.speed.append(self.view.car().speed)
        self.grass.append(bool(all_on_grass(labels[self._grass])))
        self.angle.append(float(labels[self._angle]))
        self.actions.append(np.asarray(action, dtype=np.float32))

    def wrong_way(self) -> np.ndarray:
        """(T,) bool: the steps on the road heading against the track (:func:`privileged.wrong_way`)."""
        return wrong_way(np.array(self.angle), np.array(self.grass, dtype=bool))

    def longest_still(self) -> int:
        """The longest run of steps below speed 1."""
        longest = run = 0
        for speed in self.speed:
            run = run + 1 if speed < 1 else 0
            longest = max(longest, run)
        return longest

    def missed_tiles(self) -> list[int] | None:
        """The indices of the road tiles the car has not driven so far (tile 0 is the start tile);
        None before the meter has seen a step."""
        if not self.actions:
            return None
        return [int(i) for i in np.flatnonzero(~self.view.car().tiles_visited)]

    def stats(self) -> dict:
        """The trial record's driving numbers: the tiles not driven (read when it is called: after
        the episode, the tiles the car missed), the longest standstill, the steps on the grass, the
        steps on the road heading against the track's direction (more than 90 degrees off the
        road's heading: driving tiles already driven, which pay nothing), the mean speed on the
        road, the mean gas, the share of steps braking and the steering reversals (sign changes of
        a steer over 0.1) per 100 steps."""
        actions = np.array(self.actions, dtype=np.float32).reshape(-1, 3)
        speed, grass = np.array(self.speed, dtype=float), np.array(self.grass, dtype=bool)
        steer_sign = np.sign(actions[:, 0][np.abs(actions[:, 0]) > 0.1])
        drove = len(actions) > 0
        return {"missed_tiles": self.missed_tiles(), "longest_still_steps": self.longest_still(),
                "grass_steps": int(grass.sum()),
                "backwards_steps": int(self.wrong_way().sum()),
                "road_speed": round(float(speed[~grass].mean()), 2) if (~grass).any() else None,
                "mean_gas": round(float(actions[:, 1].mean()), 4) if drove else None,
                "brake_pct": round(100.0 * float(np.mean(actions[:, 2] > 0)), 2) if drove else None,
                "reversals_per_100": round(100.0 * float(np.sum(steer_sign[1:] != steer_sign[:-1])) / len(actions), 2)
                if drove else None}


def drive_trial(cfg: PlannerConfig, index: int, seed: int) -> dict:
    """One trial on a worker: a fresh agent (planner seeded by planner.seed + trial index) on track
    ``seed``; the result names the precision it planned in and the worker's CPU (they change the plans)."""
    from worldplan.evaluation.episode import run_episode

    agent = worker_agent(replace(cfg, seed=cfg.seed + index))
    meter = DriveMeter(worker_env())
    result = run_episode(worker_env(), agent, seed, on_step=meter).summary()
    result["seconds"]["worker_setup"] = round(take_setup_seconds(), 3)
    return {"trial": index} | result | meter.stats() | {"precision": agent.precision, "cpu": cpu_summary()}


def benchmark(cfg: Config, model: ModelFiles | PPOCheckpoint, out: Path, trials: int, tracks: str, workers: int,
              first_seed: int = 0, progress: bool = True) -> tuple[list[dict], list[str]]:
    """Run the missing trials of a planning agent on ``model``, or of a PPO checkpoint; returns
    (finished trials sorted by index, failure messages of the trials that failed after their
    retries: a rerun tries them again)."""
    out = Path(out)
    cfg = replace(cfg, benchmark=replace(cfg.benchmark, trials=trials, tracks=tracks, first_seed=first_seed,
                                         workers=workers))
    check_local_workers(cfg.executor, min(workers, trials), "benchmark.workers")  # before anything is written
    ppo = isinstance(model, PPOCheckpoint)
    # the tracks, the agent and the game define the work; both renderers draw the same frames
    check_and_write_run_config(out, cfg, ("env", "benchmark") if ppo else ("env", "planner", "benchmark"),
                               resumable=("env.renderer", "benchmark.workers"), growable=("benchmark.trials",),
                               inputs=model.paths())
    if ppo:  # the bytes the workers get are the bytes hashed
        payload, setup = model.read(), setup_ppo_worker
        loaded = payload.load()
        check_fits(loaded, cfg.env, payload.name)
        driver = {"planner": "ppo"} | describe_checkpoint(loaded)
    else:
        payload, setup, driver = model_payload(model, cfg.planner), setup_agent_worker, {"planner": cfg.planner.name}
    hashes = payload.hashes()
    check_same_models(read_trials(out / TRIALS), hashes, out)
    done = {t["trial"] for t in read_trials(out / TRIALS)}
    todo = [(i, s) for i, s in enumerate(trial_seeds(tracks, trials, first_seed)) if i not in done]
    failures: list[str] = []
    extra = {"tracks": tracks, **driver, **model.shown(), "git": git_revision(), "config": cfg.to_dict()} | hashes
    if todo:
        started = time.perf_counter()
        jobs = [Task((cfg.planner, i, s), f"trial {i} (track seed {s})") for i, s in todo]
        bar = tqdm(total=len(jobs), unit="trial", disable=not progress, desc=f"benchmark -> {out}")
        with JsonLinesWriter(out / TRIALS) as log, \
                worker_pool(cfg.executor, min(workers, len(jobs)), setup,
                            (cfg.env, payload), log=bar.write, key="benchmark.workers") as pool:
            scores = [t["score"] for t in read_trials(out / TRIALS)]
            for outcome in pool.map(drive_trial, jobs):
                bar.update(1)
                if outcome.ok:
                    log.add(outcome.result | extra)
                    scores.append(outcome.result["score"])
                    bar.set_postfix_str(f"mean {np.mean(scores):.1f} over {len(scores)} tracks, last "
                                        f"{scores[-1]:.0f}, {outcome.result['ms_per_decision_p50']:.0f} ms/decision")
                else:
                    failures.append(outcome.error)
        bar.close()
        finished = [t for t in read_trials(out / TRIALS) if t["trial"] in {i for i, _ in todo}]
        write_json_atomic(out / TIMING, time_breakdown(finished, time.perf_counter() - started,
                                                       min(workers, len(jobs))))
    results = sorted(read_trials(out / TRIALS), key=lambda t: t["trial"])[:trials]
    if results:
        plot(results, out / "scores.png")
    return results, failures


def time_breakdown(trials: list[dict], wall: float, workers: int) -> dict:
    """Where a run's time went: its wall seconds, and per track the seconds of encoding frames,
    planning, syncing the model, the game itself; each worker's set-up (models, game) once; the
    rest of the workers' time (process start-up, transfers, waiting) as ``other``."""
    parts = ("encode", "plan", "sync", "game")
    sums = {p: sum(t.get("seconds", {}).get(p, 0.0) for t in trials) for p in (*parts, "episode", "worker_setup")}
    n = max(1, len(trials))
    busy = sums["episode"] + sums["worker_setup"]
    return {"trials": len(trials), "workers": workers, "wall_seconds": round(wall, 1),
            "per_track_seconds": {p: round(sums[p] / n, 2) for p in (*parts, "episode")},
            "episode_other_seconds_per_track": round((sums["episode"] - sum(sums[p] for p in parts)) / n, 2),
            "worker_setup_seconds": round(sums["worker_setup"], 1),
            "other_worker_seconds": round(max(0.0, wall * workers - busy), 1)}


def describe_time(timing: dict) -> str:
    t = timing["per_track_seconds"]
    return (f"{timing['trials']} tracks in {timing['wall_seconds'] / 60:.1f} min on {timing['workers']} workers; "
            f"per track {t['episode']:.0f} s: planning {t['plan']:.0f}, game {t['game']:.0f}, encoding "
            f"{t['encode']:.1f}, syncing {t['sync']:.1f}; worker set-up {timing['worker_setup_seconds']:.0f} s in all")


def describe(results: list[dict]) -> str:
    scores = np.array([r["score"] for r in results])
    ms = np.array([r["ms_per_decision_p50"] for r in results])
    first = results[0]
    return (f"{first.get('planner')} on {len(scores)} {first.get('tracks')} tracks: mean {scores.mean():.1f} +- "
            f"{scores.std():.1f} (min {scores.min():.1f}, max {scores.max():.1f}); median ms per decision "
            f"{np.median(ms):.1f}; git {first.get('git')}")


def plot(results: list[dict], path: Path) -> Path:
    scores = [r["score"] for r in results]
    fig = Figure(figsize=(8, 3.2))
    hist, box = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    hist.hist(scores, bins=min(20, max(5, len(scores) // 3)), color="tab:blue")
    hist.set_xlabel("score")
    hist.set_ylabel("trials")
    box.boxplot(scores, orientation="horizontal")
    box.set_xlabel("score")
    box.set_yticks([])
    fig.suptitle(describe(results).split(";")[0], fontsize=9)
    save_figure(fig, path)
    return path
