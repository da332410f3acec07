"""``worldplan iterate``: the iterative trainer, from nothing or from a trained model.

Round 0 is either learnt from nothing (thesis 7.1): ``iterate.initial_episodes`` episodes of a
policy that reads nothing of the simulator (``iterate.initial_policy``: Brownian or passive,
from ``iterate.initial_start``), a VAE and an MDRNN trained on them; or a trained model given
with ``--model DIR --data`` (the episodes it learnt from). A value head is fitted from nothing
where the planner plans with one (``planner.value_weight`` > 0), and for a given model where it
has one (a planner with a value and a given model without one is refused). A run directory is
resumed only in the way it began (round 0 records it). No policy prior is fitted: a planner with
``planner.prior_plans`` is refused. Round 0's agent
drives the check tracks (``iterate.benchmark_trials`` random tracks from
``iterate.benchmark_seed``, the same every round), or they are taken from ``baseline``
(``--baseline``: a benchmark record of the given model on them, of the same planner and game
settings, the same precision, and, where it recorded them, the given files' sha256: copied to
``round_00/baseline.json``).

Every later round lets the best model so far collect ``iterate.episodes_per_iteration`` episodes
with the planner of the config (exploration noise ``collect.agent_noise``, excursions
``collect.agent_excursions``; from ``collect.start``),
where it really goes: into corners too fast, off the road, stalled on the grass. Then the models
are fitted again on all the data, from the best round's weights (``iterate.fine_tune``; else from
random weights): the VAE where the trainer made it (a given VAE is kept: the frames are of the
same kind), the MDRNN (architecture and reward head those of the model the rounds began from,
training settings from the config), its value head where there is one (the dynamics under it
changed). It runs the model tests and drives the check tracks; it becomes the best model only if
its mean over them, paired track by track, beats the best one's by more than
``iterate.keep_margin``; else the next round starts from the best again, the new episodes kept.
Every episode records the policy that drove it (``meta.policy``).

Layout of ``DIR``: ``data/round_NN`` (round 0's own episodes when learning from nothing; the
agent's from round 1 on) and per round ``round_NN/{vae,mdrnn,value,model_test,benchmark}`` (or
``round_00/baseline.json``); ``rounds.jsonl`` holds one line per finished round (its score, the
paired difference with the best before it, whether it was kept, the models it names, the real
frames behind it) and ``tb/`` the same per round. A finished round is not redone, and every stage
resumes by itself: the same command goes on after any interruption.
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace
from pathlib import Path

import numpy as np

from worldplan.config import Config, ConfigError, PlannerConfig, apply_table, first_difference, with_overrides
from worldplan.data.collector import collect
from worldplan.data.dataset import Dataset
from worldplan.data.lineage import model_lineage, refuse_privileged_episodes, refuse_privileged_model, totals
from worldplan.evaluation.benchmark import TRIALS, benchmark, trial_seeds
from worldplan.evaluation.model_test import run_model_tests
from worldplan.evaluation.records import RecordError, load_run, paired_trials, read_trials, save_record, spread
from worldplan.files import JsonLinesWriter, read_json_lines
from worldplan.models.checkpoint import load_model
from worldplan.models.mdrnn import MDRNN
from worldplan.models.world_model import ModelFiles, read_manifest, write_manifest
from worldplan.planning.precision import resolve
from worldplan.runs import check_and_write_run_config
from worldplan.tracks import refuse_test_range
from worldplan.training.logging import open_writer
from worldplan.training.mdrnn import train_mdrnn
from worldplan.training.vae import train_vae
from worldplan.training.value import train_value

ROUNDS = "rounds.jsonl"
LOGGED = ("score_mean", "model_tests_kept", "reward_mse", "nll_per_dim", "frames")  # per-round TensorBoard scalars


def collecting_planner(cfg: Config) -> Config:
    """``cfg`` with ``iterate.collect_planner``'s keys over its planner (checked as ``--set`` checks
    them): the planner the agent collects a round's episodes with."""
    fields = {f.name: f.type for f in dataclasses.fields(PlannerConfig)}
    overrides = [f"planner.{key}={int(value) if fields[key] in (int, 'int') else value}"
                 for key, value in cfg.iterate.collect_planner.items()]
    return with_overrides(cfg, overrides) if overrides else cfg


