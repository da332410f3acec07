"""The policy prior: distilling a planner's actions into pi(z, h), and seeding a population with it."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from test_planning import TARGET, ToyModel, ToyState, toy_cfg

from worldplan.cli import main
from worldplan.config import ConfigError, PlannerConfig, TrainConfig
from worldplan.models.checkpoint import load_model
from worldplan.models.world_model import ModelFiles
from worldplan.planning import operators as ops
from worldplan.planning.factory import make_planner
from worldplan.training.states import EpisodeStates


class KnowingModel(ToyModel):
    """The toy whose best action at step t is a*_t, with a policy that knows it."""

    has_policy = True

    def policy(self, state):
        return self.target[state.t % len(self.target)]


@pytest.mark.parametrize("exclusive", [True, False])
def test_encode_gives_the_genes_that_decode_to_the_actions(exclusive):
    cfg = PlannerConfig(exclusive_gas_brake=exclusive, gas_cap=0.3, brake_cap=0.8)
    actions = np.array([[0.5, 0.3, 0.0], [-0.5, 0.0, 0.6], [0.2, 0.15, 0.0], [1.0, 0.0, 0.0]], dtype=np.float32)
    genes = ops.encode(actions, cfg)
    assert genes.shape == (4, 2 if exclusive else 3)
    assert np.allclose(ops.decode(genes, cfg), actions, atol=1e-6)
    assert np.abs(ops.encode(np.array([[0.0, 0.9, 0.0]]), cfg)).max() <= 1.0  # beyond the cap: clipped
    no_gas = replace(cfg, gas_cap=0.0)  # no gene gives gas: what a plan can do it still does
    assert np.allclose(ops.decode(ops.encode(actions, no_gas), no_gas), actions * [1, 0, 1], atol=1e-6)


@pytest.mark.parametrize("name", ["rhea", "rmhc"])
def test_a_prior_that_knows_the_optimum_hands_it_to_the_planner(name):
    start = ToyState(torch.zeros(1, dtype=torch.long))
    returns = {}
    for k in (0, 1):
        cfg = toy_cfg(name=name, generations=1, population=4, prior_plans=k)
        planner = make_planner(cfg, KnowingModel(), np.random.default_rng(0))
        planner.act(start)
        returns[k] = float(-((torch.from_numpy(planner.last_plan) - TARGET) ** 2).sum())
    assert returns[1] > -1e-10 and returns[0] < -0.01, returns


def test_the_prior_plan_and_its_noisy_copies_replace_the_least_fit():
    cfg = toy_cfg(population=8, prior_plans=3, prior_noise=0.1, shift_buffer=True)
    planner = make_planner(cfg, KnowingModel(), np.random.default_rng(0))
    start = ToyState(torch.zeros(1, dtype=torch.long))
    prior = planner._prior_genomes(start, 3)
    wanted = ops.encode(TARGET.numpy(), cfg)
    assert prior.shape == (3, 3, 2) and np.allclose(prior[0], wanted)
    assert 0 < np.abs(prior[1:] - wanted).max() < 0.6 and np.abs(prior).max() <= 1.0
    planner.act(start)
    kept = planner.genomes.copy()  # sorted fittest first
    genomes = planner._initial(ToyState(torch.ones(1, dtype=torch.long)))
    assert np.array_equal(genomes[:5, :-1], kept[:5, 1:])  # the fittest five, shifted
    assert np.allclose(genomes[5], ops.encode(TARGET[[1, 2, 0]].numpy(), cfg))  # the prior from the new state


@pytest.mark.parametrize("change, message", [
    (dict(name="cem"), "seeds the populations of rhea and rmhc"),
    (dict(prior_plans=9), "more than the population of 8"),
    (dict(name="rmhc", prior_plans=2), "more than the population of 1"),
])
def test_a_prior_the_planner_cannot_use_is_refused(change, message):
    cfg = toy_cfg(population=8, prior_plans=1)
    with pytest.raises(ConfigError, match=message):
        make_planner(replace(cfg, **change), KnowingModel())
    with pytest.raises(ConfigError, match="no policy head; train one with `worldplan train-prior`"):
        make_planner(cfg, ToyModel())


def test_distillation_learns_the_planners_action_as_a_function_of_the_state(tmp_path):
    from worldplan.models.mdrnn import MDRNN
    from worldplan.training.loop import Trainer
    from worldplan.training.prior import PriorObjective

    generator = torch.Generator().manual_seed(0)

    def states(episodes: int) -> EpisodeStates:
        z, h = torch.randn(episodes, 201, 4, generator=generator), torch.randn(episodes, 201, 8, generator=generator)
        steer, pedal = torch.tanh(2 * z[:, :-1, 0]), z[:, :-1, 1]
        actions = torch.stack([steer, 0.3 * (pedal > 0), 0.5 * (pedal < -1)], -1)  # gas, or brake when slow
        zeros = torch.zeros(episodes, 200)
        return EpisodeStates(z, h, actions, zeros, zeros + 1, torch.full((episodes,), 200), torch.ones(episodes),
                             ["agent"] * episodes)

    torch.manual_seed(0)
    model = MDRNN(4, 8, 2).with_policy_head(32)
    task = PriorObjective(states(6), states(2), batch_size=64)
    before = task.evaluate(model)
    Trainer(model, task, TrainConfig(epochs=25, lr=3e-3), tmp_path, {}, progress=False, log=lambda _: None).run()
    after = task.evaluate(model)
    assert after["loss"] < 0.35 * after["mean_action_loss"] < before["loss"], (before, after)
    assert after["steer_corr"] > 0.95 and after["gas_corr"] > 0.8 and after["brake_corr"] > 0.6


@pytest.mark.slow
def test_train_prior_distils_the_agents_episodes_only_and_plans_with_them(tmp_path, tiny_checkpoints, capsys):
    vae, mdrnn = tiny_checkpoints
    agent = ["--set", f"collect.agent_model='{vae.parent}'",
             "--set", "collect.agent_noise=0", "--set", "collect.start='default'", "--set", "collect.max_steps=40",
             "--set", "planner.generations=2", "--set", "planner.horizon=4"]
    assert main(["collect", "--preset", "tiny", "--policy", "agent", "--episodes", "3", "--out", str(tmp_path / "a"),
                 "--no-progress", *agent]) == 0
    assert main(["collect", "--preset", "tiny", "--policy", "brownian", "--episodes", "2", "--out",
                 str(tmp_path / "b"), "--no-progress", "--set", "collect.max_steps=40"]) == 0
    args = ["train-prior", "--preset", "tiny", "--model", str(vae.parent), "--no-progress",
            "--set", "train_prior.epochs=3"]
    assert main([*args, str(tmp_path / "b"), "--out", str(tmp_path / "none")]) == 2
    assert "0 of the 2 episodes were driven by a planning agent" in capsys.readouterr().err
    assert main([*args, str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "prior")]) == 0
    out = capsys.readouterr().out
    assert "(2 of other policies left out)" in out and "correlation with the planner's steer" in out
    for name in ("model.pt", "eval.json", "prior_along_episode.png", "loss_curves.png"):
        assert (tmp_path / "prior" / name).is_file(), name
    with_prior, frozen = load_model(tmp_path / "prior/model.pt", "mdrnn"), load_model(mdrnn, "mdrnn")
    assert with_prior.policy_head is not None
    assert torch.equal(with_prior.lstm.weight_hh_l0, frozen.lstm.weight_hh_l0)  # the world model is untouched
    from worldplan.config import load_config
    from worldplan.planning.agent import load_agent

    cfg = load_config("tiny", overrides=["planner.prior_plans=2", "planner.precision='float32'"]).planner
    agent = load_agent(ModelFiles(vae, tmp_path / "prior/model.pt"), cfg)
    assert agent.act(np.zeros((64, 64, 3), dtype=np.uint8)).shape == (3,)
    with pytest.raises(ConfigError, match="no policy head"):
        load_agent(ModelFiles(vae, mdrnn), cfg)
