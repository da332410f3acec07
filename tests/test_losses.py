"""The loss accounting: each track's 1000 - score split into tiles missed and frames spent."""

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from worldplan.cli import main
from worldplan.config import EnvConfig, ExpertConfig
from worldplan.env import make_env
from worldplan.env.privileged import PrivilegedView
from worldplan.evaluation import expert_tracks, losses
from worldplan.evaluation.records import RecordError, load_run

RESULTS = Path(__file__).parents[1] / "benchmarks" / "results"
SHIPPED = RESULTS / "road8" / "road8-brake_cap0.3-seed0.json"  # road8, shipped until 2026-12-20, tracks 0-99
EXPERT = RESULTS / "expert" / "expert-seed0.json"  # the expert on the same tracks
OLD = RESULTS / "headline" / "rhea-preliminary-random.json"  # from before the benchmark recorded the grass
SHORT = replace(EnvConfig(), time_limit=80)  # 30 steps after the zoom frames


def test_the_games_formula_explains_every_recorded_score_to_its_rounding():
    run = load_run(SHIPPED)
    zoom = run["config"]["env"]["zoom_frames"]
    for trial in run["trials"]:
        split = losses.split_loss(trial, zoom)
        assert sum(split[key] for key in losses.PARTS) == pytest.approx(split["loss"], abs=1e-9)
        assert abs(split["unexplained"]) < 1e-3  # the score is recorded to 3 decimals
        assert split["tiles_corner"] == split["tiles_straight"] == 0  # where: not recorded, not guessed
        assert split["tiles_unplaced"] == pytest.approx(1000 * (1 - trial["tiles_visited"] / trial["track_tiles"]))
        assert split["frames_other"] == pytest.approx(0.1 * (zoom + trial["steps"] - trial["grass_steps"]
                                                             - trial["backwards_steps"]))


def test_a_track_with_every_tile_driven_loses_only_frames():
    laps = [t for t in load_run(EXPERT)["trials"] if t["tiles_visited"] == t["track_tiles"]]
    assert laps
    for trial in laps:
        split = losses.split_loss(trial, 50, np.zeros(trial["track_tiles"], dtype=bool))
        assert all(split[key] == 0 for key in losses.TILE_PARTS)
        assert split["loss"] == pytest.approx(0.1 * (50 + trial["steps"]), abs=1e-3)
        assert losses.levers(trial)["tiles"] == losses.levers(trial)["wrong_way"] == 0


def centre_line_turn(centre: np.ndarray, tile: int, half: int) -> float:
    """The angle between the road's direction half tiles before ``tile`` and half tiles after it,
    from the centre-line points alone."""
    n = len(centre)
    before = centre[(tile - half + 1) % n] - centre[(tile - half) % n]
    after = centre[(tile + half + 1) % n] - centre[(tile + half) % n]
    return float(np.arccos(np.clip(before @ after / np.linalg.norm(before) / np.linalg.norm(after), -1, 1)))


def test_corners_of_a_regenerated_track_hold_its_sharp_turns_and_not_its_straights():
    cfg = EnvConfig()
    corners = expert_tracks.track_corners(cfg, [0])[0]
    env = make_env(cfg)
    env.reset(seed=0)
    centre = np.array(PrivilegedView(env).track().centre)
    env.close()
    assert len(corners) == len(centre) == 319 and 0.1 < corners.mean() < 0.6
    turns = np.array([centre_line_turn(centre, i, 6) for i in range(len(centre))])
    sharpest = int(np.argmax(turns))
    assert turns[sharpest] > 1.5 and corners[sharpest - 2:sharpest + 3].all()  # the hairpin, both sides of it
    assert 100 <= sharpest <= 120  # track 0's sharpest turn, about a third of the way round
    straights = [i for i in range(len(centre)) if max(centre_line_turn(centre, i, h) for h in (3, 6, 12)) < 0.05]
    assert straights and not corners[straights].any()


