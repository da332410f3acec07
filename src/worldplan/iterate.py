"""``worldplan iterate``: learning from random data alone (thesis 7.1).

Round 0 trains a VAE and an MDRNN on Brownian episodes. Every round then runs the model tests and
a small benchmark, logs the score, and lets the current planning agent (with exploration noise)
collect new episodes; the next round trains (or fine-tunes) both models on all data so far.

Layout of ``DIR``: ``data/round_00`` (Brownian), ``data/round_01`` ... (the agent's), and per
round ``round_NN/{vae,mdrnn,model_test,benchmark}``; ``rounds.jsonl`` holds one line per
finished round and ``tb/`` the score per round. Every stage resumes by itself, and a finished
round is not redone, so the same command continues after any interruption.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from worldplan.config import Config, check_and_write_run_config
from worldplan.data.collector import collect
from worldplan.evaluation.benchmark import benchmark
from worldplan.evaluation.model_test import run_model_tests
from worldplan.files import JsonLinesWriter, read_json_lines
from worldplan.models.checkpoint import load_world_model
from worldplan.training.logging import open_writer
from worldplan.training.mdrnn import train_mdrnn
from worldplan.training.vae import train_vae

ROUNDS = "rounds.jsonl"


def _read_rounds(path: Path) -> dict[int, dict]:
    return {entry["round"]: entry for entry in read_json_lines(path) if "round" in entry}


def collect_episodes(cfg: Config, out: Path, episodes: int, seed: int, progress: bool, **collect_fields) -> Path:
    """``episodes`` episodes from track ``seed`` on into ``out`` on ``iterate.workers`` (resumed where it
    stopped), ``collect_fields`` replacing those of ``cfg.collect``; an incomplete collection raises."""
    c = replace(cfg.collect, episodes=episodes, seed=seed, workers=cfg.iterate.workers, **collect_fields)
    report = collect(replace(cfg, collect=c), out, progress=progress)
    if not report.complete:
        raise RuntimeError(f"collection into {out} is incomplete: {report.failures}")
    return out


def iterate(cfg: Config, out: Path, progress: bool = True, log=print) -> list[dict]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    check_and_write_run_config(out, cfg, ("env", "brownian", "vae", "mdrnn", "train_vae", "train_mdrnn", "planner",
                                          "iterate"), growable=("iterate.iterations",))
    it = cfg.iterate
    data = [collect_episodes(cfg, out / "data/round_00", it.initial_episodes, cfg.collect.seed, progress,
                     policy="brownian", start="random")]
    done = _read_rounds(out / ROUNDS)
    with open_writer(out) as writer, JsonLinesWriter(out / ROUNDS) as rounds_log:
        for r in range(it.iterations):
            run = out / f"round_{r:02d}"
            previous = out / f"round_{r - 1:02d}" if r > 0 and it.fine_tune else None
            if r not in done:
                log(f"round {r}: training on {len(data)} dataset(s)")
                train_vae(cfg, data, run / "vae", progress=progress, log=log,
                          init=previous / "vae/model.pt" if previous else None)
                metrics = train_mdrnn(cfg, data, run / "vae/model.pt", run / "mdrnn", progress=progress, log=log,
                                      init=previous / "mdrnn/model.pt" if previous else None)
                vae, mdrnn = load_world_model(run / "vae/model.pt", run / "mdrnn/model.pt")
                tests = run_model_tests(cfg, vae, mdrnn, run / "model_test", it.model_test_steps)
                trials, failures = benchmark(cfg, run / "vae/model.pt", run / "mdrnn/model.pt", run / "benchmark",
                                             it.benchmark_trials, "random", it.workers, first_seed=it.benchmark_seed,
                                             progress=progress)
                if failures:
                    raise RuntimeError(f"round {r}: benchmark trials failed ({'; '.join(failures)}); "
                                       f"run the same command again to retry them")
                scores = np.array([t["score"] for t in trials])
                entry = {"round": r, "score_mean": float(scores.mean()), "score_std": float(scores.std()),
                         "model_tests_kept": tests["kept"], "model_tests_of": tests["of"],
                         "reward_mse": metrics["mdrnn"]["reward_mse"], "nll_per_dim": metrics["mdrnn"]["nll_per_dim"],
                         "datasets": len(data), "frames": sum(frames_in(d) for d in data)}
                rounds_log.add(entry)
                done[r] = entry
                for key in ("score_mean", "model_tests_kept", "reward_mse", "nll_per_dim", "frames"):
                    writer.add_scalar(f"iterate/{key}", entry[key], r)
                writer.flush()
                log(f"round {r}: score {entry['score_mean']:.1f} +- {entry['score_std']:.1f}, model tests kept "
                    f"{tests['kept']} of {tests['of']}")
            if r + 1 < it.iterations:  # the agent of this round collects the next round's data
                data.append(collect_episodes(cfg, out / f"data/round_{r + 1:02d}", it.episodes_per_iteration,
                                     cfg.collect.seed + 100_000 * (r + 1), progress, policy="agent", start="random",
                                     agent_vae=str(run / "vae/model.pt"), agent_mdrnn=str(run / "mdrnn/model.pt")))
    return [done[r] for r in sorted(done)]


def frames_in(directory: Path) -> int:
    """Frames of a collected dataset, from its manifest."""
    return sum(entry["length"] for entry in read_json_lines(directory / "manifest.jsonl"))
