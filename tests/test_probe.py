"""Probe labels recorded beside episodes, and the probes that read the model's latent state."""

import json

import numpy as np
import pytest
import torch

from worldplan.cli import main
from worldplan.config import load_config
from worldplan.data.collector import collect
from worldplan.data.dataset import Dataset
from worldplan.data.rollout import rollout
from worldplan.env.privileged import PROBE_LABELS, DriveLabels, PrivilegedView
from worldplan.evaluation.probe import TARGETS, fit_probe, score
from worldplan.policies import make_policy


def test_labels_follow_the_car_start_on_the_road_and_drive_off_it(cfg, env):
    labeller = DriveLabels(PrivilegedView(env))
    cfg.expert.speed_change_prob = 0.0
    episode = rollout(env, make_policy("expert", cfg, env), seed=3, start="default", max_steps=60,
                      rng=np.random.default_rng(0), labeller=labeller)
    labels = episode.labels
    assert labels.shape == (61, len(PROBE_LABELS)) and episode.meta["label_names"] == list(PROBE_LABELS)
    speed, grass, angle, offset = labels.T
    assert speed[0] < 1 and speed[-1] > 10  # the expert accelerates
    assert (grass == 0).all() and (np.abs(offset) < 1).all() and (np.abs(angle) < 0.6).all()  # and stays on the road
    # steering hard left from the start leaves the road: the offset grows past the edge, wheels reach the grass
    frame, _ = env.reset(seed=3, options={"start": "default"})
    labeller.reset()
    for _ in range(80):
        env.step(np.array([-1.0, 0.5, 0.0], dtype=np.float32))
    speed, grass, angle, offset = labeller()
    assert grass == 4 and abs(offset) > 1 and speed > 0


@pytest.mark.parametrize("kind", ["linear", "mlp"])
def test_probes_read_a_label_that_is_in_the_features_and_not_one_that_is_not(kind):
    cfg = load_config("tiny").probe
    cfg.epochs, cfg.lr, cfg.hidden, cfg.batch_size = 40, 3e-3, 32, 256
    rng = np.random.default_rng(0)
    x = torch.from_numpy(rng.normal(size=(3000, 8)).astype(np.float32))
    speed, grass = TARGETS[0], TARGETS[1]
    y = 3 * x[:, 0] - x[:, 2] + 5
    prediction = fit_probe(kind, speed, x[:2000], y[:2000], x[2000:], cfg)
    assert score(speed, prediction, y[2000:])["r2"] > 0.97
    noise = torch.from_numpy(rng.normal(size=3000).astype(np.float32))
    prediction = fit_probe(kind, speed, x[:2000], noise[:2000], x[2000:], cfg)
    assert score(speed, prediction, noise[2000:])["r2"] < 0.05
    labels = (x[:, 1] > 0.8).float()  # a rare class, separable
    metrics = score(grass, fit_probe(kind, grass, x[:2000], labels[:2000], x[2000:], cfg), labels[2000:])
    assert metrics["balanced_accuracy"] > 0.9 and metrics["majority_accuracy"] > 0.7


def test_probe_command_writes_scores_and_figure(tmp_path, tiny_checkpoints, capsys):
    cfg = load_config("tiny")
    cfg.collect.episodes, cfg.collect.max_steps = 4, 40
    assert collect(cfg, tmp_path / "data", progress=False).complete
    episodes = list(Dataset([tmp_path / "data"]))  # collected episodes carry their labels
    assert all(e.labels.shape == (len(e) + 1, 4) and e.meta["version"] == 2 for e in episodes)
    vae, _ = tiny_checkpoints
    assert main(["probe", "--preset", "tiny", str(tmp_path / "data"), "--model", str(vae.parent),
                 "--set", "probe.epochs=2", "--out", str(tmp_path / "probe")]) == 0
    results = json.loads((tmp_path / "probe/probe.json").read_text())
    assert set(results["targets"]) == {t.name for t in TARGETS}
    assert results["test_episodes"] == 1 and results["train_frames"] + results["test_frames"] == 4 * 41
    assert "balanced_accuracy" in results["targets"]["on_grass"]["z+h"]["mlp"]
    assert (tmp_path / "probe/probe.png").stat().st_size > 10_000
    assert "| speed | R²" in capsys.readouterr().out


def test_probe_without_labels_is_a_one_line_error(tmp_path, tiny_checkpoints, capsys):
    from test_episode import make_episode

    from worldplan.data.episode import save_episode

    for i in range(3):
        save_episode(make_episode(seed=i), tmp_path / f"ep_{i:06d}.npz")
    vae, _ = tiny_checkpoints
    assert main(["probe", str(tmp_path), "--model", str(vae.parent), "--out", str(tmp_path / "p")]) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith("using model ")]
    assert len(err) == 1 and "probe labels" in err[0] and "collect" in err[0], err
