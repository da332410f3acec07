"""What a model learned from travels with it, and a random-only run refuses the simulator's drivers."""

import json

import numpy as np
import pytest
import torch

from worldplan.cli import main
from worldplan.data.dataset import Dataset
from worldplan.data.episode import Episode, episode_file, load_episode, save_episode
from worldplan.data.lineage import (
    NotRandomOnly,
    dataset_lineage,
    merged,
    model_lineage,
    refuse_privileged_model,
    totals,
)
from worldplan.models.checkpoint import save_model
from worldplan.models.mdrnn import MDRNN
from worldplan.models.vae import ConvVAE


def _episodes(folder, policies, steps=6):
    """Tiny valid episodes of grey frames, one per policy named."""
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i, policy in enumerate(policies):
        frames = rng.integers(90, 110, size=(steps + 1, 64, 64, 3), dtype=np.uint8)
        save_episode(Episode(frames, np.zeros((steps, 3), np.float32), np.full(steps, -0.1, np.float32),
                             np.zeros(steps, bool), np.r_[np.zeros(steps - 1, bool), True],
                             meta={"seed": 100 + i, "policy": policy, "start": "default", "length": steps}),
                     folder / episode_file(i))
    return folder


def test_a_dataset_lineage_counts_by_policy_and_its_hash_follows_the_content(tmp_path):
    data = _episodes(tmp_path / "data", ["brownian", "brownian", "expert"])
    lineage = dataset_lineage(Dataset([data]))
    assert lineage["complete"] and len(lineage["data"]) == 1
    entry = lineage["data"][0]
    assert (entry["episodes"], entry["frames"]) == (3, 18)
    assert entry["by_policy"] == {"brownian": {"episodes": 2, "frames": 12}, "expert": {"episodes": 1, "frames": 6}}
    assert totals(lineage)["random_only"] is False
    again = dataset_lineage(Dataset([data]))["data"][0]["sha256"]
    assert again == entry["sha256"]  # the same files, the same hash
    episode = load_episode(data / episode_file(0))
    episode.rewards[0] = 3.0  # collected again under the same name, with other content
    save_episode(episode, data / episode_file(0))
    assert dataset_lineage(Dataset([data]))["data"][0]["sha256"] != entry["sha256"]


def test_a_models_lineage_joins_its_parents_once_and_an_unknown_parent_leaves_it_incomplete(tmp_path):
    a = dataset_lineage(Dataset([_episodes(tmp_path / "a", ["brownian", "brownian"])]))
    b = dataset_lineage(Dataset([_episodes(tmp_path / "b", ["agent", "agent"])]))
    both = merged(b, [a, a])
    assert [e["dir"] for e in both["data"]] == [str(tmp_path / "b"), str(tmp_path / "a")] and both["complete"]
    t = totals(both)
    assert (t["episodes"], t["frames"], t["random_only"]) == (4, 24, True)
    assert totals(merged(b, [None]))["random_only"] is None  # a parent from before lineages: not known


def test_training_writes_the_lineage_into_the_checkpoint_and_eval(tmp_path, capsys):
    data = _episodes(tmp_path / "data", ["brownian"] * 3 + ["agent"])
    out = tmp_path / "vae"
    assert main(["train-vae", "--preset", "tiny", str(data), "--out", str(out), "--no-progress", "--random-only",
                 "--set", "train_vae.epochs=1", "--set", "train_vae.batches_per_epoch=1"]) == 0
    assert "learned from 24 real frames (agent 1 episodes / 6 frames, brownian 3 episodes / 18 frames): random " \
           "data only" in capsys.readouterr().out
    lineage = model_lineage(out / "model.pt")
    assert totals(lineage)["by_policy"]["brownian"] == {"episodes": 3, "frames": 18}
    assert json.loads((out / "eval.json").read_text())["lineage"]["totals"]["random_only"] is True


def _refused(argv, capsys) -> str:
    assert main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_a_random_only_trainer_refuses_an_expert_episode_in_one_line(tmp_path, capsys):
    data = _episodes(tmp_path / "data", ["brownian", "noisy_expert", "brownian"])
    out = tmp_path / "vae"
    line = _refused(["train-vae", "--preset", "tiny", str(data), "--out", str(out), "--no-progress",
                     "--random-only"], capsys)
    assert "is random-only" in line and "'noisy_expert', which reads the simulator" in line
    assert not (out / "model.pt").exists()


