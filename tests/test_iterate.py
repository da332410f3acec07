"""The iterative trainer: two tiny rounds end to end, then a rerun that redoes nothing."""

import json

import pytest

from worldplan.cli import main
from worldplan.data.dataset import Dataset

FAST = ["--set", "env.time_limit=110", "--set", "train_vae.epochs=1", "--set", "train_mdrnn.epochs=2",
        "--set", "iterate.benchmark_trials=1", "--set", "iterate.model_test_steps=10"]


@pytest.mark.slow
def test_two_rounds_end_to_end_and_resume(tmp_path, capsys):
    out = tmp_path / "it"
    assert main(["iterate", "--preset", "tiny", "--out", str(out), "--no-progress", *FAST]) == 0
    rounds = [json.loads(line) for line in (out / "rounds.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rounds] == [0, 1]
    assert rounds[1]["frames"] > rounds[0]["frames"]  # round 1 trained on the agent's data too
    agent_data = Dataset([out / "data/round_01"])
    assert {e.meta["policy"] for e in agent_data} == {"agent"} and len(agent_data) == 2
    assert {e.meta["policy"] for e in Dataset([out / "data/round_00"])} == {"brownian"}
    for r in ("round_00", "round_01"):
        for part in ("vae/model.pt", "mdrnn/model.pt", "model_test/model_test.json", "benchmark/trials.jsonl"):
            assert (out / r / part).is_file(), f"{r}/{part}"
    assert list((out / "tb").glob("events.out.tfevents.*"))
    capsys.readouterr()
    before = (out / "rounds.jsonl").read_text()
    assert main(["iterate", "--preset", "tiny", "--out", str(out), "--no-progress", *FAST]) == 0
    assert (out / "rounds.jsonl").read_text() == before  # finished rounds are not redone
    assert "round" in capsys.readouterr().out
