"""Records that cannot lie: one writer per run directory, torn lines set aside, resumes that check
the whole work, an MDRNN that knows its VAE, bounded resources, unreadable files in one line."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from worldplan import pretrained
from worldplan.cli import main
from worldplan.config import ConfigError, PlannerConfig, load_config
from worldplan.data.collector import MANIFEST, reconcile
from worldplan.evaluation.records import read_trials
from worldplan.executors import check_local_workers
from worldplan.files import LOCK, JsonLinesWriter, RunLock, read_json_lines
from worldplan.models.checkpoint import CheckpointError, check_partner, load_model, partner_vae, save_model
from worldplan.models.vae import ConvVAE
from worldplan.planning.budget import ModelSizes, check_planner_budget

TIMING_FIELDS = ("ms_per_decision_p50", "ms_per_decision_p95", "seconds", "git", "config")  # config: its trials


def bench_args(model, out, trials=2, *extra):
    return ["benchmark", "--model", str(model), "--trials", str(trials), "--out", str(out),
            "--workers", "1", "--no-progress", "--planner", "random_shooting", "--set", "env.time_limit=70",
            "--set", "planner.generations=2", "--set", "planner.population=4", *extra]


def refusal_lines(capsys):
    """What a command printed on stderr but the line naming the --model it was given."""
    return [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith("using model ")]


def what_drove(trials):
    """The trials without their timings (which differ from run to run) and config (whose
    ``benchmark.trials`` is the count asked for when each trial ran)."""
    return [{k: v for k, v in t.items() if k not in TIMING_FIELDS} for t in sorted(trials, key=lambda t: t["trial"])]


def hold_in_another_process(directory):
    """A second process that holds ``directory``'s lock until killed; returns it once it holds."""
    code = ("import sys, time; from worldplan.files import RunLock; lock = RunLock(sys.argv[1]).acquire(); "
            "print('held', flush=True); time.sleep(600)")
    holder = subprocess.Popen([sys.executable, "-c", code, str(directory)], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    return holder


def test_a_second_writer_is_refused_in_one_line_naming_the_first_and_a_dead_holder_blocks_nothing(
        tiny_checkpoints, tmp_path, capsys):
    out = tmp_path / "run"
    holder = hold_in_another_process(out)
    try:
        assert main(bench_args(tiny_checkpoints[0].parent, out)) == 2
        err = refusal_lines(capsys)
        assert len(err) == 1 and f"{out} is in use by pid {holder.pid}" in err[0] and "another --out" in err[0]
        assert not (out / "trials.jsonl").exists()  # nothing was written
    finally:
        holder.send_signal(signal.SIGKILL)  # a kill -9: the OS drops the lock with the process
        holder.wait()
    assert (out / LOCK).exists() and main(bench_args(tiny_checkpoints[0].parent, out)) == 0
    assert len(read_trials(out / "trials.jsonl")) == 2


def test_the_same_process_may_hold_its_directory_again_and_the_lock_is_released_after_the_command(tmp_path):
    with RunLock(tmp_path):
        with pytest.raises(RuntimeError, match="is in use by pid"):
            RunLock(tmp_path).acquire()  # another open file: as another process would be refused
    RunLock(tmp_path).acquire().release()  # released on exit


@pytest.mark.slow
def test_a_torn_last_line_is_set_aside_and_the_resume_equals_an_uninterrupted_run(tiny_checkpoints, tmp_path,
                                                                                capsys):
    whole, torn = tmp_path / "whole", tmp_path / "torn"
    assert main(bench_args(tiny_checkpoints[0].parent, whole, 3)) == 0
    assert main(bench_args(tiny_checkpoints[0].parent, torn, 2)) == 0
    lines = (torn / "trials.jsonl").read_bytes()
    second = lines.index(b"\n") + 1
    fragment = lines[: second + (len(lines) - second) // 2]  # the second trial cut short, as a kill -9 leaves it
    (torn / "trials.jsonl").write_bytes(fragment)
    assert len(read_trials(torn / "trials.jsonl")) == 1  # the torn line is not a trial
    capsys.readouterr()
    assert main(bench_args(tiny_checkpoints[0].parent, torn, 3)) == 0
    assert "cut short" in capsys.readouterr().err
    assert what_drove(read_trials(torn / "trials.jsonl")) == what_drove(read_trials(whole / "trials.jsonl"))
    kept = (torn / "trials.jsonl.torn").read_bytes()
    assert kept.endswith(b"\n") and fragment.endswith(kept[:-1])  # the fragment is kept, not lost
    assert all(line for line in (torn / "trials.jsonl").read_bytes().split(b"\n")[:-1])


@pytest.mark.slow
def test_a_resume_with_other_tracks_or_fewer_trials_is_refused_and_the_record_stays_as_it_was(
        tiny_checkpoints, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(bench_args(tiny_checkpoints[0].parent, out)) == 0
    config = (out / "config.toml").read_bytes()
    for extra, key in ((["--first-seed", "5"], "benchmark.first_seed"), (["--tracks", "simple"], "benchmark.tracks"),
                       (["--set", "planner.population=5"], "planner.population")):
        capsys.readouterr()
        assert main(bench_args(tiny_checkpoints[0].parent, out, 2, *extra)) == 2
        err = refusal_lines(capsys)
        assert len(err) == 1 and key in err[0], err
    assert main(bench_args(tiny_checkpoints[0].parent, out, 1)) == 2
    assert "benchmark.trials = 2, not 1; ask for 2 or more" in capsys.readouterr().err
    assert (out / "config.toml").read_bytes() == config and len(read_trials(out / "trials.jsonl")) == 2
    assert main(bench_args(tiny_checkpoints[0].parent, out, 2, "--set", "env.renderer='stock'")) == 0  # the same frames
    assert (out / "config.toml").read_bytes() == config  # nothing that defines the work changed


@pytest.mark.slow
def test_the_benchmark_drives_the_fast_renderer_and_the_stock_game_gives_the_same_trials(tiny_checkpoints, tmp_path):
    fast, stock = tmp_path / "fast", tmp_path / "stock"
    assert main(bench_args(tiny_checkpoints[0].parent, fast, 2, "--set", "env.time_limit=90")) == 0
    assert main(bench_args(tiny_checkpoints[0].parent, stock, 2, "--set", "env.time_limit=90",
                           "--set", "env.renderer='stock'")) == 0
    assert read_trials(fast / "trials.jsonl")[0]["config"]["env"]["renderer"] == "fast"
    assert what_drove(read_trials(fast / "trials.jsonl")) == what_drove(read_trials(stock / "trials.jsonl"))


@pytest.mark.slow
def test_a_resume_with_other_model_files_is_refused_for_every_command_that_reads_them(tiny_checkpoints, tmp_path,
                                                                                     capsys):
    from worldplan.models.world_model import write_manifest
    from worldplan.runs import check_run_inputs

    vae, mdrnn = tiny_checkpoints
    check_run_inputs(tmp_path, {"vae": vae, "mdrnn": mdrnn})
    check_run_inputs(tmp_path, {"vae": vae})  # the same files: resumed
    other = tmp_path / "other.pt"
    other.write_bytes(vae.read_bytes() + b"retrained")
    with pytest.raises(ConfigError, match=r"holds work made from a vae with sha256 .*; use another --out"):
        check_run_inputs(tmp_path, {"vae": other, "mdrnn": mdrnn})
    def tune(model, evals):
        return main(["tune", "--preset", "tiny", "--model", str(model), "--out",
                     str(tmp_path / "tune"), "--evals", str(evals), "--no-progress", "--set", "tune.steps=4"])

    assert tune(vae.parent, 1) == 0
    retrained = tmp_path / "retrained"  # the same VAE with a retrained MDRNN
    retrained.mkdir()
    save_model(retrained / "mdrnn.pt", load_model(mdrnn),
               meta={"vae_sha256": hashlib.sha256(vae.read_bytes()).hexdigest(), "retrained": True})
    write_manifest(retrained, vae, retrained / "mdrnn.pt")
    capsys.readouterr()
    assert tune(retrained, 2) == 2
    assert "holds work made from a mdrnn" in capsys.readouterr().err


def test_json_lines_count_a_line_once_its_newline_is_written(tmp_path):
    path = tmp_path / "log.jsonl"
    path.write_text('{"a": 1}\nnot json\n{"b": 2}')  # the last line, though whole JSON, was never finished
    assert read_json_lines(path) == [{"a": 1}]
    with JsonLinesWriter(path) as log:
        log.add({"c": 3})
    assert read_json_lines(path) == [{"a": 1}, {"c": 3}]
    assert (tmp_path / "log.jsonl.torn").read_text() == '{"b": 2}\n'


def test_every_reader_counts_a_trial_listed_twice_once(tmp_path):
    trial = {"trial": 0, "seed": 0, "score": 10.0, "ms_per_decision_p50": 1.0}
    (tmp_path / "trials.jsonl").write_text("\n".join(json.dumps(t) for t in
                                                     (trial, trial | {"score": 99.0}, {"trial": 1})) + "\n")
    assert read_trials(tmp_path / "trials.jsonl") == [trial]


def test_a_manifest_that_lists_an_episode_twice_or_ends_torn_is_rewritten(tmp_path, cfg):
    from worldplan.data.collector import collect

    cfg.collect.episodes, cfg.collect.max_steps, cfg.collect.workers = 2, 5, 1
    collect(cfg, tmp_path, progress=False)
    lines = (tmp_path / MANIFEST).read_text().splitlines()
    (tmp_path / MANIFEST).write_text("\n".join([*lines, lines[0]]) + '\n{"index": 1, "fi')
    entries, _ = reconcile(tmp_path)
    assert sorted(entries) == [0, 1] and (tmp_path / MANIFEST).read_text().splitlines() == lines
    assert (tmp_path / f"{MANIFEST}.torn").read_text() == '{"index": 1, "fi\n'


@pytest.fixture
def partnered(tiny_checkpoints, tmp_path):
    """An MDRNN that records the tiny VAE as its partner, another VAE of the same size, and a model
    directory that pairs that other VAE with the MDRNN (its manifest naming both where they lie)."""
    from worldplan.models.world_model import write_manifest

    vae, mdrnn = tiny_checkpoints
    partner = tmp_path / "mdrnn.pt"
    save_model(partner, load_model(mdrnn), meta={"vae_sha256": hashlib.sha256(vae.read_bytes()).hexdigest()})
    other = tmp_path / "other-vae.pt"
    save_model(other, ConvVAE(32))
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    write_manifest(mixed, other, partner)
    return vae, partner, other, mixed


def test_an_mdrnn_refuses_another_vae_in_one_line_unless_told_to_accept_it(partnered, tmp_path, capsys):
    vae, mdrnn, other, mixed = partnered
    assert check_partner(vae, mdrnn) is None
    with pytest.raises(CheckpointError, match="learned from the latents of a VAE"):
        check_partner(other, mdrnn)
    play = ["play", "--seed", "3", "--no-video", "--no-progress", "--set", "play.steps=2"]
    bench = ["benchmark", "--trials", "1", "--workers", "1", "--no-progress", "--planner", "random_shooting"]
    for command in (play, bench):
        args = [*command, "--model", str(mixed), "--out", str(tmp_path / command[0])]
        capsys.readouterr()
        assert main(args) == 2
        err = refusal_lines(capsys)
        assert len(err) == 1 and "--accept-vae" in err[0], err
        assert not (tmp_path / command[0]).exists()  # refused before any work
    assert main(["play", "--seed", "3", "--no-video", "--no-progress", "--set", "play.steps=2", "--model",
                 str(mixed), "--out", str(tmp_path / "accepted"), "--accept-vae"]) == 0


def test_the_shipped_and_committed_models_know_their_vae():
    assert partner_vae(pretrained.MDRNN) == hashlib.sha256(pretrained.VAE.read_bytes()).hexdigest()


@pytest.mark.parametrize("sets, key", [
    (["planner.population=100000", "planner.generations=10000"], "planner.population = 100000"),
    (["planner.population=1000", "planner.mc_rollouts=1000", "planner.mc_length=1000"], "planner.mc_rollouts"),
    (["planner.generations=100000"], "planner.generations"),
    (["planner.mc_rollouts=5000"], "planner.mc_rollouts"),
])
def test_work_beyond_what_a_machine_can_do_is_refused_before_it_starts_naming_the_key(sets, key, capsys):
    assert main(["config", *(f"--set={s}" for s in sets)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and key in err


def test_the_planner_budget_estimates_memory_and_time():
    check_planner_budget(load_config(config_file=pretrained.FOLDER / "rhea.toml").planner)  # the shipped planner
    with pytest.raises(ConfigError, match=r"GiB, over half of this machine's 1.0 GiB"):
        check_planner_budget(PlannerConfig(population=2000, horizon=50), memory=2**30)
    # the same planner fits in a model whose steps keep a sixth of the numbers
    check_planner_budget(PlannerConfig(population=2000, horizon=50), ModelSizes(32, 64, 3), memory=2**30)
    with pytest.raises(ConfigError, match="minutes each"):
        check_planner_budget(PlannerConfig(name="mcts", mcts_iterations=1_000_000, horizon=500, mc_rollouts=10))


def test_more_local_workers_than_cores_are_refused_naming_the_key(tiny_checkpoints, tmp_path, capsys):
    cfg = load_config().executor
    check_local_workers(cfg, 2, "benchmark.workers", cores=1)  # two are always allowed
    with pytest.raises(ConfigError, match="benchmark.workers = 64 with executor.threads = 1 asks for 64 cores"):
        check_local_workers(cfg, 64, "benchmark.workers", cores=2)
    too_many = max(2, os.cpu_count() or 1) + 1
    args = bench_args(tiny_checkpoints[0].parent, tmp_path / "run", too_many)
    args[args.index("--workers") + 1] = str(too_many)
    assert main(args) == 2
    assert "benchmark.workers" in capsys.readouterr().err and not (tmp_path / "run/trials.jsonl").exists()


@pytest.mark.parametrize("make, words", [
    (lambda d: (d / "x.toml").write_bytes(b"\xff\xfe[planner]\n"), "is not UTF-8 text"),
    (lambda d: (d / "x.toml").mkdir(), "is a directory"),
    (lambda d: ((d / "x.toml").symlink_to(d / "y.toml"), (d / "y.toml").symlink_to(d / "x.toml")), "symlink loop"),
    (lambda d: (d / "x.toml").symlink_to(d / "gone.toml"), "is a broken symlink"),
    (lambda d: (d / "x.toml").write_text("[planner\n"), "not valid TOML"),
    (lambda d: ((d / "x.toml").write_text('include = ["sub"]\n'), (d / "sub").mkdir()), "is a directory"),
])
def test_an_unreadable_config_file_is_one_line_in_the_right_words(make, words, tmp_path, capsys):
    make(tmp_path)
    assert main(["config", "--config", str(tmp_path / "x.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err and "Traceback" not in err


def test_a_checkpoint_or_an_empty_directory_given_as_a_model_says_so(tmp_path, capsys):
    checkpoint = tmp_path / "vae.pt"
    checkpoint.write_bytes(b"weights")
    assert main(["play", "--model", str(checkpoint), "--no-video"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is a file; --model takes a model directory" in err, err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["play", "--model", str(empty), "--no-video"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "holds no model.json and not both vae.pt and mdrnn.pt" in err, err


def test_the_lock_file_names_its_holder(tmp_path):
    with RunLock(tmp_path):
        text = (tmp_path / LOCK).read_text()
    assert f"pid {os.getpid()}" in text and time.strftime("%Y-%m-%d") in text
