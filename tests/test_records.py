"""Compact benchmark records: what the docs' tables regenerate from."""

import json

import numpy as np
import pytest

from worldplan.evaluation.records import (
    RecordError,
    driving_table,
    load_run,
    paired,
    save_record,
    score_matrix,
    subset_agreement,
    summarise,
)


def write_run(path, scores, seeds=None, extra=None):
    path.mkdir(parents=True)
    lines = [{"trial": i, "seed": s, "score": x, "tiles_visited": 10, "track_tiles": 300, "steps": 950,
              "ms_per_decision_p50": 30.0 + i, "longest_still_steps": 150 * (x < 0), "config": {"planner": {"x": 1}},
              "bulky": "not kept"} | (extra or {})
             for i, (s, x) in enumerate(zip(seeds or range(len(scores)), scores, strict=False))]
    (path / "trials.jsonl").write_text("\n".join(json.dumps(t) for t in lines) + "\nnot json\n")
    return path


def test_a_run_directory_and_its_record_give_the_same_table(tmp_path):
    run = load_run(write_run(tmp_path / "a", [100.0, -20.0, 950.0]))
    assert run["config"] == {"planner": {"x": 1}} and "bulky" not in run["trials"][0]
    again = load_run(save_record(run, tmp_path / "records/a.json"))
    assert again == run
    s = summarise(again["trials"])
    assert (s["tracks"], s["below_0"], s["below_100"], s["solved"], s["still_over_100"]) == (3, 1, 1, 1, 1)
    assert s["median"] == 100.0 and s["ms_per_decision"] == 31.0 and s["precisions"] == ["not recorded"]
    assert summarise([t | {"precision": "int8"} for t in again["trials"]])["precisions"] == ["int8"]
    assert s["tiles_pct"] is None  # these trials recorded no grass steps
    driven = summarise([t | {"grass_steps": g, "tiles_visited": v} for t, g, v in
                        zip(again["trials"], (150, 950, 0), (80, 0, 300), strict=True)])
    assert driven["tiles_pct"] == pytest.approx(100 * 380 / 900) and driven["grass_steps"] == pytest.approx(1100 / 3)
    assert driven["tiles_per_road_step"] == pytest.approx(380 / 1750) and driven["laps"] == 1
    assert driven["all_tiles"] == 1 and driven["wrong_way_pct"] is None  # no backwards steps recorded
    backwards = summarise([t | {"grass_steps": g, "tiles_visited": v, "backwards_steps": b} for t, g, v, b in
                           zip(again["trials"], (150, 950, 0), (80, 0, 300), (35, 0, 0), strict=True)])
    assert backwards["wrong_way_pct"] == pytest.approx(100 * 35 / 1750)
    assert "| 1 | 2.0% |" in driving_table([("turned", backwards)])[2]
    assert driven["mean_gas"] is None and "| - | - | - | - |" in driving_table([("older", driven)])[2]
    pedals = [{"road_speed": v, "mean_gas": g, "brake_pct": b, "reversals_per_100": r}
              for v, g, b, r in ((40.0, 0.1, 10.0, 2.0), (60.0, 0.2, 30.0, 4.0), (50.0, 0.3, 20.0, 6.0))]
    measured = summarise([t | {"grass_steps": 0} | p for t, p in zip(again["trials"], pedals, strict=True)])
    assert (measured["road_speed"], measured["mean_gas"], measured["brake_pct"], measured["reversals_per_100"]) == \
        pytest.approx((50.0, 0.2, 20.0, 4.0))
    assert driving_table([("new", measured)])[2].endswith("| 50.0 | 0.200 | 20.0% | 4.0 |")
    assert summarise([t | p for t, p in zip(again["trials"], [{}] + pedals[1:], strict=True)])["mean_gas"] is None
    all_grass = [p | {"road_speed": None} if i == 0 else p for i, p in enumerate(pedals)]  # a track never on the road
    no_road = summarise([t | {"grass_steps": 0} | p for t, p in zip(again["trials"], all_grass, strict=True)])
    assert no_road["road_speed"] is None and driving_table([("x", no_road)])[2].endswith("| - | 0.200 | 20.0% | 4.0 |")


