"""``worldplan tune`` and ``test-planner`` end to end with a tiny random-weight model."""


import json

import pytest

from worldplan.cli import main
from worldplan.config import load_config
from worldplan.tuning.tune import EVALS, read_evals


@pytest.fixture
def model(tiny_checkpoints):
    """The tiny model's directory (its vae.pt and mdrnn.pt), as --model takes it."""
    return str(tiny_checkpoints[0].parent)


@pytest.mark.slow
@pytest.mark.parametrize("tuner", ["ntbea", "optuna"])
def test_tune_logs_each_evaluation_resumes_and_writes_a_usable_best_config(model, tmp_path, tuner, capsys):
    args = ["tune", "--preset", "tiny", "--model", model, "--planner", "rhea", "--tuner", tuner,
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


def test_test_planner_sums_five_cases(model, capsys):
    assert main(["test-planner", "--model", model, "--planner", "random_shooting", "--steps", "8",
                 "--set", "planner.generations=1", "--set", "planner.population=4"]) == 0
    out = capsys.readouterr().out
    assert out.count("reward") >= 5 and "summed reward" in out


@pytest.mark.slow
def test_tuning_on_whole_drives_drives_new_tracks_each_evaluation_and_keeps_an_interrupted_ones(model,
                                                                                                 tmp_path):
    from worldplan.files import read_json_lines
    from worldplan.tuning.tune import DRIVES

    args = ["tune", "--preset", "tiny", "--model", model, "--planner", "rhea", "--out", str(tmp_path),
            "--no-progress", "--set", "tune.fitness='drives'", "--set", "tune.space='drive'", "--set",
            "tune.drive_tracks=2", "--set", "tune.drive_seed=50000", "--set", "env.time_limit=30"]
    assert main([*args, "--evals", "2"]) == 0
    evals, drives = read_evals(tmp_path / EVALS), read_json_lines(tmp_path / DRIVES)
    assert sorted(d["seed"] for d in drives if d["eval"] == 0) == [50000, 50001]
    assert sorted(d["seed"] for d in drives) == [50000, 50001, 50002, 50003]  # new tracks every evaluation
    for e in evals:
        scores = [d["score"] for d in drives if d["eval"] == e["eval"]]
        assert e["fitness"] == pytest.approx(sum(scores) / 2) and e["scored_by"] == "drives"
        assert set(e["values"]) >= {"gas_cap", "brake_cap", "population", "generations", "mutation"}
    # an evaluation killed after one of its drives: the rerun drives only the other
    lines = (tmp_path / EVALS).read_text().splitlines()
    (tmp_path / EVALS).write_text("\n".join(lines[:1]) + "\n")
    kept = [d for d in drives if d["eval"] == 0 or d["seed"] == 50002]
    (tmp_path / DRIVES).write_text("".join(json.dumps(d) + "\n" for d in kept))
    assert main([*args, "--evals", "2"]) == 0
    again = read_json_lines(tmp_path / DRIVES)
    assert len(again) == 4 and [d["seed"] for d in again].count(50002) == 1
    assert read_evals(tmp_path / EVALS)[1]["fitness"] == pytest.approx(evals[1]["fitness"])
    best = load_config("tiny", tmp_path / "best.toml").planner
    assert best.gas_cap in (0.25, 0.3, 0.35, 0.4)
    table = (tmp_path / "marginals.md").read_text().splitlines()
    gas = [row for row in table if row.startswith("| gas_cap |")]
    assert sum(int(row.split("|")[5]) for row in gas) == 2  # every evaluation counted once per key
