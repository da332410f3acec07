"""``worldplan tune``: NTBEA (or Optuna) over a planner search space (``tune.space``: the thesis's,
or the drive space around the shipped planner), with one of two fitnesses (``tune.fitness``):

- ``cases``: the planner scenario suite (five hard starts, ``tune.steps`` real steps each; the
  thesis's fast fitness, which ranks whole drives only loosely);
- ``drives``: what the benchmark scores, the mean score of ``tune.drive_tracks`` whole drives on
  random tracks, new ones every evaluation (from ``tune.drive_seed``), so that the tuner's model
  averages over tracks rather than fitting a few. Every drive is a line of ``DIR/drives.jsonl``
  (its evaluation, seed, score, tiles, steps, ms) as it finishes.

Every evaluation is one JSON line in ``DIR/evals.jsonl``, written as it finishes. A rerun replays
the log into a fresh tuner with the same seed (which proposes the same points again) and goes on
from there; the drives an interrupted evaluation finished are kept and not driven again. The
recommendation is written as ``DIR/best.toml``, a config file that ``play`` and ``benchmark``
take with ``--config``, and ``DIR/marginals.md`` the mean fitness of each value of each key.
"""

from __future__ import annotations

import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w
from matplotlib.figure import Figure
from tqdm import tqdm

from worldplan.config import Config
from worldplan.evaluation.benchmark import drive_trial
from worldplan.evaluation.planner_test import planner_test_workers, run_planner_tests
from worldplan.evaluation.records import spread
from worldplan.evaluation.workers import model_payload, setup_agent_worker
from worldplan.executors import Task, worker_pool
from worldplan.files import JsonLinesWriter, read_json_lines, write_atomic
from worldplan.models.checkpoint import load_model
from worldplan.models.world_model import ModelFiles
from worldplan.runs import check_and_write_run_config
from worldplan.tracks import refuse_test_range
from worldplan.training.figures import save_figure
from worldplan.tuning.ntbea import NTBEA
from worldplan.tuning.optuna_tuner import OptunaTuner
from worldplan.tuning.space import SPACES

EVALS = "evals.jsonl"
DRIVES = "drives.jsonl"
MARGINALS = "marginals.md"
DRIVE_KEYS = ("seed", "score", "tiles_visited", "track_tiles", "steps", "ms_per_decision_p50", "grass_steps",
              "backwards_steps")  # what drives.jsonl keeps of each trial
LABELS = {"cases": "planner test reward", "drives": "mean score of the evaluation's drives"}


class EvaluationFailed(RuntimeError):
    """An evaluation could not be scored; the ones before it are kept."""


class _OnWorkers:
    """A fitness that holds its worker pool (the context manager ``self.workers``) while in use."""

    workers: Any

    def __enter__(self):
        self.pool = self.workers.__enter__()
        return self

    def __exit__(self, *exc) -> bool | None:
        return self.workers.__exit__(*exc)


class CaseFitness(_OnWorkers):
    """The five planner test cases, summed: ``(index, cfg, values) -> (fitness, what the log keeps)``."""

    def __init__(self, cfg: Config, model: ModelFiles, workers: int, out: Path):
        self.model, self.steps = model, cfg.tune.steps
        self.workers = planner_test_workers(cfg, model, workers)

    def __call__(self, index: int, cfg: Config, values: dict) -> tuple[float, dict]:
        result = run_planner_tests(cfg, self.model, self.steps, pool=self.pool)
        if result["failures"]:
            raise EvaluationFailed("; ".join(result["failures"]))
        return result["total"], {"cases": {c["case"]: c["reward"] for c in result["cases"]}}