def collect_episodes(cfg: Config, out: Path, episodes: int, seed: int, progress: bool, **collect_fields) -> Path:
    """``episodes`` episodes from track ``seed`` on into ``out`` on ``iterate.workers`` (resumed where it
    stopped), ``collect_fields`` replacing those of ``cfg.collect``; an incomplete collection raises."""
    c = replace(cfg.collect, episodes=episodes, seed=seed, workers=cfg.iterate.workers, **collect_fields)
    report = collect(replace(cfg, collect=c), out, progress=progress)
    if not report.complete:
        raise RuntimeError(f"collection into {out} is incomplete: {report.failures}")
    return out


def agent_directory(out: Path, best: dict) -> Path:
    """``out/round_NN/agent``: a model directory naming the best round's VAE and planning MDRNN
    (written once; the agent that collects the next round's episodes)."""
    folder = out / f"round_{best['round']:02d}" / "agent"
    if read_manifest(folder) is None:
        folder.mkdir(parents=True, exist_ok=True)
        model = best["model"]
        write_manifest(folder, model.vae, model.mdrnn, name=f"{out.name}-round{best['round']}")
    return folder


def frames_in(directory: Path) -> int:
    """Frames of a collected dataset, from its manifest."""
    return sum(entry["length"] for entry in read_json_lines(directory / "manifest.jsonl"))


def paired_gain(best: list[dict], new: list[dict]) -> tuple[float, int]:
    """(mean of new - best over the tracks both drove, how many): the score that keeps a round."""
    pairs = paired_trials(best, new)
    return spread([b["score"] - a["score"] for a, b in pairs])["mean"], len(pairs)


def model_architecture(mdrnn: MDRNN) -> dict:
    """The ``mdrnn`` config keys a fine-tune of ``mdrnn`` must keep: its architecture and reward
    head come from the checkpoint, whatever the config says (training settings still come from it)."""
    return {"hidden": mdrnn.hidden, "gaussians": mdrnn.gaussians, "log_sigma_min": mdrnn.log_sigma_min,
            "log_sigma_max": mdrnn.log_sigma_max, "reward_head": mdrnn.reward_head}


def _check(cfg: Config, model: ModelFiles, out: Path, progress: bool) -> list[dict]:
    """The check tracks driven by ``model`` into ``out`` (resumed where it stopped)."""
    it = cfg.iterate
    trials, failures = benchmark(cfg, model, out, it.benchmark_trials, "random",
                                 it.workers, first_seed=it.benchmark_seed, progress=progress)
    if failures:
        raise RuntimeError(f"{out}: benchmark trials failed ({'; '.join(failures)}); run the same command again "
                           f"to retry them")
    return trials