def test_a_random_only_iterate_refuses_expert_data_and_models_that_learned_from_it(tmp_path, capsys):
    torch.manual_seed(0)
    vae, mdrnn = tmp_path / "vae.pt", tmp_path / "mdrnn.pt"
    save_model(vae, ConvVAE(32))
    save_model(mdrnn, MDRNN(32, 16, 3))
    expert_data = _episodes(tmp_path / "expert", ["brownian", "expert"])
    args = ["iterate", "--preset", "tiny", "--model", str(tmp_path), "--no-progress", "--accept-vae",
            "--set", "iterate.random_only=true", "--set", "planner.value_weight=0"]
    out = tmp_path / "run"
    line = _refused([*args, "--data", str(expert_data), "--out", str(out)], capsys)
    assert "this iterate run is random-only" in line and "'expert'" in line and not out.exists()
    # a model whose lineage holds the expert is refused too, whatever data comes with it
    random_data = _episodes(tmp_path / "random", ["brownian", "brownian"])
    lineage = dataset_lineage(Dataset([expert_data]))
    save_model(mdrnn, MDRNN(32, 16, 3), meta={"lineage": lineage})
    line = _refused([*args, "--data", str(random_data), "--out", str(out)], capsys)
    assert f"{mdrnn} learned from episodes driven by 'expert'" in line and not out.exists()


def test_a_model_from_before_lineages_is_taken_as_declared_with_a_warning(tmp_path):
    path = tmp_path / "old.pt"
    save_model(path, ConvVAE(32))
    said = []
    refuse_privileged_model(path, "this run", said.append)
    assert said and "predates lineages" in said[0]
    save_model(path, ConvVAE(32), meta={"lineage": {"data": [{"dir": "d", "episodes": 1, "frames": 5, "sha256": "x",
                                                              "by_policy": {"expert": {"episodes": 1, "frames": 5}}}],
                                                    "complete": True}})
    with pytest.raises(NotRandomOnly, match="learned from episodes driven by 'expert'"):
        refuse_privileged_model(path, "this run", said.append)


def test_a_resume_on_data_collected_again_with_other_content_is_refused(tmp_path, capsys):
    data = _episodes(tmp_path / "data", ["brownian"] * 4)
    out = tmp_path / "vae"
    args = ["train-vae", "--preset", "tiny", str(data), "--out", str(out), "--no-progress",
            "--set", "train_vae.batches_per_epoch=1"]
    assert main([*args, "--set", "train_vae.epochs=1"]) == 0
    episode = load_episode(data / episode_file(2))
    episode.frames[1:] = 200  # the same directory, names and count; other frames
    save_episode(episode, data / episode_file(2))
    capsys.readouterr()
    line = _refused([*args, "--set", "train_vae.epochs=2"], capsys)
    assert "trained on other episodes under the same directories" in line


def test_carry_run_restores_only_into_an_empty_directory_or_its_own_run_and_takes_the_lock(tmp_path):
    import subprocess
    import sys

    from worldplan import carry
    from worldplan.cli import main
    from worldplan.files import RunDirectoryBusy

    records = tmp_path / "records"
    records.mkdir()
    (records / "carry.json").write_text(json.dumps({"run": "runs/old", "rounds": {}}))
    (records / "rounds.jsonl").write_text("")
    data = _episodes(tmp_path / "data", ["brownian"])  # a dataset, not a run
    before = sorted(p.name for p in data.iterdir())
    assert main(["carry-run", "restore", str(records), str(data)]) == 1
    assert sorted(p.name for p in data.iterdir() if p.name != ".worldplan.lock") == before
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from worldplan.files import "
                               "hold_run_directory; hold_run_directory(sys.argv[1]); print('held', flush=True); "
                               "time.sleep(60)", str(tmp_path / "busy")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RunDirectoryBusy):
            carry.restore_run(records, tmp_path / "busy", log=lambda _: None)
    finally:
        holder.kill()
        holder.wait()
    assert main(["carry-run", "restore", str(records), str(tmp_path / "new")]) == 0  # an empty (new) directory
    assert main(["carry-run", "restore", str(records), str(tmp_path / "new")]) == 0  # again: its own run