class DriveFitness(_OnWorkers):
    """Whole drives on evaluation ``index``'s own random tracks, averaged; each drive is logged
    in ``out/drives.jsonl`` as it finishes, and a resumed evaluation drives only what is missing."""

    def __init__(self, cfg: Config, model: ModelFiles, workers: int, out: Path):
        self.tune, self.path = cfg.tune, Path(out) / DRIVES
        self.workers = worker_pool(cfg.executor, min(workers, cfg.tune.drive_tracks), setup_agent_worker,
                                   (cfg.env, model_payload(model, cfg.planner)), key="--workers")

    def seeds(self, index: int) -> list[int]:
        n = self.tune.drive_tracks
        return [self.tune.drive_seed + index * n + j for j in range(n)]

    def __call__(self, index: int, cfg: Config, values: dict) -> tuple[float, dict]:
        done = {d["seed"]: d for d in read_json_lines(self.path) if d["eval"] == index and d["values"] == values}
        todo = [(j, seed) for j, seed in enumerate(self.seeds(index)) if seed not in done]
        jobs = [Task((cfg.planner, j, seed), f"evaluation {index}, track {seed}") for j, seed in todo]
        with JsonLinesWriter(self.path) as log:
            for outcome in self.pool.map(drive_trial, jobs):
                if not outcome.ok:
                    raise EvaluationFailed(outcome.error)
                drive = {"eval": index} | {k: outcome.result.get(k) for k in DRIVE_KEYS} | {"values": values}
                log.add(drive)
                done[drive["seed"]] = drive
        drives = [done[seed] for seed in self.seeds(index)]
        return float(np.mean([d["score"] for d in drives])), {"scores": {d["seed"]: d["score"] for d in drives}}


FITNESSES = {"cases": CaseFitness, "drives": DriveFitness}


def make_tuner(cfg: Config, sizes):
    t = cfg.tune
    if t.tuner == "optuna":
        return OptunaTuner(sizes, t.seed)
    return NTBEA(sizes, np.random.default_rng(t.seed), k=t.k, epsilon=t.epsilon, neighbours=t.neighbours,
                 mutation_p=t.mutation_p)


def read_evals(path: Path) -> list[dict]:
    return read_json_lines(path)


def curve(evals: list[dict], path: Path, title: str, label: str = LABELS["cases"]) -> Path:
    fitness = [e["fitness"] for e in evals]
    fig = Figure(figsize=(6, 3.2))
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(range(1, len(fitness) + 1), fitness, ".", color="0.6", label="evaluation")
    ax.plot(range(1, len(fitness) + 1), np.maximum.accumulate(fitness), "-", label="best so far")
    ax.set_xlabel("evaluations")
    ax.set_ylabel(label)
    ax.set_title(title)
    ax.legend()
    save_figure(fig, path)
    return path


