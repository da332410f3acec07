"""``worldplan iterate --vae V --mdrnn M --data DIR...``: refining a trained model with the
planner's own driving, one round at a time, keeping a round only if it drives better.

Round 0 is the given model: its agent drives the check tracks (``iterate.benchmark_trials``
random tracks from ``iterate.benchmark_seed``). Every later round lets the best model so far
collect ``iterate.episodes_per_iteration`` episodes with the planner of the config (exploration
noise ``collect.agent_noise``), where it really goes: into corners too fast, off the road, stalled
on the grass. The MDRNN is fine-tuned from the best one on the given data and every round's (the
VAE is kept: the frames are of the same kind), its value head fitted again where the best model
has one (the dynamics under it changed), then it runs the model tests and drives the same check
tracks (the MDRNN's architecture and reward head, and the value head's size, are the given
model's whatever the config says; the training settings come from the config). It becomes the
best model only if its mean over those tracks, paired track by track,
beats the best one's by more than ``iterate.keep_margin``; else the next round starts from the
best again, with the new episodes kept (the best model drove them).

Round 0's check tracks need not be driven again where a benchmark record of the given model on
them exists (``baseline``, ``--baseline``: a run directory or a compact record of the same planner
and game settings, the same precision, and, where it recorded them, the given files' sha256): its
trials are copied to ``round_00/baseline.json``.

Layout of ``DIR``: ``data/round_01`` ... (the agent's episodes), ``round_00/benchmark`` (or
``round_00/baseline.json``) and per
later round ``round_NN/{mdrnn,value,model_test,benchmark}``; ``rounds.jsonl`` holds one line per
finished round (its score, the paired difference with the best before it, whether it was kept,
the model it names). A finished round is not redone: the same command goes on after any
interruption.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from worldplan.config import Config, ConfigError, apply_table, check_and_write_run_config, first_difference
from worldplan.evaluation.benchmark import TRIALS, benchmark, model_hashes, trial_seeds
from worldplan.evaluation.model_test import run_model_tests
from worldplan.evaluation.records import RecordError, load_run, paired_trials, read_trials, save_record, spread
from worldplan.files import JsonLinesWriter, read_json_lines
from worldplan.iterate import collect_episodes, frames_in
from worldplan.models.checkpoint import load_model, load_world_model
from worldplan.models.mdrnn import MDRNN
from worldplan.planning.precision import resolve
from worldplan.training.mdrnn import train_mdrnn
from worldplan.training.value import train_value

ROUNDS = "rounds.jsonl"


def paired_gain(best: list[dict], new: list[dict]) -> tuple[float, int]:
    """(mean of new - best over the tracks both drove, how many): the score that keeps a round."""
    pairs = paired_trials(best, new)
    return spread([b["score"] - a["score"] for a, b in pairs])["mean"], len(pairs)


def model_architecture(mdrnn: MDRNN) -> dict:
    """The ``mdrnn`` config keys a fine-tune of ``mdrnn`` must keep: its architecture and reward
    head come from the checkpoint, whatever the config says (training settings still come from it)."""
    return {"hidden": mdrnn.hidden, "gaussians": mdrnn.gaussians, "log_sigma_min": mdrnn.log_sigma_min,
            "log_sigma_max": mdrnn.log_sigma_max, "reward_head": mdrnn.reward_head}


def _check(cfg: Config, vae: Path, mdrnn: Path, out: Path, progress: bool) -> list[dict]:
    """The check tracks driven by (vae, mdrnn) into ``out`` (resumed where it stopped)."""
    it = cfg.iterate
    trials, failures = benchmark(cfg, vae, mdrnn, out, it.benchmark_trials, "random", it.workers,
                                 first_seed=it.benchmark_seed, progress=progress)
    if failures:
        raise RuntimeError(f"{out}: benchmark trials failed ({'; '.join(failures)}); run the same command again "
                           f"to retry them")
    return trials


def baseline_trials(record: Path, cfg: Config, vae: Path, mdrnn: Path, log=print) -> list[dict]:
    """The check tracks' trials (sorted by track) of a benchmark record of (vae, mdrnn) on them, a
    run directory or a compact record; ConfigError where the record is of other tracks, planner or
    game settings, another planning precision, or (where it recorded them) other model files."""
    try:
        run = load_run(record)
    except (RecordError, OSError) as err:
        raise ConfigError(f"--baseline {record}: {err}") from None
    it = cfg.iterate
    by_seed = {t["seed"]: t for t in run["trials"]}
    seeds = trial_seeds("random", it.benchmark_trials, it.benchmark_seed)
    missing = [s for s in seeds if s not in by_seed or by_seed[s]["trial"] != s - it.benchmark_seed]
    if missing:
        raise ConfigError(f"--baseline {record}: holds no trial {missing[0] - it.benchmark_seed} on track "
                          f"{missing[0]} ({len(missing)} of the {len(seeds)} check tracks missing)")
    recorded = Config()
    try:  # settings added since the record was made take their defaults, the behaviour before them
        apply_table(recorded, {k: run["config"].get(k, {}) for k in ("env", "planner")}, f"--baseline {record}")
    except ConfigError as err:
        raise ConfigError(f"{err}: the record's settings are not this version's") from None
    differs = first_difference(recorded, cfg, ("env", "planner"),
                               ignore=("env.renderer",))
    if differs:
        key, was, now = differs
        raise ConfigError(f"--baseline {record} was driven with {key} = {was!r}, this config has {now!r}")
    here = resolve(cfg.planner.precision)
    precisions = {by_seed[s].get("precision") for s in seeds}
    if precisions - {None, here}:
        raise ConfigError(f"--baseline {record} planned in {', '.join(sorted(precisions - {None}))}, this CPU plans "
                          f"in {here}: one rounding changes which corner a car misses")
    hashes = model_hashes(Path(vae).read_bytes(), Path(mdrnn).read_bytes())
    for key, value in hashes.items():
        if run.get(key) not in (None, value):
            raise ConfigError(f"--baseline {record} drove a {key.split('_')[0]} with sha256 {run[key][:12]}..., "
                              f"not {value[:12]}... ({vae if key == 'vae_sha256' else mdrnn})")
    unchecked = [what for what, missing in (("the model files' sha256", any(run.get(k) is None for k in hashes)),
                                            ("the precision", None in precisions)) if missing]
    if unchecked:
        log(f"--baseline {record} predates recording {' and '.join(unchecked)}: taken as the given model's")
    return [by_seed[s] for s in seeds]


def refine(cfg: Config, out: Path, vae: Path, mdrnn: Path, data: list[Path], progress: bool = True,
           log=print, baseline: Path | None = None) -> list[dict]:
    """Run the missing rounds (``iterate.iterations`` in all, round 0 the given model); returns
    one entry per round, in order."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    given = load_model(mdrnn, "mdrnn")
    with_value = given.value_head is not None
    cfg = replace(cfg, mdrnn=replace(cfg.mdrnn, **model_architecture(given)),
                  value=replace(cfg.value, hidden=given.value_hidden) if with_value else cfg.value)
    done = {e["round"]: e for e in read_json_lines(out / ROUNDS) if "round" in e}
    taken = out / "round_00/baseline.json"
    # a record that cannot stand for round 0 is refused before anything is written
    round0 = baseline_trials(Path(baseline), cfg, vae, mdrnn, log) if baseline is not None and 0 not in done else None
    check_and_write_run_config(out, cfg, ("env", "mdrnn", "train_mdrnn", "value", "train_value", "planner",
                                          "iterate", "collect"), growable=("iterate.iterations",),
                               inputs={"vae": Path(vae), "mdrnn": Path(mdrnn)})
    it = cfg.iterate
    best = {"mdrnn": Path(mdrnn), "round": 0}
    data = list(data)
    with JsonLinesWriter(out / ROUNDS) as rounds_log:
        if 0 not in done:
            if round0 is not None:
                trials = round0
                save_record({"name": "round_00", "baseline": str(baseline), "trials": trials}, taken)
            else:
                trials = _check(cfg, vae, mdrnn, out / "round_00/benchmark", progress)
            done[0] = {"round": 0, "score_mean": float(np.mean([t["score"] for t in trials])), "kept": True,
                       "mdrnn": str(mdrnn)} | ({"baseline": str(baseline)} if baseline is not None else {})
            rounds_log.add(done[0])
        best_trials = load_run(taken)["trials"] if taken.exists() else read_trials(out / "round_00/benchmark" / TRIALS)
        for r in range(1, it.iterations):
            run = out / f"round_{r:02d}"
            data.append(collect_episodes(cfg, out / f"data/round_{r:02d}", it.episodes_per_iteration,
                                         cfg.collect.seed + 100_000 * r, progress, policy="agent",
                                         agent_vae=str(vae), agent_mdrnn=str(best["mdrnn"])))  # the best drives
            if r in done:
                if done[r]["kept"]:
                    best = {"mdrnn": Path(done[r]["mdrnn"]), "round": r}
                    best_trials = read_trials(run / "benchmark" / TRIALS)
                continue
            log(f"round {r}: fine-tuning the MDRNN of round {best['round']} on {len(data)} dataset(s)")
            train_mdrnn(cfg, data, vae, run / "mdrnn", progress=progress, log=log, init=best["mdrnn"])
            model = run / "mdrnn/model.pt"
            if with_value:
                train_value(cfg, data, vae, model, run / "value", progress=progress, log=log)
                model = run / "value/model.pt"
            tests = run_model_tests(cfg, *load_world_model(vae, model), run / "model_test", it.model_test_steps)
            trials = _check(cfg, vae, model, run / "benchmark", progress)
            gain, tracks = paired_gain(best_trials, trials)
            kept = gain > it.keep_margin
            entry = {"round": r, "score_mean": float(np.mean([t["score"] for t in trials])), "kept": kept,
                     "gain_over_best": gain, "paired_tracks": tracks, "best_before": best["round"],
                     "model_tests_kept": tests["kept"], "costs_kept": tests["costs_kept"], "mdrnn": str(model),
                     "frames": sum(frames_in(d) for d in data)}
            rounds_log.add(entry)
            done[r] = entry
            log(f"round {r}: {entry['score_mean']:.1f} on {tracks} tracks, {gain:+.1f} against round "
                f"{best['round']}: {'kept' if kept else 'dropped'}")
            if kept:
                best, best_trials = {"mdrnn": model, "round": r}, trials
    return [done[r] for r in sorted(done)]
