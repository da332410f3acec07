"""Smoke tests: every command end to end on the tiny preset."""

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
