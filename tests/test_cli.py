"""Smoke tests: every command end to end on the tiny preset."""

import json

import pytest

from worldplan.cli import main
from worldplan.config import load_config


def test_collect_then_inspect(tmp_path, capsys):
    out = tmp_path / "data"
    assert main(["collect", "--preset", "tiny", "--out", str(out), "--no-progress",
                 "--episodes", "3", "--workers", "2", "--set", "collect.max_steps=30"]) == 0
    text = capsys.readouterr().out
    assert "3 episodes written now" in text and "90 steps" in text
    assert load_config(config_file=out / "config.toml").collect.episodes == 3
    assert main(["inspect", str(out)]) == 0
    shown = capsys.readouterr().out
    assert "3 episodes, 90 steps" in shown and "tiles an episode" in shown and " nan" not in shown
    assert "how they drove" in shown and "on the grass" in shown  # from the probe labels, for measuring
    # damage one file: inspect names it, --skip-bad reports the rest
    victim = sorted(out.glob("ep_*.npz"))[1]
    victim.write_bytes(victim.read_bytes()[:200])
    assert main(["inspect", str(out)]) == 2
    assert victim.name in capsys.readouterr().err
    assert main(["inspect", str(out), "--skip-bad"]) == 0
    captured = capsys.readouterr()
    assert "2 episodes" in captured.out and victim.name in captured.err


def test_config_prints_resolved_toml_and_docs(capsys):
    assert main(["config", "--preset", "tiny", "--set", "collect.seed=4"]) == 0
    assert "seed = 4" in capsys.readouterr().out
    assert main(["config", "--docs"]) == 0
    assert "cap on recorded steps per episode" in capsys.readouterr().out