def test_the_expert_record_is_resumable_and_a_second_call_drives_nothing(tmp_path, monkeypatch):
    path = tmp_path / "expert.json"
    first = expert_tracks.expert_record(path, [3, 1], SHORT, ExpertConfig(), progress=False)
    assert [t["seed"] for t in first["trials"]] == [1, 3] and load_run(path)["trials"] == first["trials"]
    for trial in first["trials"]:
        assert trial["steps"] == 30 and len(trial["missed_tiles"]) == trial["track_tiles"] - trial["tiles_visited"]
        assert {"grass_steps", "backwards_steps", "ms_per_decision_p50"} <= trial.keys()
    driven = []
    real = expert_tracks.drive_expert_track
    monkeypatch.setattr(expert_tracks, "drive_expert_track",
                        lambda env, expert, seed: driven.append(seed) or real(env, expert, seed))
    assert expert_tracks.expert_record(path, [1, 3], SHORT, ExpertConfig(), progress=False) == first
    assert driven == []
    assert [t["seed"] for t in expert_tracks.expert_record(path, [1, 2, 3], SHORT, ExpertConfig(),
                                                           progress=False)["trials"]] == [1, 2, 3]
    assert driven == [2]
    with pytest.raises(RecordError, match="env.time_limit = 80, not 90"):
        expert_tracks.expert_record(path, [1], replace(SHORT, time_limit=90), ExpertConfig(), progress=False)


def test_recorded_missed_tiles_split_between_corners_and_straights(tmp_path):
    trial = expert_tracks.expert_record(tmp_path / "e.json", [0], SHORT, ExpertConfig(), progress=False)["trials"][0]
    corners = expert_tracks.track_corners(SHORT, [0])[0]
    split = losses.split_loss(trial, SHORT.zoom_frames, corners)
    per_tile = 1000 / trial["track_tiles"]
    assert split["tiles_corner"] == pytest.approx(per_tile * corners[trial["missed_tiles"]].sum())
    assert split["tiles_corner"] + split["tiles_straight"] == pytest.approx(per_tile * len(trial["missed_tiles"]))
    assert split["tiles_corner"] > 0 and split["tiles_straight"] > 0 and split["tiles_unplaced"] == 0
    assert abs(split["unexplained"]) < 1e-3


def test_the_accounting_pairs_the_agent_with_the_expert_and_names_the_lever(tmp_path, capsys):
    expert = tmp_path / "expert.json"
    shutil.copy(EXPERT, expert)
    out = tmp_path / "losses"
    assert main(["losses", str(SHIPPED), "--expert", str(expert), "--out", str(out), "--no-progress"]) == 0
    assert "worth most" in capsys.readouterr().out
    result = json.loads((out / "losses.json").read_text())
    assert result["tracks"] == 100 and result["worth_most"] in losses.CAUSES
    for track in result["per_track"]:
        for side in ("agent", "expert"):
            row = track[side]
            assert sum(row[key] for key in losses.PARTS) == pytest.approx(row["loss"], abs=1e-9)
        assert track["agent"]["levers"]["expert"] == pytest.approx(track["expert"]["score"] - track["agent"]["score"])
    assert result["expert_summary"]["where_recorded"] == 100 and result["agent_summary"]["where_recorded"] == 0
    table = (out / "losses.md").read_text()
    assert "| tiles missed on corners | not recorded |" in table and (out / "losses.png").stat().st_size > 10_000
    assert expert.read_bytes() == EXPERT.read_bytes()  # nothing driven


@pytest.mark.parametrize("make_argv, says", [
    (lambda tmp: [str(tmp / "no-such-record.json")], "no finished trials"),
    (lambda tmp: [str(OLD)], "lacks grass_steps, backwards_steps"),
    (lambda tmp: [str(SHIPPED), "--expert", str(tmp)], "is a directory"),
])
def test_bad_input_is_a_one_line_error(make_argv, says, tmp_path, capsys):
    assert main(["losses", *make_argv(tmp_path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0] and err[0].startswith("worldplan losses: error:"), err
