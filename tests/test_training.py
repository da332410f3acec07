"""The world-model trainers end to end on the tiny preset, resume, NaN guard, baselines."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from worldplan.cli import main
from worldplan.config import ConfigError, load_config
from worldplan.data.collector import collect
from worldplan.data.episode import load_episode, save_episode
from worldplan.models.checkpoint import load_model
from worldplan.models.world_model import ModelFiles, model_files
from worldplan.training.data import EncodedEpisode, SequenceSampler, split_episodes
from worldplan.training.loop import STATE_FILE, TrainingError
from worldplan.training.mdrnn import train_mdrnn


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A tiny dataset and a VAE + MDRNN trained on it with the CLI, as a user would (the MDRNN's run,
    ``mdrnn/``, is the model directory)."""
    root = tmp_path_factory.mktemp("world")
    data = root / "data"
    assert collect(load_config("tiny"), data, progress=False).complete
    assert main(["train-vae", "--preset", "tiny", str(data), "--out", str(root / "vae"), "--no-progress"]) == 0
    assert main(["train-mdrnn", "--preset", "tiny", str(data), "--vae", str(root / "vae/model.pt"),
                 "--out", str(root / "mdrnn"), "--no-progress"]) == 0
    return root


@pytest.mark.slow
def test_runs_write_models_figures_metrics_and_tensorboard(world):
    for run in ("vae", "mdrnn"):
        for name in ("model.pt", "train_state.pt", "config.toml", "eval.json", "loss_curves.png"):
            assert (world / run / name).is_file(), f"{run}/{name}"
        assert list((world / run / "tb").glob("events.out.tfevents.*"))
    assert (world / "vae/reconstructions.png").stat().st_size > 10_000
    assert (world / "mdrnn/imagined.png").stat().st_size > 10_000
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(world / "mdrnn/tb")).Reload()
    tags = set(events.Tags()["scalars"])
    assert {"loss/train_loss", "loss/test", "eval/gmm", "perf/frames_per_s"} <= tags


def test_mdrnn_beats_both_baselines_on_test_data(world):
    result = json.loads((world / "mdrnn/eval.json").read_text())
    m, b = result["mdrnn"], result["baselines"]
    assert m["nll_per_dim"] < b["next_z_equals_z"]["nll_per_dim"]
    assert m["reward_mse"] < b["reward_equals_training_mean"]["reward_mse"]
    assert m["terminal_accuracy"] >= b["majority_terminal"]["terminal_accuracy"]
    assert result["vae"]["test_mse"] < 0.02


def test_a_trained_mdrnn_records_the_vae_its_data_was_encoded_with(world):
    from worldplan.files import sha256_file
    from worldplan.models.checkpoint import partner_vae

    assert partner_vae(world / "mdrnn/model.pt") == sha256_file(world / "vae/model.pt")


def test_training_reduces_the_loss(world):
    for run in ("vae", "mdrnn"):
        history = torch.load(world / run / STATE_FILE, weights_only=True)["history"]
        assert history[-1]["train"]["loss"] < history[0]["train"]["loss"]
        assert min(h["test"]["loss"] for h in history) < history[0]["test"]["loss"]


@pytest.mark.slow
def test_fine_tuning_with_init_starts_from_the_given_mdrnn(world, tmp_path):
    args = ["train-mdrnn", "--preset", "tiny", str(world / "data"), "--vae", str(world / "vae/model.pt"),
            "--set", "train_mdrnn.epochs=1", "--no-progress"]
    assert main(args + ["--init", str(world / "mdrnn/model.pt"), "--out", str(tmp_path / "tuned")]) == 0
    assert main(args + ["--out", str(tmp_path / "fresh")]) == 0

    def first_test_loss(run):
        return torch.load(tmp_path / run / STATE_FILE, weights_only=True)["history"][0]["test"]["loss"]

    trained = torch.load(world / "mdrnn" / STATE_FILE, weights_only=True)["history"]
    assert first_test_loss("tuned") < first_test_loss("fresh")
    assert first_test_loss("tuned") < trained[0]["test"]["loss"]  # it goes on from 30 epochs, not from 0


