"""worldplan index-results: each committed run stored once, in an index the headline reads through."""

import json
from pathlib import Path

import pytest

from worldplan.cli import main
from worldplan.config import ConfigError
from worldplan.evaluation import headline as headline_table
from worldplan.evaluation.records import paired, save_record
from worldplan.evaluation.results_index import INDEX, ResultsIndexError, build_index, check_index, write_index

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def run(name: str, scores: list[float], first: int = 8000) -> dict:
    trials = [{"trial": i, "seed": first + i, "score": s, "ms_per_decision_p50": 1.0} for i, s in enumerate(scores)]
    return {"name": name, "config": {"planner": {"name": "rhea"}}, "git": "abc1234", "mdrnn_sha256": "m" * 64,
            "trials": trials}


def compare_into(folder: Path, a: dict, b: dict) -> Path:
    """What ``worldplan compare --save`` writes beside the records: A-vs-B.json."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{a['name']}-vs-{b['name']}.json"
    path.write_text(json.dumps(paired(a, b), indent=1) + "\n")
    return path


def test_the_committed_index_is_current(capsys):
    assert main(["index-results", "--runs", str(RESULTS), "--check"]) == 0, capsys.readouterr().err
    index = json.loads((RESULTS / INDEX).read_text())
    carried = {c["path"]: c["carry"] for entry in index["runs"].values() for c in entry["carried"]}
    assert carried["from_nothing/weighted/round_00-baseline.json"] == "from_nothing/weighted/carry.json"
    assert index["runs"]["from_nothing/noise_free/round_02-select.json"]["carried"] == [
        {"path": "from_nothing/weighted/round_00-baseline.json", "carry": "from_nothing/weighted/carry.json",
         "sha256": index["runs"]["from_nothing/noise_free/round_02-select.json"]["carried"][0]["sha256"]}]
    # a comparison whose record beside it was a copy names the one kept
    assert index["comparisons"]["int8/road8-brake_cap0.3-seed0-vs-shipped-int8.json"] == {
        "a": "road8/road8-brake_cap0.3-seed0.json", "b": "road8-round1/shipped-int8.json"}


def test_a_run_saved_twice_is_refused_naming_both_files_but_a_carried_copy_is_listed(tmp_path, capsys):
    first = save_record(run("base", [500.0, 700.0]), tmp_path / "gas" / "base.json")
    # a carry-run directory's round 0 baseline: the same trials, needed where it is
    carry = tmp_path / "carried"
    (carry / "round_00-baseline.json").parent.mkdir()
    (carry / "round_00-baseline.json").write_text(json.dumps({"name": "round_00", "baseline": str(first),
                                                              "trials": run("x", [500.0, 700.0])["trials"]}, indent=1))
    rounds = {"0": {"kept": True, "check": "round_00-baseline.json"}}
    (carry / "carry.json").write_text(json.dumps({"run": "runs/c", "rounds": rounds}))
    index = build_index(tmp_path)
    assert list(index["runs"]) == ["gas/base.json"]
    entry = index["runs"]["gas/base.json"]
    assert entry["carried"][0]["path"] == "carried/round_00-baseline.json"
    assert entry["carried"][0]["carry"] == "carried/carry.json"
    assert (entry["name"], entry["tracks"], entry["mean"], entry["drove"]) == (
        "base", {"count": 2, "first_seed": 8000}, 600.0, {"planner": "rhea", "mdrnn_sha256": "m" * 64})

    again = save_record(run("base", [500.0, 700.0]), tmp_path / "prior" / "base.json")  # no carry.json needs it
    with pytest.raises(ResultsIndexError, match="hold the same run"):
        build_index(tmp_path)
    assert main(["index-results", "--runs", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert f"{first} and {again} hold the same run" in err
    assert not (tmp_path / INDEX).exists()  # nothing written


def test_a_changed_record_is_reported_stale_and_a_new_or_gone_one_too(tmp_path, capsys):
    record = save_record(run("a", [500.0, 700.0]), tmp_path / "a.json")
    save_record(run("b", [300.0, 400.0]), tmp_path / "old" / "b.json")
    assert main(["index-results", "--runs", str(tmp_path)]) == 0
    assert main(["index-results", "--runs", str(tmp_path), "--check"]) == 0
    capsys.readouterr()
    save_record(run("a", [500.0, 701.0]), record)  # driven again, or edited
    (tmp_path / "old" / "b.json").unlink()
    save_record(run("c", [1.0, 2.0]), tmp_path / "c.json")
    assert main(["index-results", "--runs", str(tmp_path), "--check"]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3  # one line per problem
    assert f"{record}: changed since it was indexed" in lines[0] and "worldplan index-results" in lines[0]
    assert f"{tmp_path / 'c.json'}: a record not in the index" in lines[1]
    assert f"{tmp_path / 'old' / 'b.json'}: indexed, but gone" in lines[2]
    write_index(tmp_path)
    assert check_index(tmp_path) == []


def test_the_index_of_an_unchanged_tree_rebuilds_byte_identical(tmp_path):
    a, b = run("select-base", [500.0, 700.0, 650.0]), run("select-new", [510.0, 690.0, 700.0])
    for name, record in (("z/select-base.json", a), ("a/select-new.json", b), ("m/expert.json", run("e", [900.0]))):
        save_record(record, tmp_path / name)
    compare_into(tmp_path / "a", a, b)  # its a is in another folder: found by name
    write_index(tmp_path)
    written = (tmp_path / INDEX).read_bytes()
    (tmp_path / INDEX).unlink()
    write_index(tmp_path)
    assert (tmp_path / INDEX).read_bytes() == written
    index = json.loads(written)
    assert list(index) == sorted(index) and "time" not in written.decode()
    assert index["comparisons"] == {"a/select-base-vs-select-new.json": {"a": "z/select-base.json",
                                                                         "b": "a/select-new.json"}}
    save_record(run("select-base", [1.0, 2.0, 3.0]), tmp_path / "y" / "select-base.json")  # another run, one name
    with pytest.raises(ResultsIndexError, match="its run 'select-base' is any of y/select-base.json, z/select"):
        build_index(tmp_path)


def test_the_headline_refuses_a_row_whose_record_is_not_indexed(tmp_path, capsys):
    save_record(run("indexed", [500.0, 700.0], first=0), tmp_path / "rows" / "indexed.json")
    manifest = tmp_path / "m.toml"
    rows = '[[row]]\nlabel = "indexed"\nruns = ["rows/indexed"]\nmodel = "a model"\n'
    manifest.write_text('index = "index.json"\n\n' + rows)
    with pytest.raises(ConfigError, match="index-results"):  # no index yet
        headline_table.collect_rows(headline_table.load_manifest(manifest), tmp_path, models=tmp_path / "none")
    write_index(tmp_path)
    found, _ = headline_table.collect_rows(headline_table.load_manifest(manifest), tmp_path, models=tmp_path / "none")
    assert found["indexed"]["mean"] == 600.0

    save_record(run("later", [100.0, 200.0], first=0), tmp_path / "rows" / "later.json")  # not indexed
    manifest.write_text('index = "index.json"\n\n' + rows + '[[row]]\nlabel = "later"\nruns = ["rows/later"]\n'
                        'model = "a model"\n')
    args = ["headline", "--manifest", str(manifest), "--runs", str(tmp_path), "--out", str(tmp_path / "out"),
            "--models", str(tmp_path / "none")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{tmp_path / 'rows' / 'later.json'} is not in the records' index" in err[0]
    assert f"worldplan index-results --runs {tmp_path}" in err[0] and not (tmp_path / "out").exists()
    write_index(tmp_path)
    save_record(run("indexed", [500.0, 710.0], first=0), tmp_path / "rows" / "indexed.json")  # changed after
    with pytest.raises(ConfigError, match="indexed.json changed since the records' index was written"):
        headline_table.collect_rows(headline_table.load_manifest(manifest), tmp_path, models=tmp_path / "none")
    manifest.write_text(manifest.read_text().replace('index = "index.json"\n', ""))  # no index named: as before
    found, _ = headline_table.collect_rows(headline_table.load_manifest(manifest), tmp_path, models=tmp_path / "none")
    assert found["indexed"]["mean"] == 605.0