def baseline_trials(record: Path, cfg: Config, model: ModelFiles, log=print) -> list[dict]:
    """The check tracks' trials (sorted by track) of a benchmark record of ``model`` on them, a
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
    hashes = model.read().hashes()
    for key, value in hashes.items():
        part = key.split("_")[0]
        if run.get(key) not in (None, value):
            raise ConfigError(f"--baseline {record} drove a {part} with sha256 {run[key][:12]}..., "
                              f"not {value[:12]}... ({model.paths()[part]})")
    unchecked = [what for what, missing in (("the model files' sha256", any(run.get(k) is None for k in hashes)),
                                            ("the precision", None in precisions)) if missing]
    if unchecked:
        log(f"--baseline {record} predates recording {' and '.join(unchecked)}: taken as the given model's")
    return [by_seed[s] for s in seeds]


def _fit(cfg: Config, run: Path, data: list[Path], vae: Path | None, best: dict | None, with_value: bool,
         progress: bool, log) -> tuple[ModelFiles, dict]:
    """One round's models on ``data`` into ``run``: a VAE unless one is given (``vae``), the MDRNN,
    and the value head with ``with_value``; from the ``best`` round's weights with
    ``iterate.fine_tune``. Returns (the round's model: its VAE and planning MDRNN, the MDRNN's
    held-out metrics)."""
    start = best["model"] if best is not None and cfg.iterate.fine_tune else None
    only = cfg.iterate.random_only
    if vae is None:
        train_vae(cfg, data, run / "vae", progress=progress, log=log, init=start.vae if start else None,
                  random_only=only)
        vae = run / "vae/model.pt"
    if start is None and cfg.train_mdrnn.error_weight > 0:  # round 0 from nothing: no model yet to weigh by
        log("MDRNN: no model before this round, so its episodes are not weighted by error")
        cfg = replace(cfg, train_mdrnn=replace(cfg.train_mdrnn, error_weight=0.0))
    metrics = train_mdrnn(cfg, data, vae, run / "mdrnn", progress=progress, log=log,
                          init=start.mdrnn if start else None, random_only=only)
    model = ModelFiles(Path(vae), run / "mdrnn" / "model.pt")
    if with_value:
        train_value(cfg, data, model, run / "value", progress=progress, log=log, random_only=only)
        model = model.with_mdrnn(run / "value/model.pt")
    return model, metrics["mdrnn"]


def iterate(cfg: Config, out: Path, model: ModelFiles | None = None, data: list[Path] = (),
            progress: bool = True, log=print, baseline: Path | None = None) -> list[dict]:
    """Run the missing rounds (``iterate.iterations`` in all): from nothing, or from the given
    ``model`` trained on ``data``; returns one entry per round, in order."""
    if cfg.train_mdrnn.error_weight > 0 and not cfg.iterate.fine_tune:
        raise ConfigError("train_mdrnn.error_weight weighs a round's episodes by the error of the model it fine-tunes; "
                          "set iterate.fine_tune = true, or train_mdrnn.error_weight = 0")
    given = model is not None or bool(data)
    if given and not (model and data):
        raise ConfigError("refining a trained model takes the model (--model DIR) and --data together")
    if baseline is not None and not given:
        raise ConfigError("--baseline is round 0 of refining a trained model (--model and --data)")
    refuse_test_range(cfg.iterate.benchmark_seed, cfg.iterate.benchmark_trials, "choosing the rounds to keep")
    if cfg.planner.prior_plans:
        raise ConfigError("planner.prior_plans: the trainer fits no policy prior (each round's MDRNN leaves it "
                          "behind); set planner.prior_plans = 0")
    if given and cfg.iterate.random_only:  # before anything is written
        refuse_privileged_episodes(Dataset(data), "this iterate run")
        for part in model.paths().values():
            refuse_privileged_model(part, "this iterate run", log)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if given:
        start_model = load_model(model.mdrnn, "mdrnn")
        with_value = start_model.value_head is not None
        if cfg.planner.value_weight > 0 and not with_value:
            raise ConfigError(f"planner.value_weight is {cfg.planner.value_weight} but {model.mdrnn} has no value "
                              f"head; train one with `worldplan train-value`, or set planner.value_weight = 0")
        cfg = replace(cfg, mdrnn=replace(cfg.mdrnn, **model_architecture(start_model)),
                      value=replace(cfg.value, hidden=start_model.value_hidden) if with_value else cfg.value)
    else:
        with_value = cfg.planner.value_weight > 0
    mode = "given" if given else "nothing"
    done = {e["round"]: e for e in read_json_lines(out / ROUNDS) if "round" in e}
    if 0 in done and done[0].get("from") != mode:
        was = {"given": "a given model (--model --data)", "nothing": "nothing"}.get(done[0].get("from"))
        raise ConfigError(f"{out} holds the rounds of a trainer that started from {was}; resume it the same way"
                          if was else f"{out} holds rounds of an earlier version of the trainer; use another --out")
    taken = out / "round_00/baseline.json"
    # a record that cannot stand for round 0 is refused before anything is written
    round0 = baseline_trials(Path(baseline), cfg, model, log) if baseline is not None and 0 not in done else None
    sections = ("env", "mdrnn", "train_mdrnn", "value", "train_value", "planner", "iterate", "collect")
    check_and_write_run_config(out, cfg, sections + (() if given else ("brownian", "vae", "train_vae")),
                               growable=("iterate.iterations",), resumable=("iterate.random_only",),
                               inputs=model.paths() if given else None)
    it = cfg.iterate
    if given:
        data = list(data)
    else:
        data = [collect_episodes(cfg, out / "data/round_00", it.initial_episodes, cfg.collect.seed, progress,
                                 policy=it.initial_policy, start=it.initial_start)]
    with open_writer(out) as writer, JsonLinesWriter(out / ROUNDS) as rounds_log:
        def finish(entry: dict) -> None:
            rounds_log.add(entry)
            done[entry["round"]] = entry
            for key in LOGGED:
                if key in entry:
                    writer.add_scalar(f"iterate/{key}", entry[key], entry["round"])
            writer.flush()

        run0 = out / "round_00"
        if 0 not in done:
            entry = {"round": 0, "kept": True, "from": mode}
            if given:
                first = model
            else:
                log(f"round 0: training from nothing on {frames_in(data[0])} frames of {it.initial_policy} driving")
                first, metrics = _fit(cfg, run0, data, None, None, with_value, progress, log)
                entry |= _judged(cfg, run0, first) | _model_metrics(metrics)
            if round0 is not None:
                trials = round0
                save_record({"name": "round_00", "baseline": str(baseline), "trials": trials}, taken)
            else:
                trials = _check(cfg, first, run0 / "benchmark", progress)
            entry |= _scores(trials) | first.recorded() | {"frames": sum(frames_in(d) for d in data),
                                                            "lineage": _learned(first.mdrnn)}
            finish(entry | ({"baseline": str(baseline)} if baseline is not None else {}))
        given_vae = model.vae if given else None
        best = {"round": 0, "model": ModelFiles.of_record(done[0], given_vae)}
        best_trials = load_run(taken)["trials"] if taken.exists() else read_trials(run0 / "benchmark" / TRIALS)
        collecting = collecting_planner(cfg)  # the agent drives its rounds' episodes with it
        for r in range(1, it.iterations):
            run = out / f"round_{r:02d}"
            data.append(collect_episodes(collecting, out / f"data/round_{r:02d}", it.episodes_per_iteration,
                                         cfg.collect.seed + 100_000 * r, progress, policy="agent",
                                         agent_model=str(agent_directory(out, best))))  # the best drives
            if r in done:
                if done[r]["kept"]:
                    best = {"round": r, "model": ModelFiles.of_record(done[r], given_vae)}
                    best_trials = read_trials(run / "benchmark" / TRIALS)
                continue
            log(f"round {r}: fitting again from round {best['round']} on {len(data)} dataset(s)")
            fitted, metrics = _fit(cfg, run, data, given_vae, best, with_value, progress, log)
            tests = _judged(cfg, run, fitted)
            trials = _check(cfg, fitted, run / "benchmark", progress)
            gain, tracks = paired_gain(best_trials, trials)
            kept = gain > it.keep_margin
            finish({"round": r} | _scores(trials) | {"kept": kept, "gain_over_best": gain, "paired_tracks": tracks,
                                                     "best_before": best["round"]}
                   | tests | _model_metrics(metrics)
                   | fitted.recorded() | {"frames": sum(frames_in(d) for d in data), "lineage": _learned(fitted.mdrnn)})
            log(f"round {r}: {done[r]['score_mean']:.1f} on {tracks} tracks, {gain:+.1f} against round "
                f"{best['round']}: {'kept' if kept else 'dropped'}")
            if kept:
                best, best_trials = {"round": r, "model": fitted}, trials
    return [done[r] for r in sorted(done)]


def _judged(cfg: Config, run: Path, model: ModelFiles) -> dict:
    """The model tests of a round's models: the rank orders and the costs they kept."""
    world = model.load()
    tests = run_model_tests(cfg, world, run / "model_test", cfg.iterate.model_test_steps)
    return {"model_tests_kept": tests["kept"], "model_tests_of": tests["of"], "costs_kept": tests["costs_kept"]}


def _learned(model: Path) -> dict | None:
    """What the planning model learned from: its lineage's totals (None where it predates lineages)."""
    lineage = model_lineage(model)
    return totals(lineage) if lineage is not None else None


def _model_metrics(metrics: dict) -> dict:
    return {"reward_mse": metrics["reward_mse"], "nll_per_dim": metrics["nll_per_dim"]}


def _scores(trials: list[dict]) -> dict:
    scores = np.array([t["score"] for t in trials])
    return {"score_mean": float(scores.mean()), "score_std": float(scores.std())}