@pytest.mark.slow
def test_an_open_loop_loss_trains_the_model_on_its_own_predictions_and_is_refused_when_it_cannot(world, tmp_path,
                                                                                                  capsys):
    args = ["train-mdrnn", "--preset", "tiny", str(world / "data"), "--vae", str(world / "vae/model.pt"),
            "--init", str(world / "mdrnn/model.pt"), "--set", "train_mdrnn.epochs=4", "--no-progress"]
    assert main(args + ["--set", "mdrnn.overshoot=6", "--set", "mdrnn.overshoot_every=4",
                        "--out", str(tmp_path / "open_loop")]) == 0
    history = torch.load(tmp_path / "open_loop" / STATE_FILE, weights_only=True)["history"]
    assert history[-1]["train"]["open_loop_gmm"] < history[0]["train"]["open_loop_gmm"]
    one_step = history[-1]["train"]["gmm"] + history[-1]["train"]["reward"] + history[-1]["train"]["terminal"]
    assert history[-1]["train"]["loss"] > one_step  # the open-loop part is in the loss
    for steps in ("1", "100"):  # the tiny preset's windows are 16 steps
        assert main(args + ["--set", f"mdrnn.overshoot={steps}", "--out", str(tmp_path / steps)]) == 2
        assert f"mdrnn.overshoot is {steps}: 0 (off) or 2 to train_mdrnn.seq_len" in capsys.readouterr().err
        assert not (tmp_path / steps).exists()


@pytest.mark.slow
def test_a_tile_event_reward_head_trains_from_the_data_and_fine_tunes_only_as_its_own_kind(world, tmp_path, capsys):
    args = ["train-mdrnn", "--preset", "tiny", str(world / "data"), "--vae", str(world / "vae/model.pt"),
            "--set", "train_mdrnn.epochs=1", "--no-progress"]
    assert main(args + ["--set", "mdrnn.reward_head=tile_event", "--out", str(tmp_path / "tile")]) == 0
    model = load_model(tmp_path / "tile/model.pt")
    assert model.reward_head == "tile_event" and model.step_reward == pytest.approx(-0.1)
    assert 1.0 < model.tile_reward < 10.0  # 1000 / tiles of a track, less the penalty it was counted from
    result = json.loads((tmp_path / "tile/eval.json").read_text())
    assert result["mdrnn"]["reward_mse"] > 0  # the expected reward's MSE, comparable with the MSE head's
    refused = main(args + ["--init", str(world / "mdrnn/model.pt"), "--set", "mdrnn.reward_head=tile_event",
                           "--out", str(tmp_path / "mixed")])
    assert refused == 2 and "reward head of kind 'expected'" in capsys.readouterr().err
    assert main(args + ["--set", "mdrnn.reward_head=tile_event", "--set", "mdrnn.reward_clip=3",
                        "--out", str(tmp_path / "both")]) == 2
    assert "set one or the other" in capsys.readouterr().err


def test_eval_model_and_dream_commands(world, tmp_path, capsys):
    import shutil

    out = tmp_path / "eval.json"
    assert main(["eval-model", "--preset", "tiny", str(world / "data"), "--model", str(world / "mdrnn"),
                 "--out", str(out)]) == 0
    assert json.loads(out.read_text())["mdrnn"] == json.loads((world / "mdrnn/eval.json").read_text())["mdrnn"]
    assert "next z = current z" in capsys.readouterr().out
    for name, actions in (("dream.gif", "slalom"), ("dream.mp4", "left")):
        assert main(["dream", "--preset", "tiny", "--model", str(world / "mdrnn"), "--steps", "12", "--actions",
                     actions, "--out", str(tmp_path / name)]) == 0
        assert (tmp_path / name).stat().st_size > 1000
    swapped = tmp_path / "swapped"  # no manifest: writing one would load the parts, and refuse them
    swapped.mkdir()
    for part in ("vae.pt", "mdrnn.pt"):
        shutil.copy(world / "vae/model.pt", swapped / part)
    assert main(["eval-model", str(world / "data"), "--model", str(swapped)]) == 2  # a VAE is no MDRNN
    assert "mdrnn" in capsys.readouterr().err  # refused clearly


def _weights(path):
    return load_model(path).state_dict()


@pytest.mark.slow
def test_mdrnn_resume_gives_the_same_model_as_a_straight_run(world, tmp_path):
    cfg = load_config("tiny", overrides=["train_mdrnn.epochs=6", "train_mdrnn.early_stop=6"])
    short = load_config("tiny", overrides=["train_mdrnn.epochs=3", "train_mdrnn.early_stop=6"])
    vae = world / "vae/model.pt"
    train_mdrnn(short, [world / "data"], vae, tmp_path / "resumed", progress=False, log=lambda m: None)
    train_mdrnn(cfg, [world / "data"], vae, tmp_path / "resumed", progress=False, log=lambda m: None)
    train_mdrnn(cfg, [world / "data"], vae, tmp_path / "straight", progress=False, log=lambda m: None)
    a, b = _weights(tmp_path / "resumed/model.pt"), _weights(tmp_path / "straight/model.pt")
    for key in a:
        assert torch.allclose(a[key], b[key], atol=1e-6), key
    history = torch.load(tmp_path / "resumed" / STATE_FILE, weights_only=True)["history"]
    assert [h["epoch"] for h in history] == [1, 2, 3, 4, 5, 6]


