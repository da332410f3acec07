"""``worldplan tune``: NTBEA (or Optuna) over the thesis's search space, with the planner
scenario suite as fitness.

Every evaluation is one JSON line in ``DIR/evals.jsonl``, written as it finishes. A rerun replays
the log into a fresh tuner with the same seed (which proposes the same points again) and goes on
from there, so a killed run loses at most the evaluation in flight. The recommendation is written
as ``DIR/best.toml``, a config file that ``play`` and ``benchmark`` take with ``--config``.
"""

from __future__ import annotations

import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import tomli_w
from matplotlib.figure import Figure
from tqdm import tqdm

from worldplan.config import Config, check_and_write_run_config
from worldplan.evaluation.planner_test import planner_test_workers, run_planner_tests
from worldplan.files import JsonLinesWriter, read_json_lines, write_atomic
from worldplan.models.checkpoint import load_model
from worldplan.training.figures import save_figure
from worldplan.tuning.ntbea import NTBEA
from worldplan.tuning.optuna_tuner import OptunaTuner
from worldplan.tuning.space import thesis_space

EVALS = "evals.jsonl"


def make_tuner(cfg: Config, sizes):
    t = cfg.tune
    if t.tuner == "optuna":
        return OptunaTuner(sizes, t.seed)
    return NTBEA(sizes, np.random.default_rng(t.seed), k=t.k, epsilon=t.epsilon, neighbours=t.neighbours,
                 mutation_p=t.mutation_p)


def read_evals(path: Path) -> list[dict]:
    return read_json_lines(path)


def curve(evals: list[dict], path: Path, title: str) -> Path:
    fitness = [e["fitness"] for e in evals]
    fig = Figure(figsize=(6, 3.2))
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(range(1, len(fitness) + 1), fitness, ".", color="0.6", label="evaluation")
    ax.plot(range(1, len(fitness) + 1), np.maximum.accumulate(fitness), "-", label="best so far")
    ax.set_xlabel("evaluations")
    ax.set_ylabel("planner test reward")
    ax.set_title(title)
    ax.legend()
    save_figure(fig, path)
    return path


def tune(cfg: Config, vae: Path, mdrnn: Path, out: Path, workers: int = 2, progress: bool = True, log=print) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    check_and_write_run_config(out, cfg, ("env", "planner", "tune"), growable=("tune.evals",),
                               inputs={"vae": vae, "mdrnn": mdrnn})
    space = thesis_space(cfg.planner.name, with_value=load_model(mdrnn, "mdrnn").value_head is not None)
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
                    planner_test_workers(cfg, vae, mdrnn, workers) as pool:
                for index in range(len(done), cfg.tune.evals):
                    point = tuner.ask()
                    start = time.perf_counter()
                    trial_cfg = replace(cfg, planner=space.apply(point, cfg.planner))
                    result = run_planner_tests(trial_cfg, vae, mdrnn, cfg.tune.steps, pool=pool)
                    if result["failures"]:
                        raise RuntimeError(f"evaluation {index} failed ({'; '.join(result['failures'])}); the "
                                           f"{index} evaluations before it are kept, run the same command to go on")
                    tuner.tell(point, result["total"])
                    entry = {"eval": index, "values": space.values(point), "fitness": result["total"],
                             "cases": {c["case"]: c["reward"] for c in result["cases"]},
                             "seconds": round(time.perf_counter() - start, 2), "tuner": cfg.tune.tuner}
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
    curve(done, out / "curve.png", f"{cfg.tune.tuner} on {cfg.planner.name}: {len(done)} evaluations")
    return {"best": space.values(best), "evals": len(done), "best_fitness_seen": max(e["fitness"] for e in done),
            "best_toml": str(out / "best.toml"), "curve": str(out / "curve.png")}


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
    ax.set_ylabel("best planner test reward so far")
    ax.legend(fontsize=7)
    save_figure(fig, path)
    return lines
