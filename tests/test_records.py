"""Compact benchmark records: what the docs' tables regenerate from."""

import json

import numpy as np
import pytest

from worldplan.evaluation.records import RecordError, load_run, paired, save_record, summarise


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
    assert s["median"] == 100.0 and s["ms_per_decision"] == 31.0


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
