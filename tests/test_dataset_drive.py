import numpy as np
import pytest
from test_episode import make_episode

from worldplan.data.dataset import Dataset
from worldplan.data.episode import read_labels, save_episode
from worldplan.env.privileged import PROBE_LABELS
from worldplan.evaluation.dataset_drive import drive_stats, drive_summary


def driven(policy: str, grass_wheels, angle, speed, excursions=None, seed=0):
    """An episode of len(grass_wheels) steps whose frames after each action carry these labels."""
    steps = len(grass_wheels)
    episode = make_episode(steps, seed)
    labels = np.zeros((steps + 1, len(PROBE_LABELS)), np.float32)
    labels[0] = [99.0, 4, np.pi, 0]  # the start frame's: no step's outcome, never counted
    labels[1:, PROBE_LABELS.index("grass_wheels")] = grass_wheels
    labels[1:, PROBE_LABELS.index("angle")] = angle
    labels[1:, PROBE_LABELS.index("speed")] = speed
    episode.labels, episode.meta["label_names"], episode.meta["policy"] = labels, list(PROBE_LABELS), policy
    if excursions is not None:
        episode.meta["excursions"] = excursions
    return episode


def test_how_each_policy_drove_is_measured_from_the_labels_after_each_action(tmp_path):
    # agent: 10 steps, 2 on the grass (4 wheels), of the 8 on the road 2 backwards (one with 3 wheels off)
    grass = [4, 4, 0, 0, 3, 0, 0, 0, 1, 0]
    angle = [0, 3.0, 0, 0, 3.0, -3.0, 0, 0, 0, 0.5]
    speed = [5, 5, 10, 20, 30, 40, 10, 20, 30, 40]
    save_episode(driven("agent", grass, angle, speed, excursions=[[2, 3], [8, 1]]), tmp_path / "ep_000000.npz")
    save_episode(driven("brownian", [4] * 6, [0] * 6, [2] * 6, seed=1), tmp_path / "ep_000001.npz")
    plain = make_episode(5, seed=2)  # no labels: left out
    save_episode(plain, tmp_path / "ep_000002.npz")
    assert read_labels(tmp_path / "ep_000002.npz") is None
    stats = drive_stats(Dataset([tmp_path]))
    assert set(stats) == {"agent", "brownian"}
    agent = stats["agent"]
    assert agent["steps"] == 10 and agent["grass"] == pytest.approx(0.2) and agent["wrong_way"] == pytest.approx(2 / 8)
    assert agent["road_speed"] == pytest.approx(np.mean([10, 20, 30, 40, 10, 20, 30, 40]))
    assert agent["excursion_steps"] == 4
    assert stats["brownian"]["grass"] == 1.0 and np.isnan(stats["brownian"]["road_speed"])
    lines = drive_summary(Dataset([tmp_path])).splitlines()
    assert lines[1].split() == ["agent", "10", "20.0%", "25.0%", "25.0", "40.0%"]
    assert lines[2].split()[:3] == ["brownian", "6", "100.0%"]


def test_a_dataset_without_labels_prints_no_drive_lines(tmp_path):
    save_episode(make_episode(5), tmp_path / "ep_000000.npz")
    assert drive_summary(Dataset([tmp_path])) == ""
