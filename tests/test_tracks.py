"""The test tracks (seeds 9,000,000-9,000,099) only report: collecting, learning, tuning, selecting,
gating and shipping on them is refused in one line, before anything is written; benchmarking and
comparing without a gate read them."""

import json

import numpy as np
import pytest

from worldplan.cli import main
from worldplan.config import ConfigError
from worldplan.data.episode import Episode, episode_file, save_episode
from worldplan.evaluation.records import save_record
from worldplan.recipe import parse_recipe
from worldplan.tracks import SELECTION, TEST, VALIDATION, TestTrackError, on_test_set, refuse_test_range


def test_the_three_sets_are_apart_and_the_rule_names_the_first_test_track():
    assert (SELECTION.first, SELECTION.count, VALIDATION.first, VALIDATION.count) == (8000, 20, 0, 100)
    assert TEST.first == 9_000_000 and TEST.last == 9_000_099 and len(TEST.seeds()) == 100
    for a, b in ((SELECTION, VALIDATION), (SELECTION, TEST), (VALIDATION, TEST)):
        assert not set(a.seeds()) & set(b.seeds())
    assert on_test_set([5, 9_000_050, 9_000_100, 8_999_999, 9_000_000]) == [9_000_000, 9_000_050]
    refuse_test_range(8_999_900, 100, "x")  # ends one short of the test set
    refuse_test_range(9_000_100, 10**6, "x")  # starts one past it
    with pytest.raises(TestTrackError, match=r"1 of the tracks for tuning \(seed 9,000,000 first\)"):
        refuse_test_range(8_999_901, 100, "tuning")
    with pytest.raises(TestTrackError, match="seed 9,000,000 first"):
        refuse_test_range(0, 10**9, "everything")  # no loop over a billion seeds


def _refused(argv, capsys) -> str:
    """The one line a refused command prints (exit 2), after the line naming the --model it was given."""
    assert main(argv) == 2
    lines = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith("using model ")]
    assert len(lines) == 1, lines
    assert "test tracks (9,000,000-9,000,099), which only report" in lines[0]
    return lines[0]


def test_collecting_on_a_test_track_is_refused_before_anything_is_written(tmp_path, capsys):
    out = tmp_path / "data"
    line = _refused(["collect", "--preset", "tiny", "--seed", "8999999", "--out", str(out)], capsys)
    assert "collecting data" in line and not out.exists()


def _episodes(folder, seeds, policy="brownian"):
    """Tiny valid episodes (3 steps of grey frames) that claim to be of tracks ``seeds``."""
    folder.mkdir(parents=True)
    for i, seed in enumerate(seeds):
        t = 3
        save_episode(Episode(np.full((t + 1, 64, 64, 3), 100, np.uint8), np.zeros((t, 3), np.float32),
                             np.zeros(t, np.float32), np.zeros(t, bool), np.r_[np.zeros(t - 1, bool), True],
                             meta={"seed": seed, "policy": policy, "start": "default", "length": t}),
                     folder / episode_file(i))
    return folder


def test_learning_from_an_episode_of_a_test_track_is_refused(tmp_path, capsys):
    data = _episodes(tmp_path / "data", [7, 9_000_003, 8])
    out = tmp_path / "vae"
    line = _refused(["train-vae", "--preset", "tiny", str(data), "--out", str(out), "--no-progress"],
                    capsys)
    assert "learning from" in line and "seed 9,000,003" in line and not out.exists()  # nothing written


def test_tuning_on_test_tracks_is_refused_before_the_run_directory_exists(tiny_checkpoints, tmp_path, capsys):
    out = tmp_path / "tune"
    line = _refused(["tune", "--preset", "tiny", "--model", str(tiny_checkpoints[0].parent), "--out", str(out),
                     "--no-progress", "--set", "tune.fitness='drives'", "--set", "tune.drive_seed=8999990",
                     "--evals", "3", "--set", "tune.drive_tracks=4"], capsys)
    assert "tuning the planner" in line and not out.exists()


def test_iterate_chooses_no_round_on_test_tracks(tmp_path, capsys):
    out = tmp_path / "iterate"
    line = _refused(["iterate", "--preset", "tiny", "--out", str(out), "--no-progress",
                     "--set", "iterate.benchmark_seed=9000090"], capsys)
    assert "choosing the rounds to keep" in line and not out.exists()


def test_a_recipe_selects_on_no_test_track():
    text = ('[recipe]\nname = "r"\nwork = "runs/r"\n[selection]\nfirst_seed = 9000000\n'
            '[[stage]]\nname = "s"\nselect = {model = "m", out = "{work}/s"}\n')
    with pytest.raises(ConfigError, match=r"\[selection\].*test tracks"):
        parse_recipe(text)


def _record(path, seeds, shift=0.0):
    trials = [{"trial": i, "seed": s, "score": 500.0 + 3 * (i % 5) + shift + (i % 2), "ms_per_decision_p50": 30.0}
              for i, s in enumerate(seeds)]
    return save_record({"name": path.stem, "config": {}, "git": "x", "vae": None, "mdrnn": None, "trials": trials},
                       path)


def test_the_gate_refuses_test_tracks_and_a_comparison_without_it_reports_them(tmp_path, capsys):
    seeds = list(TEST.seeds())
    a, b = _record(tmp_path / "a.json", seeds), _record(tmp_path / "b.json", seeds, shift=50.0)
    assert main(["compare", str(a), str(b), "--save", str(tmp_path / "records")]) == 0  # reporting
    capsys.readouterr()
    assert main(["compare", str(a), str(b), "--min-tracks", "100", "--min-se", "2"]) == 1
    err = capsys.readouterr().err
    assert "gate: 100 of the tracks paired (seed 9,000,000 first) are the test tracks" in err
    saved = json.loads((tmp_path / "records/a-vs-b.json").read_text())
    assert saved["seeds"] == seeds  # the comparison says which tracks it paired
    # the same records on the validation tracks pass the same gate
    a, b = _record(tmp_path / "c.json", VALIDATION.seeds()), _record(tmp_path / "d.json", VALIDATION.seeds(), 50.0)
    assert main(["compare", str(a), str(b), "--min-tracks", "100", "--min-se", "2"]) == 0
