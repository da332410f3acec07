"""Smoke tests: every command end to end on the tiny preset."""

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
    assert "3 episodes, 90 steps" in capsys.readouterr().out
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
