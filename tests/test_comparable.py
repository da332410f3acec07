"""A comparison refuses what is not comparable, in one line, and a gate never passes a difference of
zero: the same run twice, a record listing a track twice, runs of other env settings or precision
(unless allowed, and then the record says so); a full disk names its file and destroys no record."""

import errno
import json

import pytest

from worldplan.cli import main
from worldplan.config import load_config
from worldplan.evaluation.records import save_record

ENV = load_config().to_dict()["env"]


def _record(path, scores, env=None, precision="int8", seeds=None, cpu="AMD EPYC [avx2 avx512f avx512_vnni]"):
    seeds = list(range(len(scores))) if seeds is None else seeds
    trials = [{"trial": i, "seed": seed, "score": s, "ms_per_decision_p50": 30.0, "precision": precision, "cpu": cpu}
              for i, (seed, s) in enumerate(zip(seeds, scores, strict=True))]
    return save_record({"name": path.stem, "config": {"env": env or ENV, "planner": {}}, "git": "x", "vae": None,
                        "mdrnn": None, "trials": trials}, path)


def _scores(shift=0.0, n=100):
    return [400.0 + 50 * (i % 7) + shift + 9 * (i % 3) for i in range(n)]


def _one_line(argv, capsys, code=2) -> str:
    assert main(argv) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_the_same_run_twice_is_refused_and_passes_no_gate(tmp_path, capsys):
    a = _record(tmp_path / "a.json", _scores())
    b = _record(tmp_path / "b.json", _scores())  # a planner key nobody reads: identical trials
    line = _one_line(["compare", str(a), str(a), "--min-tracks", "100", "--min-se", "2"], capsys)
    assert "scored the same on all 100 tracks" in line
    assert "scored the same" in _one_line(["compare", str(a), str(b), "--min-tracks", "100", "--min-se", "2"], capsys)


def test_a_record_that_lists_a_track_twice_is_refused(tmp_path, capsys):
    a = _record(tmp_path / "a.json", _scores(n=100))
    half = list(range(50))  # a gain on 50 tracks, each listed twice, would pass as 100
    b = _record(tmp_path / "b.json", _scores(30.0, 50) * 2, seeds=half + half)
    line = _one_line(["compare", str(a), str(b), "--min-tracks", "100", "--min-se", "2"], capsys)
    assert "b lists track 0 twice" in line


@pytest.mark.parametrize("other, said", [
    ({"env": ENV | {"time_limit": 500}}, "env.time_limit: 1000 against 500"),
    ({"env": ENV | {"zoom_frames": 0}}, "env.zoom_frames: 50 against 0"),
    ({"precision": "float32"}, "precision: int8 against float32"),
    ({"cpu": "AMD EPYC [avx2]"}, "precision: int8 against int8 with 7-bit activations"),
])
def test_runs_driven_differently_are_refused_unless_allowed_and_then_the_record_says_so(tmp_path, capsys, other,
                                                                                         said):
    a = _record(tmp_path / "a.json", _scores())
    b = _record(tmp_path / "b.json", _scores(40.0), **other)
    line = _one_line(["compare", str(a), str(b), "--min-tracks", "100", "--min-se", "2"], capsys)
    assert "not comparable" in line and said in line and "--allow-different" in line
    assert main(["compare", str(a), str(b), "--save", str(tmp_path / "rec"), "--allow-different"]) == 0
    assert said in capsys.readouterr().out
    assert json.loads((tmp_path / "rec/a-vs-b.json").read_text())["allowed_differences"] == [said]


def test_the_renderer_is_no_difference(tmp_path, capsys):
    a = _record(tmp_path / "a.json", _scores())
    b = _record(tmp_path / "b.json", _scores(40.0), env=ENV | {"renderer": "gymnasium"})
    assert main(["compare", str(a), str(b), "--min-tracks", "100", "--min-se", "2"]) == 0


def test_a_full_disk_names_the_file_and_keeps_the_record_before(tmp_path, capsys, monkeypatch):
    a = _record(tmp_path / "a.json", _scores())
    b = _record(tmp_path / "b.json", _scores(40.0))
    saved = tmp_path / "rec"
    assert main(["compare", str(a), str(b), "--save", str(saved)]) == 0
    before = {p.name: p.read_bytes() for p in saved.iterdir()}
    capsys.readouterr()
    c = _record(tmp_path / "b2.json", _scores(60.0))
    (tmp_path / "b.json").write_bytes(c.read_bytes())  # a new run b, saved over the old one

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("worldplan.files.os.fsync", full)
    line = _one_line(["compare", str(a), str(b), "--save", str(saved)], capsys)
    assert "No space left on device" in line and str(saved / "a.json") in line
    assert {p.name: p.read_bytes() for p in saved.iterdir()} == before  # nothing destroyed, nothing half written


def test_a_run_that_repeats_compares_when_asked_and_never_passes_the_gate(tmp_path, capsys):
    a = _record(tmp_path / "a.json", _scores())
    b = _record(tmp_path / "b.json", _scores())
    assert main(["compare", str(a), str(b), "--allow-identical", "--save", str(tmp_path / "rec")]) == 0
    assert json.loads((tmp_path / "rec/a-vs-b.json").read_text())["identical"] is True
    capsys.readouterr()
    line = _one_line(["compare", str(a), str(b), "--allow-identical", "--min-tracks", "100", "--min-se", "2"],
                     capsys, code=1)
    assert "scored the same on every track: no difference passes the gate" in line


def test_an_allowed_difference_never_passes_the_gate(tmp_path, capsys):
    a = _record(tmp_path / "a.json", _scores())
    b = _record(tmp_path / "b.json", _scores(40.0), precision="float32")
    line = _one_line(["compare", str(a), str(b), "--allow-different", "--min-tracks", "100", "--min-se", "2"],
                     capsys, code=1)
    assert "the gate needs the same env and precision" in line