@pytest.mark.slow
def test_a_model_rebuilt_by_its_recipe_is_the_same_file(world, tmp_path):
    """A kept candidate's weights leave git: what brings one back is its recipe, run again. On one
    machine the same data, settings and seed give the same bytes (the checkpoint holds no time or
    path of the run), so the rebuilt file has the sha256 its card names."""
    import hashlib

    cfg = load_config("tiny", overrides=["train_mdrnn.epochs=3"])
    vae = world / "vae/model.pt"
    digests = []
    for name in ("first", "again"):
        train_mdrnn(cfg, [world / "data"], vae, tmp_path / name, progress=False, log=lambda m: None)
        digests.append(hashlib.sha256((tmp_path / name / "model.pt").read_bytes()).hexdigest())
    assert digests[0] == digests[1]


@pytest.mark.slow
def test_sigkill_during_vae_training_then_rerun_matches_an_uninterrupted_run(world, tmp_path):
    out = tmp_path / "vae"
    cmd = [sys.executable, "-m", "worldplan", "train-vae", "--preset", "tiny", str(world / "data"),
           "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not (out / STATE_FILE).exists():
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    interrupted_at = torch.load(out / STATE_FILE, weights_only=True)["epoch"]
    assert 1 <= interrupted_at < 5
    assert main(["train-vae", "--preset", "tiny", str(world / "data"), "--out", str(out), "--no-progress"]) == 0
    a, b = _weights(out / "model.pt"), _weights(world / "vae/model.pt")
    for key in a:
        assert torch.allclose(a[key], b[key], atol=1e-5), key


@pytest.mark.slow
def test_resuming_with_other_settings_is_refused(world, tmp_path):
    cfg = load_config("tiny", overrides=["train_mdrnn.epochs=1"])
    train_mdrnn(cfg, [world / "data"], world / "vae/model.pt", tmp_path, progress=False, log=lambda m: None)
    other = load_config("tiny", overrides=["train_mdrnn.epochs=1", "mdrnn.hidden=40"])
    with pytest.raises(ConfigError, match="mdrnn.hidden"):
        train_mdrnn(other, [world / "data"], world / "vae/model.pt", tmp_path, progress=False, log=lambda m: None)


def _with_huge_rewards(src, dst, which):
    """Copies of the episodes, those in ``which`` with rewards so large (finite, so the files are
    valid) that their squared errors overflow to inf: bad numbers that only training meets."""
    dst.mkdir()
    for i, path in enumerate(sorted(src.glob("ep_*.npz"))):
        episode = load_episode(path)
        if i in which:
            episode.rewards[:] = 3e38
        save_episode(episode, dst / path.name)


@pytest.mark.slow
def test_nan_losses_are_skipped_counted_and_stop_the_run_when_persistent(world, tmp_path):
    vae = world / "vae/model.pt"
    some = tmp_path / "some_nan"
    _with_huge_rewards(world / "data", some, which={0, 1, 2})
    cfg = load_config("tiny", overrides=["train_mdrnn.epochs=2", "train_mdrnn.max_bad_steps=50"])
    train_mdrnn(cfg, [some], vae, tmp_path / "some", progress=False, log=lambda m: None)
    history = torch.load(tmp_path / "some" / STATE_FILE, weights_only=True)["history"]
    assert history[0]["skipped_steps"] > 0
    assert all(torch.isfinite(v).all() for v in _weights(tmp_path / "some/model.pt").values())
    every = tmp_path / "all_nan"
    _with_huge_rewards(world / "data", every, which=set(range(100)))
    cfg = load_config("tiny", overrides=["train_mdrnn.max_bad_steps=3"])
    with pytest.raises(TrainingError, match="3 NaN/inf losses or gradients in a row"):
        train_mdrnn(cfg, [every], vae, tmp_path / "all", progress=False, log=lambda m: None)
    assert not (tmp_path / "all/model.pt").exists()  # nothing bad was saved


def test_split_is_by_episode_and_deterministic():
    train, test = split_episodes(20, 0.25, seed=3)
    assert sorted(train + test) == list(range(20)) and not set(train) & set(test) and len(test) == 5
    assert split_episodes(20, 0.25, seed=3) == (train, test)
    assert split_episodes(20, 0.25, seed=4) != (train, test)
    assert all(split_episodes(n, 0.1, 0)[1] for n in range(2, 12))  # always something to test on


def test_adding_a_dataset_keeps_the_test_episodes_of_the_first_on_the_test_side(world, tmp_path):
    import shutil

    from worldplan.data.dataset import Dataset
    from worldplan.training.data import load_split

    more = tmp_path / "more"
    shutil.copytree(world / "data", more)
    alone_train, alone_test = load_split(Dataset([world / "data"]), 0.3, seed=0)
    both_train, both_test = load_split(Dataset([world / "data", more]), 0.3, seed=0)
    seeds = [e.meta["seed"] for e in alone_test]
    assert [e.meta["seed"] for e in both_test[:len(alone_test)]] == seeds  # the same, first directory first
    assert [e.meta["seed"] for e in both_train[:len(alone_train)]] == [e.meta["seed"] for e in alone_train]
    assert len(both_test) == 2 * len(alone_test)  # and the new directory is split on its own


@pytest.mark.parametrize("seq_len", [64, 500])
def test_sequences_of_64_and_500_steps(seq_len):
    length = 600
    episode = EncodedEpisode(torch.randn(length + 1, 8), torch.full((length + 1, 8), -4.0), torch.rand(length, 3),
                             torch.randn(length), torch.zeros(length))
    short = EncodedEpisode(episode.mu[:31], episode.logvar[:31], episode.actions[:30], episode.rewards[:30],
                           episode.terminals[:30])
    sampler = SequenceSampler([episode, short], seq_len)
    assert sampler.dropped == 1
    windows = sampler.windows(np.random.default_rng(0))
    assert len(windows) == length // seq_len
    batch = sampler.batch(windows[:1] * 2, torch.Generator().manual_seed(0))
    assert batch.z.shape == batch.z_next.shape == (2, seq_len, 8) and batch.rewards.shape == (2, seq_len)
    assert not torch.equal(batch.z[0], batch.z[1])  # the same window, two posterior samples
    i, s = windows[0]
    assert torch.equal(batch.actions[0], episode.actions[s:s + seq_len])
    # z is resampled from the posterior: close to mu (sigma = e^-2), never equal to it
    assert 0 < (batch.z[0] - episode.mu[s:s + seq_len]).abs().max() < 1.0
    assert torch.allclose(batch.z[0, 1:], batch.z_next[0, :-1])


def _policy_episode(policy: str, length: int = 100) -> EncodedEpisode:
    return EncodedEpisode(torch.zeros(length + 1, 4), torch.zeros(length + 1, 4), torch.zeros(length, 3),
                          torch.zeros(length), torch.zeros(length), policy)


def test_policy_weights_draw_each_policy_s_windows_that_many_times():
    episodes = [_policy_episode("brownian") for _ in range(40)] + [_policy_episode("agent") for _ in range(10)]
    plain = SequenceSampler(episodes, 50)
    assert plain.windows(np.random.default_rng(3)) == SequenceSampler(episodes, 50, {}).windows(
        np.random.default_rng(3))  # no weights: the very windows drawn before weights existed
    weighted = SequenceSampler(episodes, 50, {"brownian": 0.25, "agent": 1.5})
    assert weighted.mix() == {"brownian": 20.0, "agent": 30.0}  # 2 windows an episode, times the weight
    draws = [weighted.windows(np.random.default_rng(seed)) for seed in range(50)]
    for windows in draws:
        policies = [episodes[i].policy for i, _ in windows]
        assert policies.count("agent") == 30  # 2 x 1.5: whole, no chance
    brownian = [sum(episodes[i].policy == "brownian" for i, _ in windows) for windows in draws]
    assert 17 < np.mean(brownian) < 23 and len(set(brownian)) > 1  # 0.5 an episode, by chance
    with pytest.raises(ConfigError, match="weigh every training episode at 0"):
        SequenceSampler(episodes, 50, {"brownian": 0.0, "agent": 0.0})


def test_policy_weights_config_takes_known_policies_and_none():
    cfg = load_config("tiny", overrides=["train_mdrnn.policy_weights={brownian = 0.5}"])
    assert cfg.train_mdrnn.policy_weights == {"brownian": 0.5}
    assert load_config("tiny").train_mdrnn.policy_weights == {}
    from worldplan.config import config_from_toml
    assert config_from_toml(load_config("tiny").to_toml(), "round trip").train_mdrnn.policy_weights == {}
    with pytest.raises(ConfigError, match="train_mdrnn.policy_weights.walker: unknown name"):
        load_config("tiny", overrides=["train_mdrnn.policy_weights={walker = 1}"])
    with pytest.raises(ConfigError, match="non-negative"):
        load_config("tiny", overrides=["train_mdrnn.policy_weights={agent = -1}"])


def test_an_mdrnn_trains_on_policy_weighted_windows(world, tmp_path, capsys):
    policies = sorted({json.loads(line)["policy"] for line in (world / "data/manifest.jsonl").read_text().splitlines()})
    kept, *others = policies
    weights = "{" + ", ".join([f"{kept} = 2"] + [f"{p} = 0" for p in others]) + "}"
    args = ["train-mdrnn", "--preset", "tiny", str(world / "data"), "--vae", str(world / "vae/model.pt"),
            "--set", "train_mdrnn.epochs=1", "--no-progress"]
    assert main(args + ["--set", f"train_mdrnn.policy_weights={weights}", "--out", str(tmp_path / "weighted")]) == 0
    logged = [line for line in capsys.readouterr().out.splitlines() if "windows an epoch by policy" in line]
    assert len(logged) == 1 and all(f"{p} 0" in logged[0] for p in others) and f"{kept} 0" not in logged[0]
    zero = "{" + ", ".join(f"{p} = 0" for p in policies) + "}"
    assert main(args + ["--set", f"train_mdrnn.policy_weights={zero}", "--out", str(tmp_path / "none")]) == 2
    assert "weigh every training episode at 0" in capsys.readouterr().err


def test_training_device_resolution_and_batches_moved_whole():
    import dataclasses

    import torch

    from worldplan.training.loop import TrainingError, resolve_device, to_device

    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(TrainingError, match="no GPU"):
            resolve_device("cuda")

    @dataclasses.dataclass
    class Batch:
        x: torch.Tensor
        pair: tuple

    generator = torch.Generator()
    moved = to_device(Batch(torch.ones(2), (torch.zeros(1), generator)), torch.device("cpu"))
    assert isinstance(moved, Batch) and moved.pair[1] is generator and torch.equal(moved.x, torch.ones(2))


# -- the value head ------------------------------------------------------------------------------


def test_lambda_returns_span_one_step_td_to_monte_carlo():
    from worldplan.training.states import EpisodeStates
    from worldplan.training.value import lambda_returns, monte_carlo_returns

    rewards = torch.tensor([[1.0, 2.0, 3.0, 0.0], [1.0, -1.0, 0.5, 2.0]])  # episode 0 has 3 steps
    states = EpisodeStates(torch.zeros(2, 5, 1), torch.zeros(2, 5, 1), torch.zeros(2, 4, 3), rewards,
                           torch.tensor([[1.0, 1.0, 0.0, 1.0], [1.0, 1.0, 1.0, 1.0]]), torch.tensor([3, 4]),
                           torch.tensor([0.0, 1.0]), ["a", "b"])
    value = torch.tensor([[5.0, 6.0, 7.0, 8.0, 9.0], [1.0, 2.0, 3.0, 4.0, 10.0]])
    one_step = lambda_returns(states, value, 0.5, 0.0)
    assert torch.allclose(one_step[0, :3], torch.tensor([1 + 0.5 * 6, 2 + 0.5 * 7, 3.0]))  # ends: no bootstrap
    assert torch.allclose(one_step[1], torch.tensor([1 + 0.5 * 2, -1 + 0.5 * 3, 0.5 + 0.5 * 4, 2 + 0.5 * 10]))
    full = lambda_returns(states, value, 0.5, 1.0)
    assert torch.allclose(full[0, :3], torch.tensor([1 + 0.5 * 2 + 0.25 * 3, 2 + 0.5 * 3, 3.0]))
    assert torch.isclose(full[1, 3], torch.tensor(2 + 0.5 * 10))  # the time limit: bootstrapped from V(s_T)
    mc, complete = monte_carlo_returns(states, 0.5)
    assert torch.allclose(mc[0, :3], full[0, :3]) and complete[0, :3].all() and not complete[0, 3]
    assert not complete[1].any()  # cut by the time limit before 1% of the weight is left (7 steps at 0.5)


@pytest.mark.slow
def test_train_value_writes_a_planning_model_and_resumes_to_the_same_weights(world, tmp_path):
    vae, mdrnn = world / "vae/model.pt", world / "mdrnn/model.pt"
    args = ["train-value", "--preset", "tiny", str(world / "data"), "--model", str(world / "mdrnn"), "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "straight")]) == 0
    for name in ("model.pt", "eval.json", "value_along_episodes.png", "loss_curves.png", "config.toml"):
        assert (tmp_path / "straight" / name).is_file(), name
    result = json.loads((tmp_path / "straight/eval.json").read_text())
    assert {"value_mse", "mean_return_mse", "value_corr", "test_steps"} <= set(result) and result["test_steps"] > 0
    with_value = load_model(tmp_path / "straight/model.pt", "mdrnn")
    frozen = load_model(mdrnn, "mdrnn")
    assert with_value.value_head is not None
    assert torch.equal(with_value.lstm.weight_hh_l0, frozen.lstm.weight_hh_l0)  # the world model is untouched
    assert main([*args, "--set", "train_value.epochs=3", "--out", str(tmp_path / "resumed")]) == 0
    assert main([*args, "--out", str(tmp_path / "resumed")]) == 0
    a, b = _weights(tmp_path / "resumed/model.pt"), _weights(tmp_path / "straight/model.pt")
    for key in a:
        assert torch.allclose(a[key], b[key], atol=1e-6), key
    # a planner weighs the value; the same config on a model without one is refused clearly
    from worldplan.planning.agent import load_agent

    planner_cfg = load_config("tiny", overrides=["planner.value_weight=1", "planner.precision=float32"]).planner
    planning = model_files(tmp_path / "straight")  # the run is a model directory: the same VAE, the valued MDRNN
    assert planning.same_parts(ModelFiles(vae, tmp_path / "straight/model.pt"))
    agent = load_agent(planning, planner_cfg)
    assert agent.act(np.zeros((64, 64, 3), dtype=np.uint8)).shape == (3,)
    with pytest.raises(ValueError, match="no value head"):
        load_agent(ModelFiles(vae, mdrnn), planner_cfg)


def test_value_policy_weights_draw_each_policy_s_steps_that_many_times():
    from worldplan.config import ValueConfig
    from worldplan.training.states import EpisodeStates
    from worldplan.training.value import ValueObjective

    n, steps = 6, 10
    policies = ["brownian"] * 4 + ["agent"] * 2
    states = EpisodeStates(torch.zeros(n, steps + 1, 4), torch.zeros(n, steps + 1, 8), torch.zeros(n, steps, 3),
                           torch.zeros(n, steps), torch.ones(n, steps), torch.full((n,), steps), torch.ones(n),
                           policies)

    def objective(weights):
        return ValueObjective(None, states, states, ValueConfig(), batch_size=4, baseline=0.0, weights=weights)

    plain, unnamed = objective(None), objective({"passive": 3.0})
    assert torch.equal(plain._order(np.random.default_rng(1)), unnamed._order(np.random.default_rng(1)))
    weighted = objective({"brownian": 0.5, "agent": 2.0})
    assert weighted.mix() == {"brownian": 20.0, "agent": 40.0} and weighted.n_batches() == 15
    for seed in range(20):
        drawn = [policies[int(weighted.index[i, 0])] for i in weighted._order(np.random.default_rng(seed))]
        assert drawn.count("agent") == 40 and 0 < drawn.count("brownian") < 40
    with pytest.raises(ConfigError, match="weigh every training episode at 0"):
        objective({"brownian": 0.0, "agent": 0.0})


def test_value_trains_on_policy_weighted_steps_and_the_vae_refuses_weights(world, tmp_path, capsys):
    policies = sorted({json.loads(line)["policy"] for line in (world / "data/manifest.jsonl").read_text().splitlines()})
    kept, *others = policies
    weights = "{" + ", ".join([f"{kept} = 2"] + [f"{p} = 0" for p in others]) + "}"
    assert main(["train-value", "--preset", "tiny", str(world / "data"), "--model", str(world / "mdrnn"),
                 "--set", "train_value.epochs=1", "--set",
                 f"train_value.policy_weights={weights}", "--no-progress", "--out", str(tmp_path / "value")]) == 0
    logged = [line for line in capsys.readouterr().out.splitlines() if "steps an epoch by policy" in line]
    assert len(logged) == 1 and all(f"{p} 0" in logged[0] for p in others) and f"{kept} 0" not in logged[0]
    assert main(["train-vae", "--preset", "tiny", str(world / "data"), "--set", "train_vae.policy_weights={agent = 2}",
                 "--no-progress", "--out", str(tmp_path / "vae")]) == 2
    assert "the VAE's frames are not weighed by policy" in capsys.readouterr().err
    assert not (tmp_path / "vae").exists()


@pytest.mark.slow
def test_value_training_stops_on_inf_returns(world, tmp_path, capsys):
    _with_huge_rewards(world / "data", tmp_path / "nan", which=set(range(100)))
    args = ["train-value", "--preset", "tiny", str(tmp_path / "nan"), "--model", str(world / "mdrnn"),
            "--set", "train_value.max_bad_steps=2", "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "run")]) != 0
    assert "2 NaN/inf losses or gradients in a row" in capsys.readouterr().err
    assert not (tmp_path / "run/model.pt").exists()  # no model from bad numbers


@pytest.mark.slow
def test_a_road_gain_vae_trains_on_the_stretched_frames_and_says_so_in_its_checkpoint(world, tmp_path):
    from worldplan.data.dataset import Dataset
    from worldplan.models.vae import stretch_road, to_input
    from worldplan.training.data import stack_frames
    from worldplan.training.vae import evaluate_vae

    assert main(["train-vae", "--preset", "tiny", str(world / "data"), "--out", str(tmp_path / "vae"),
                 "--set", "vae.road_gain=8", "--set", "train_vae.epochs=1", "--no-progress"]) == 0
    vae = load_model(tmp_path / "vae/model.pt", "vae")
    assert vae.road_gain == 8.0
    frames = stack_frames([load_episode(ref.path) for ref in Dataset([world / "data"]).episodes[:1]])[:64]
    x = to_input(frames)
    with torch.no_grad():
        recon = vae.decode(vae.encode(x)[0])
    assert not torch.equal(stretch_road(x, 8.0), x)  # the frames show road
    mse = float(((recon - stretch_road(x, 8.0)) ** 2).mean())  # the target is the stretched frame
    assert evaluate_vae(vae, frames)["mse"] == pytest.approx(mse, rel=1e-4)
    assert json.loads((tmp_path / "vae/eval.json").read_text())["vae"]["test_mse"] > 0


def test_an_ensemble_trains_on_the_frozen_model_and_a_pessimistic_agent_plans_with_it(world, tmp_path, capsys):
    import json

    from worldplan.models.checkpoint import load_model

    out = tmp_path / "ensemble"
    assert main(["train-ensemble", "--preset", "tiny", str(world / "data"), "--model", str(world / "mdrnn"),
                 "--out", str(out), "--no-progress",
                 "--set", "ensemble.members=3", "--set", "train_ensemble.epochs=4"]) == 0
    printed = capsys.readouterr().out
    assert "an ensemble of 3 heads" in printed and f"--model {out}" in printed
    result = json.loads((out / "eval.json").read_text())
    assert result["members"] == 3 and result["reward_disagreement"] > 0 and result["latent_disagreement"] > 0
    assert -1 <= result["reward_disagreement_vs_error"] <= 1 and result["test_steps"] > 0
    fitted, frozen = load_model(out / "model.pt", "mdrnn"), load_model(world / "mdrnn/model.pt", "mdrnn")
    assert fitted.ensemble == 3
    for name, weight in frozen.state_dict().items():  # only the ensemble learned
        assert torch.equal(fitted.state_dict()[name], weight), name
    assert main(["play", "--preset", "tiny", "--model", str(out), "--steps", "3", "--seed", "3", "--no-video",
                 "--set", "planner.pessimism=1", "--out", str(tmp_path / "play")]) == 0
    assert main(["play", "--preset", "tiny", "--model", str(world / "mdrnn"), "--steps", "3", "--no-video",
                 "--set", "planner.pessimism=1", "--out", str(tmp_path / "refused")]) == 2
    assert "has no ensemble" in capsys.readouterr().err


def test_the_ensemble_weighs_each_episode_by_the_frozen_models_error_on_it(world, tmp_path, capsys):
    """With train_ensemble.error_weight (and policy_weights) every member's weight of an episode is its
    bootstrap draw times the episode's factor; the value and the prior refuse error_weight in one line."""
    import numpy as np

    from worldplan.config import EnsembleConfig
    from worldplan.training.ensemble import EnsembleObjective
    from worldplan.training.states import EpisodeStates

    lengths = torch.tensor([3, 2])
    states = EpisodeStates(torch.randn(2, 4, 5), torch.randn(2, 4, 7), torch.rand(2, 3, 3), torch.rand(2, 3),
                           torch.ones(2, 3), lengths, torch.ones(2), ["agent", "expert"])
    second = states.episode(1)  # unpadded: 2 steps, 3 latents
    assert len(second) == 2 and second.mu.shape == (3, 5) and second.policy == "expert"
    assert torch.equal(second.rewards, states.rewards[1, :2])
    cfg = EnsembleConfig(members=4)
    plain = EnsembleObjective(states, states, cfg, 8, seed=0)
    weighed = EnsembleObjective(states, states, cfg, 8, seed=0, episode_factors=np.array([0.5, 1.5]))
    torch.testing.assert_close(weighed.episode_weights, plain.episode_weights * torch.tensor([[0.5], [1.5]]))

    out = tmp_path / "weighed"
    assert main(["train-ensemble", "--preset", "tiny", str(world / "data"), "--model", str(world / "mdrnn"),
                 "--out", str(out), "--no-progress", "--set", "ensemble.members=2", "--set", "train_ensemble.epochs=1",
                 "--set", "train_ensemble.error_weight=0.5",
                 "--set", "train_ensemble.policy_weights={brownian = 3}"]) == 0
    printed = capsys.readouterr().out
    assert "open-loop reward error" in printed and "weighted by the policy that drove them" in printed
    assert (out / "eval.json").exists()
    for command in ("train-value", "train-prior"):
        section = command.replace("-", "_")
        assert main([command, "--preset", "tiny", str(world / "data"), "--model", str(world / "mdrnn"),
                     "--out", str(tmp_path / section), "--no-progress", "--set", f"{section}.error_weight=0.5"]) == 2
        assert f"{section}.error_weight" in capsys.readouterr().err


def test_episodes_are_weighed_by_the_starting_models_open_loop_error():
    """An episode the model imagines exactly gets weight 1 - alpha, one it misses by a whole reward a
    step gets the rest; the weights' mean is 1, so an epoch stays as long."""
    import numpy as np

    from worldplan.models.mdrnn import MDRNN
    from worldplan.training.data import EncodedEpisode, SequenceSampler
    from worldplan.training.error_weights import error_factors, open_loop_errors

    torch.manual_seed(0)
    mdrnn = MDRNN(8, 16, 2).eval()
    steps, horizon = 40, 10

    def episode(rewards):
        g = torch.Generator().manual_seed(1)
        return EncodedEpisode(torch.randn(steps + 1, 8, generator=g), torch.zeros(steps + 1, 8),
                              torch.rand(steps, 3, generator=g), torch.as_tensor(rewards, dtype=torch.float32),
                              torch.zeros(steps), "agent")

    imagined = open_loop_errors(mdrnn, episode(np.zeros(steps)), horizon)  # the imagined return of each window
    assert imagined.shape == (4,)
    exact = np.zeros(steps, np.float32)
    exact[::horizon] = imagined  # each window's real return is what the model imagines for it
    wrong = exact - 1.0  # a whole reward a step less than imagined: off by 10 a window
    np.testing.assert_allclose(open_loop_errors(mdrnn, episode(exact), horizon), 0.0, atol=1e-4)
    factors, errors = error_factors(mdrnn, [episode(exact), episode(wrong)], horizon, alpha=0.6)
    np.testing.assert_allclose(errors, [0.0, 10.0], atol=1e-3)
    np.testing.assert_allclose(factors, [0.4, 1.6], atol=1e-3)
    sampler = SequenceSampler([episode(exact), episode(wrong)], 8)
    sampler.scale(factors)
    drawn = np.bincount([i for i, _ in sampler.windows(np.random.default_rng(0))], minlength=2)
    assert drawn[1] > 2 * drawn[0]  # 5 windows an episode: about 2 against 8


@pytest.mark.slow
def test_error_weighting_fine_tunes_from_a_model_and_is_refused_without_one(world, tmp_path, capsys):
    args = ["train-mdrnn", "--preset", "tiny", str(world / "data"), "--vae", str(world / "vae/model.pt"),
            "--set", "train_mdrnn.epochs=1", "--set", "train_mdrnn.error_weight=0.5", "--no-progress"]
    assert main(args + ["--out", str(tmp_path / "none")]) == 2
    assert "train_mdrnn.error_weight weighs the episodes by a starting model's error" in capsys.readouterr().err
    assert not (tmp_path / "none").exists()  # refused before anything is written
    assert main(args + ["--init", str(world / "mdrnn/model.pt"), "--out", str(tmp_path / "weighted")]) == 0
    assert "open-loop reward error over 30 steps (alpha 0.5)" in capsys.readouterr().out
