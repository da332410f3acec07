"""``worldplan tune`` and ``test-planner`` end to end with a tiny random-weight model."""


import pytest

from worldplan.cli import main
from worldplan.config import load_config
from worldplan.tuning.tune import EVALS, read_evals


@pytest.fixture
def checkpoints(tiny_checkpoints):
    return tuple(map(str, tiny_checkpoints))


@pytest.mark.slow
@pytest.mark.parametrize("tuner", ["ntbea", "optuna"])
def test_tune_logs_each_evaluation_resumes_and_writes_a_usable_best_config(checkpoints, tmp_path, tuner, capsys):
    vae, mdrnn = checkpoints
    args = ["tune", "--preset", "tiny", "--vae", vae, "--mdrnn", mdrnn, "--planner", "rhea", "--tuner", tuner,
            "--out", str(tmp_path), "--no-progress", "--set", "tune.steps=8", "--evals", "2"]
    assert main(args) == 0
    first = read_evals(tmp_path / EVALS)
    assert [e["eval"] for e in first] == [0, 1] and set(first[0]["cases"]) == {"straight", "left", "right", "u", "s"}
    assert main([*args[:-1], "3"]) == 0  # one more: the first two are replayed, not rerun
    evals = read_evals(tmp_path / EVALS)
    assert len(evals) == 3 and evals[:2] == first
    best = load_config("tiny", tmp_path / "best.toml").planner
    assert best.horizon in (5, 10, 15, 20) and best.generations in (1, 5, 10, 15, 20)
    assert (tmp_path / "curve.png").is_file()
    assert "recommended:" in capsys.readouterr().out
    assert main(["tune", "--compare", str(tmp_path), "--out", str(tmp_path / "cmp.png")]) == 0
    assert f"{tuner} (" in capsys.readouterr().out and (tmp_path / "cmp.png").is_file()


def test_test_planner_sums_five_cases(checkpoints, capsys):
    vae, mdrnn = checkpoints
    assert main(["test-planner", "--vae", vae, "--mdrnn", mdrnn, "--planner", "random_shooting", "--steps", "8",
                 "--set", "planner.generations=1", "--set", "planner.population=4"]) == 0
    out = capsys.readouterr().out
    assert out.count("reward") >= 5 and "summed reward" in out