def tune(cfg: Config, model: ModelFiles, out: Path, workers: int = 2, progress: bool = True, log=print) -> dict:
    if cfg.tune.fitness == "drives":
        refuse_test_range(cfg.tune.drive_seed, cfg.tune.evals * cfg.tune.drive_tracks, "tuning the planner")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    check_and_write_run_config(out, cfg, ("env", "planner", "tune"), growable=("tune.evals",),
                               inputs=model.paths())
    space = SPACES[cfg.tune.space](cfg.planner.name, with_value=load_model(model.mdrnn, "mdrnn").value_head is not None)
    tuner = make_tuner(cfg, space.sizes)
    done = read_evals(out / EVALS)[: cfg.tune.evals]
    for entry in done:  # replay: the same seed proposes the same points
        proposed, logged = tuner.ask(), space.point_of(entry["values"])
        if proposed != logged:
            log(f"warning: evaluation {entry['eval']} differs from what the tuner proposes now; using the log")
        tuner.tell(logged, entry["fitness"])
    if len(done) < cfg.tune.evals:
        bar = tqdm(total=cfg.tune.evals, initial=len(done), unit="eval", disable=not progress)
        try:
            with JsonLinesWriter(out / EVALS) as evals_log, \
                    FITNESSES[cfg.tune.fitness](cfg, model, workers, out) as fitness_of:
                for index in range(len(done), cfg.tune.evals):
                    point = tuner.ask()
                    start = time.perf_counter()
                    try:
                        fitness, kept = fitness_of(index, replace(cfg, planner=space.apply(point, cfg.planner)),
                                                   space.values(point))
                    except EvaluationFailed as err:
                        raise RuntimeError(f"evaluation {index} failed ({err}); the {index} evaluations before it "
                                           f"are kept, run the same command to go on") from None
                    tuner.tell(point, fitness)
                    entry = {"eval": index, "values": space.values(point), "fitness": fitness} | kept \
                        | {"seconds": round(time.perf_counter() - start, 2), "tuner": cfg.tune.tuner,
                           "scored_by": cfg.tune.fitness}
                    evals_log.add(entry)
                    done.append(entry)
                    bar.update(1)
                    bar.set_postfix(best=f"{max(e['fitness'] for e in done):.1f}")
        finally:
            bar.close()
    best = tuner.best()
    best_planner = space.apply(best, cfg.planner)
    write_atomic(out / "best.toml", ("# best planner configuration found by worldplan tune\n"
                                     + tomli_w.dumps({"planner": asdict(best_planner)})).encode())
    curve(done, out / "curve.png", f"{cfg.tune.tuner} on {cfg.planner.name}: {len(done)} evaluations",
          LABELS[cfg.tune.fitness])
    write_atomic(out / MARGINALS, ("\n".join(marginals(done)) + "\n").encode())
    return {"best": space.values(best), "evals": len(done), "best_fitness_seen": max(e["fitness"] for e in done),
            "best_toml": str(out / "best.toml"), "curve": str(out / "curve.png"), "marginals": str(out / MARGINALS)}


def marginals(evals: list[dict]) -> list[str]:
    """The lines of a Markdown table: for every tuned key and each of its values, the mean fitness
    of the evaluations that had it, its standard error and how many: what each value bought on
    average over the rest (NTBEA's 1-tuples, read from the log)."""
    lines = ["| key | value | mean fitness | +- se | evaluations |", "| --- | --- | ---: | ---: | ---: |"]
    for key in evals[0]["values"] if evals else []:
        by_value: dict = {}
        for e in evals:
            by_value.setdefault(e["values"][key], []).append(e["fitness"])
        for value, fits in sorted(by_value.items()):  # one key's values are of one type
            s = spread(fits)
            se = f"{s['se']:.1f}" if len(fits) > 1 else ""
            lines.append(f"| {key} | {value} | {s['mean']:.1f} | {se} | {len(fits)} |")
    return lines


def compare(dirs: list[Path], path: Path) -> list[str]:
    """Best-so-far curves of several tuning runs in one plot; returns the lines of a text table."""
    runs = {str(d): read_evals(Path(d) / EVALS) for d in dirs}
    fig = Figure(figsize=(6, 3.5))
    ax = fig.add_subplot(1, 1, 1)
    lines = []
    for name, evals in runs.items():
        if not evals:
            raise FileNotFoundError(f"{name} holds no {EVALS}")
        best = np.maximum.accumulate([e["fitness"] for e in evals])
        label = f"{evals[0].get('tuner', '?')} ({name})"
        ax.plot(range(1, len(best) + 1), best, "-", label=label)
        marks = sorted({1, len(best) // 4, len(best) // 2, len(best)} - {0})
        lines.append(f"{label}: best so far " + ", ".join(f"@{m} {best[m - 1]:.1f}" for m in marks))
    ax.set_xlabel("evaluations")
    kinds = {e.get("scored_by", "cases") for evals in runs.values() for e in evals[:1]}
    ax.set_ylabel("best so far: " + (LABELS[kinds.pop()] if len(kinds) == 1 else "fitness (of different kinds)"))
    ax.legend(fontsize=7)
    save_figure(fig, path)
    return lines