def test_a_run_names_its_model_bytes_only_when_every_trial_drove_the_same(tmp_path):
    same = {"vae_sha256": "a" * 64, "mdrnn_sha256": "b" * 64}
    run = load_run(write_run(tmp_path / "same", [1.0, 2.0], extra=same))
    assert (run["vae_sha256"], run["mdrnn_sha256"]) == ("a" * 64, "b" * 64)
    older = write_run(tmp_path / "older", [1.0, 2.0])  # a run resumed across the change: some trials unhashed
    with (older / "trials.jsonl").open("a") as f:
        f.write(json.dumps({"trial": 2, "seed": 2, "score": 3.0, "ms_per_decision_p50": 30.0} | same) + "\n")
    assert load_run(older)["mdrnn_sha256"] is None
    mixed = write_run(tmp_path / "mixed", [1.0], extra=same)
    with (mixed / "trials.jsonl").open("a") as f:
        f.write(json.dumps({"trial": 1, "seed": 1, "score": 3.0, "ms_per_decision_p50": 30.0,
                            "vae_sha256": "a" * 64, "mdrnn_sha256": "c" * 64}) + "\n")
    with pytest.raises(RecordError, match="2 different files"):
        load_run(mixed)


def test_paired_compares_only_the_shared_tracks(tmp_path):
    a = load_run(write_run(tmp_path / "a", [100.0, 200.0, 300.0, 400.0]))
    b = load_run(write_run(tmp_path / "b", [150.0, 180.0, 330.0], seeds=[0, 1, 2]))
    result = paired(a, b)
    assert result["tracks"] == 3 and result["b_higher"] == 2
    assert result["difference_mean"] == pytest.approx((50 - 20 + 30) / 3)
    assert result["difference_se"] == pytest.approx(float(np.std([50, -20, 30], ddof=1)) / 3 ** 0.5)
    assert result["a_summary"]["mean"] == 200.0


def test_empty_or_foreign_records_are_refused(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(RecordError, match="no finished trials"):
        load_run(tmp_path / "empty")
    (tmp_path / "x.json").write_text("[1, 2]")
    with pytest.raises(RecordError, match="not a benchmark record"):
        load_run(tmp_path / "x.json")


def test_a_record_whose_trials_lack_a_field_is_refused(tmp_path):
    run = load_run(write_run(tmp_path / "a", [1.0, 2.0]))
    del run["trials"][1]["ms_per_decision_p50"]
    with pytest.raises(RecordError, match="lacks one of"):
        load_run(save_record(run, tmp_path / "a.json"))


def test_subset_agreement_ranks_runs_that_differ_and_refuses_sizes_beyond_the_tracks():
    rng = np.random.default_rng(0)
    noise = rng.normal(0, 50, (1, 100))
    # three runs on the same tracks, 100 apart: every subset ranks them; a fourth equal to the third
    # except for noise of its own is not resolved against it
    scores = np.concatenate([noise + 100, noise + 200, noise + 300, noise + 300 + rng.normal(0, 1, (1, 100))])
    result = subset_agreement(scores, [1, 10, 100], draws=50)
    assert result["pairs"] == 6 and result["resolved_pairs"] == 5
    for row in result["rows"]:
        assert row["pair_sign_agreement"] == 1.0 and row["closest_pair_sign_agreement"] == 1.0
    assert result["rows"][-1]["spearman_mean"] > 0.7
    with pytest.raises(RecordError, match="101 tracks"):
        subset_agreement(scores, [101])


def test_score_matrix_keeps_the_tracks_every_run_finished(tmp_path):
    a = load_run(write_run(tmp_path / "a", [1.0, 2.0, 3.0], seeds=[5, 6, 7]))
    b = load_run(write_run(tmp_path / "b", [10.0, 30.0], seeds=[7, 5]))
    scores, seeds = score_matrix([a, b])
    assert seeds == [5, 7] and scores.tolist() == [[1.0, 3.0], [30.0, 10.0]]
    with pytest.raises(RecordError, match="fewer than 2"):
        score_matrix([a, load_run(write_run(tmp_path / "c", [0.0], seeds=[9]))])


def test_records_name_models_inside_the_working_directory_relative_to_it(tmp_path, monkeypatch):
    from worldplan.files import shown_path

    (tmp_path / "src").mkdir()
    monkeypatch.chdir(tmp_path)
    assert shown_path(tmp_path / "src" / "vae.pt") == "src/vae.pt"  # not this machine's absolute path
    assert shown_path("src/vae.pt") == "src/vae.pt"
    assert shown_path("/elsewhere/vae.pt") == "/elsewhere/vae.pt"