@pytest.mark.parametrize("argv, names", [
    (["benchmark", "--trials", "0"], "benchmark.trials"),
    (["benchmark", "--workers", "0"], "benchmark.workers"),
    (["play", "--steps", "0"], "play.steps"),
    (["play", "--set", "planner.gamma=nan"], "planner.gamma"),
    (["collect", "--set", "expert.gas=inf"], "expert.gas"),
    (["collect", "--set", "collect.mix={expert = nan}"], "collect.mix.expert"),
])
def test_bad_run_parameters_are_one_line_errors_naming_the_key(argv, names, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and names in err[0], err


@pytest.mark.parametrize("argv", [["play", "--seed", "-1"], ["test-planner", "--steps", "0"],
                                  ["dream", "--steps", "-5"]])
def test_bad_counts_on_the_command_line_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2 and "must be" in capsys.readouterr().err


def test_an_out_that_is_a_file_is_one_line_error(tmp_path, capsys):
    taken = tmp_path / "taken"
    taken.write_text("not a directory")
    assert main(["collect", "--preset", "tiny", "--episodes", "1", "--out", str(taken), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(taken) in err[0], err


def test_a_checkpoint_of_random_bytes_gives_no_unsafe_advice(tmp_path, capsys):
    import os

    folder = tmp_path / "model"
    folder.mkdir()
    for part in ("vae.pt", "mdrnn.pt"):
        (folder / part).write_bytes(os.urandom(4096))
    assert main(["play", "--model", str(folder), "--seed", "1", "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err
    assert "not a readable worldplan checkpoint" in err and "weights_only" not in err


def test_a_save_that_fails_leaves_no_temporary_file(tmp_path, monkeypatch):
    import errno
    import os

    from worldplan.files import TMP_PREFIX, remove_stale_temporaries, write_atomic

    def full_disk(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk)
    with pytest.raises(OSError, match="No space"):
        write_atomic(tmp_path / "train_state.pt", b"x" * 1000)
    assert list(tmp_path.iterdir()) == []
    (tmp_path / f"{TMP_PREFIX}train_state.pt.4242").write_bytes(b"left by a killed process")
    removed = remove_stale_temporaries(tmp_path, "train_state.pt")
    assert [p.name for p in removed] == [f"{TMP_PREFIX}train_state.pt.4242"]
    assert list(tmp_path.iterdir()) == []


def test_garbage_side_files_are_clear_errors_or_skipped(tmp_path, capsys, tiny_checkpoints):
    import shutil

    import torch

    from worldplan.models.checkpoint import FORMAT

    replay = tmp_path / "trials.jsonl"
    replay.write_bytes(b"\xff\xfe garbage\n[1, 2]\n{\"no\": \"score\"}\n")
    assert main(["benchmark", "--replay", str(replay)]) == 2
    assert "holds no benchmark trials" in capsys.readouterr().err
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_bytes(b"\x00\xff\xfe binary")
    vae, mdrnn = tiny_checkpoints
    assert main(["benchmark", "--preset", "tiny", "--model", str(vae.parent), "--trials", "1",
                 "--out", str(run), "--no-progress"]) == 2
    assert "config.toml is not a text file" in capsys.readouterr().err
    damaged = tmp_path / "damaged"  # no manifest: writing one would load the damaged MDRNN
    damaged.mkdir()
    shutil.copy(vae, damaged / "vae.pt")
    torch.save({"format": FORMAT, "kind": "mdrnn", "arch": [1, 2], "state_dict": {}}, damaged / "mdrnn.pt")
    assert main(["play", "--model", str(damaged), "--seed", "1", "--out", str(tmp_path / "p")]) == 2
    assert "damaged worldplan checkpoint" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["play", "benchmark"])
def test_a_value_weight_without_a_value_head_is_one_line_error(command, tmp_path, capsys, tiny_checkpoints):
    vae, mdrnn = tiny_checkpoints
    argv = [command, "--preset", "tiny", "--model", str(vae.parent), "--set", "planner.value_weight=0.5",
            "--out", str(tmp_path / "run")] + (["--seed", "1"] if command == "play" else ["--trials", "1"])
    assert main(argv) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(err) == 1 and "no value head" in err[0] and "train-value" in err[0], err


@pytest.mark.parametrize("command", ["train-vae", "probe"])
def test_a_dataset_too_small_to_split_is_a_one_line_error(command, tmp_path, capsys, tiny_checkpoints):
    from test_episode import make_episode

    from worldplan.data.episode import save_episode

    (tmp_path / "data").mkdir()
    save_episode(make_episode(), tmp_path / "data" / "ep_000000.npz")
    vae, _ = tiny_checkpoints
    models = ["--model", str(vae.parent)] if command == "probe" else []
    assert main([command, "--preset", "tiny", str(tmp_path / "data"), *models, "--out", str(tmp_path / "run")]) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith("using model ")]
    assert len(err) == 1 and "need at least 2 episodes" in err[0], err


def test_a_model_directory_drives_with_its_own_planner(tiny_checkpoints, tmp_path, capsys):
    """--model DIR with a manifest and a tuned planner file drives as a folder of the same parts without
    one, given that planner's parameters by --set (as the shipped model's rhea.toml goes under them)."""
    import shutil

    from worldplan.models.world_model import write_manifest

    vae, mdrnn = tiny_checkpoints
    folder = tmp_path / "kid"
    folder.mkdir()
    shutil.copy(vae, folder / "vae.pt")
    shutil.copy(mdrnn, folder / "mdrnn.pt")
    (folder / "rhea.toml").write_text("[planner]\nbrake_cap = 0.25\n")
    write_manifest(folder, folder / "vae.pt", folder / "mdrnn.pt")
    common = ["play", "--preset", "tiny", "--steps", "4", "--seed", "3", "--no-video"]
    assert main([*common, "--model", str(folder), "--out", str(tmp_path / "a")]) == 0
    assert "using model kid in" in capsys.readouterr().err
    assert main([*common, "--model", str(vae.parent), "--set", "planner.brake_cap=0.25",
                 "--out", str(tmp_path / "b")]) == 0
    a, b = (json.loads((tmp_path / x / "result.json").read_text()) for x in "ab")
    assert a["config"]["planner"]["brake_cap"] == 0.25
    assert (a["score"], a["config"]) == (b["score"], b["config"])


MODEL_COMMANDS = ["play", "benchmark", "fooled", "test-planner", "tune", "probe", "eval-model", "dream", "test-model",
                  "horizon", "steering", "train-value", "train-prior", "train-ensemble", "iterate", "ship"]


@pytest.mark.parametrize("command", MODEL_COMMANDS)
def test_the_retired_pair_of_flags_is_refused_in_one_line_naming_model(command, tiny_checkpoints, tmp_path, capsys):
    """A world model is one directory: --vae/--mdrnn on a command that takes a model exit 2 in one
    line that names --model DIR, before any work (alone, together, or beside --model)."""
    vae, mdrnn = tiny_checkpoints
    out = tmp_path / "out"
    for flags in (["--vae", str(vae)], ["--mdrnn", str(mdrnn)], ["--vae", str(vae), "--mdrnn", str(mdrnn)],
                  ["--model", str(vae.parent), "--vae", str(vae)]):
        with pytest.raises(SystemExit) as exit_info:
            main([command, "--preset", "tiny", *flags, "--out", str(out)])
        errors = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
        assert exit_info.value.code == 2 and len(errors) == 1, errors
        first = next(flag for flag in flags if flag in ("--vae", "--mdrnn"))
        assert f"worldplan {command}: error: {first} is retired: a world model is one directory: give --model DIR" \
            in errors[0], errors
    assert not out.exists()


def test_ship_takes_its_candidate_as_a_model_directory(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["ship", "--evidence", str(tmp_path / "x.json"), "--retire", str(tmp_path / "r")])
    assert exit_info.value.code == 2 and "--model" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
