"""Planners on a toy model whose optimum is known, the operators, and the fast model step."""

from dataclasses import dataclass, replace

import numpy as np
import pytest
import torch

from worldplan.config import ConfigError, PlannerConfig, load_config
from worldplan.models.mdrnn import MDRNN
from worldplan.planning import operators as ops
from worldplan.planning.factory import make_planner
from worldplan.planning.precision import NEEDS, cpu_summary, describe_choice, int8_reduce_range, resolve, supported
from worldplan.planning.simulated_env import LatentState, SimulatedEnv

TARGET = torch.tensor([[0.5, 0.3, 0.0], [-0.5, 0.0, 0.6], [0.2, 0.15, 0.0]])  # a* per step, cycling


@dataclass
class ToyState:
    t: torch.Tensor  # (B,) the toy's one number per state: a time step, or (CliffModel) a position

    def __len__(self):
        return len(self.t)

    def repeat(self, batch):
        return ToyState(self.t.expand(batch).clone())

    def rows(self, index):
        return ToyState(self.t[index])


class ToyModel:
    """Reward -|a - a*_t|^2 per step: the best plan is known, its return is 0."""

    def __init__(self, target=TARGET):
        self.target = target  # (K, 3) a*_t for t = 0..K-1, cycling

    def step(self, actions, state):
        target = self.target[state.t % len(self.target)]
        return ToyState(state.t + 1), -((actions - target) ** 2).sum(1), torch.zeros(len(state))


def toy_cfg(**kw):
    base = PlannerConfig(horizon=3, generations=40, population=16, elitism=2, exclusive_gas_brake=True,
                         gas_cap=0.3, precision="float32")
    return replace(base, **kw)


def best_return(planner, cfg):
    planner.act(ToyState(torch.zeros(1, dtype=torch.long)))
    plan = torch.from_numpy(planner.last_plan)
    return float(-((plan - TARGET[: len(plan)]) ** 2).sum())


@pytest.mark.parametrize("name, tolerance", [("rhea", 0.2), ("rmhc", 0.3), ("cem", 0.1),
                                              ("random_shooting", 0.4)])
def test_planners_find_the_known_optimum(name, tolerance):
    cfg = toy_cfg(name=name, generations=200 if name == "rmhc" else 40)
    planner = make_planner(cfg, ToyModel(), np.random.default_rng(0))
    assert best_return(planner, cfg) > -tolerance
    planner.reset()  # CEM warm-starts from the shifted plan; start afresh at the same step
    first = planner.act(ToyState(torch.zeros(1, dtype=torch.long)))
    assert np.abs(first - TARGET[0].numpy()).max() < 0.3


def test_cem_finds_a_changed_optimum_at_its_next_decision():
    """Its warm start keeps the last plan (shifted), not the spread that collapsed onto it."""
    model = ToyModel()
    cem = make_planner(toy_cfg(name="cem"), model, np.random.default_rng(0))
    cem.act(ToyState(torch.zeros(1, dtype=torch.long)))
    model.target = TARGET * torch.tensor([-1.0, 1.0, 1.0])  # steer the other way
    cem.act(ToyState(torch.ones(1, dtype=torch.long)))
    wanted = model.target[[1, 2, 0]]  # a*_1, a*_2, a*_3
    assert float(((torch.from_numpy(cem.last_plan) - wanted) ** 2).sum()) < 0.1


def test_rhea_beats_random_shooting_at_the_same_budget():
    wins = 0
    for seed in range(10):
        # the same budget: 8 x (30 + 1) plans scored
        rhea = best_return(make_planner(toy_cfg(name="rhea", generations=30, population=8),
                                        ToyModel(), np.random.default_rng(seed)), None)
        shooting = best_return(make_planner(toy_cfg(name="random_shooting", generations=30, population=8),
                                            ToyModel(), np.random.default_rng(seed)), None)
        wins += rhea > shooting
    assert wins >= 7


def test_mcts_and_simple_agents_act_in_bounds():
    for name in ("mcts", "random", "nothing"):
        planner = make_planner(toy_cfg(name=name, mcts_iterations=30), ToyModel(), np.random.default_rng(0))
        action = planner.act(ToyState(torch.zeros(1, dtype=torch.long)))
        assert action.shape == (3,) and -1 <= action[0] <= 1 and 0 <= action[1] <= 0.3 and 0 <= action[2] <= 1
    assert np.all(make_planner(toy_cfg(name="nothing"), ToyModel()).act(None) == 0)
    mcts = make_planner(toy_cfg(name="mcts", mcts_iterations=400, mcts_actions=5), ToyModel(),
                        np.random.default_rng(0))
    action = mcts.act(ToyState(torch.zeros(1, dtype=torch.long)))
    assert action[0] == 0.5 and action[1] == 0.3  # the discrete action closest to a*_0


def test_same_seed_same_plan():
    a = make_planner(toy_cfg(name="rhea"), ToyModel(), np.random.default_rng(5))
    b = make_planner(toy_cfg(name="rhea"), ToyModel(), np.random.default_rng(5))
    start = ToyState(torch.zeros(1, dtype=torch.long))
    assert np.array_equal(a.act(start), b.act(start)) and np.array_equal(a.last_plans, b.last_plans)


# -- operators ---------------------------------------------------------------------------------

RNG = np.random.default_rng(0)
PARENTS = RNG.uniform(-1, 1, (2, 200, 10, 2))


@pytest.mark.parametrize("correlation", [0.0, 0.9])
@pytest.mark.parametrize("name", list(ops.MUTATIONS))
def test_mutations_stay_in_bounds_and_change_what_their_name_says(name, correlation):
    child = ops.MUTATIONS[name](PARENTS[0], np.random.default_rng(1), correlation)
    assert child.shape == PARENTS[0].shape and np.abs(child).max() <= 1
    changed = (child != PARENTS[0]).any(-1).sum(1)  # genes changed per genome
    if name == "uniform_1":
        assert (changed == 1).all()
    elif name == "uniform_subset":
        assert changed.min() >= 1 and changed.max() <= 10 and len(set(changed)) > 5
    else:  # each gene with p = 1/H: about one per genome on average, sometimes none
        assert 0.7 < changed.mean() < 1.3 and (changed == 0).any()


def test_crossovers_take_genes_from_the_parents_as_named():
    a, b = PARENTS
    rng = np.random.default_rng(2)
    one = ops.crossover_one_point(a, b, rng)
    for child, pa, pb in zip(one, a, b, strict=True):
        from_a = (child == pa).all(-1)
        cut = int(np.argmin(from_a))
        assert 1 <= cut <= 9 and from_a[:cut].all() and (child[cut:] == pb[cut:]).all()
    two = ops.crossover_two_point(a, b, rng)
    for child, pa, pb in zip(two, a, b, strict=True):
        from_b = (child == pb).all(-1)
        stretch = np.flatnonzero(from_b)
        assert len(stretch) >= 1 and (np.diff(stretch) == 1).all() and from_b[0] == False  # noqa: E712
        assert ((child == pa).all(-1) | from_b).all()
    uniform = ops.crossover_uniform(a, b, rng)
    assert (((uniform == a).all(-1)) | ((uniform == b).all(-1))).all()


def test_selections():
    fitness = np.array([-5.0, -3.0, -100.0, -1.0])  # all negative
    rng = np.random.default_rng(3)
    for name, select in ops.SELECTIONS.items():
        picks = select(fitness, 4000, rng)
        assert picks.min() >= 0 and picks.max() < 4, name
        share = np.bincount(picks, minlength=4) / 4000
        if name != "uniform":
            assert share[3] > share[0] > share[2], (name, share)  # fitter is picked more often
    tournament = ops.select_tournament(fitness, 1000, rng)
    assert not (tournament == 2).any()  # the worst never wins a tournament of two or more
    roulette = np.bincount(ops.select_roulette(np.full(4, -7.0), 4000, rng), minlength=4) / 4000
    assert np.allclose(roulette, 0.25, atol=0.04)  # all equal, all negative: uniform, no error


def test_shift_buffer_shifts_and_appends():
    genomes = PARENTS[0][:3]
    shifted = ops.shift(genomes, np.random.default_rng(0))
    assert np.array_equal(shifted[:, :-1], genomes[:, 1:]) and np.abs(shifted[:, -1]).max() <= 1
    planner = make_planner(toy_cfg(name="rhea", shift_buffer=True), ToyModel(), np.random.default_rng(0))
    planner.act(ToyState(torch.zeros(1, dtype=torch.long)))
    kept = planner.genomes.copy()
    generations0 = replace(planner.cfg, generations=0)
    planner.cfg, planner.evaluate.cfg = generations0, generations0
    planner.act(ToyState(torch.ones(1, dtype=torch.long)))
    assert {tuple(g[:-1].ravel()) for g in planner.genomes} == {tuple(g[1:].ravel()) for g in kept}


def test_correlated_genes_keep_uniform_marginals_and_change_smoothly():
    assert np.array_equal(ops.random_genomes(np.random.default_rng(3), 4, 6, 2),
                          np.random.default_rng(3).uniform(-1, 1, (4, 6, 2)))  # 0: the independent genes of before
    genomes = ops.random_genomes(np.random.default_rng(0), 4000, 12, 2, correlation=0.9)
    assert np.abs(genomes).max() <= 1
    assert np.allclose(np.quantile(genomes, [0.1, 0.25, 0.5, 0.75, 0.9]), [-0.8, -0.5, 0.0, 0.5, 0.8], atol=0.02)
    scores = ops._to_normal(genomes)
    lag1 = np.corrcoef(scores[:, :-1].ravel(), scores[:, 1:].ravel())[0, 1]
    assert lag1 == pytest.approx(0.9, abs=0.01)

    def sign_changes(g):
        return float(np.mean(np.sign(g[:, 1:, 0]) != np.sign(g[:, :-1, 0])))

    independent = ops.random_genomes(np.random.default_rng(0), 4000, 12, 2)
    assert sign_changes(genomes) < 0.2 < 0.45 < sign_changes(independent)
    child = ops.mutate_uniform_all(genomes, np.random.default_rng(2), correlation=0.9)
    fresh = (child != genomes).any(-1)  # (n, H) the mutated genes
    fresh[:, 0] = False  # a plan's first gene has no gene before it
    before, after = np.nonzero(fresh)
    follows = np.corrcoef(ops._to_normal(child[before, after - 1]).ravel(),
                          ops._to_normal(child[before, after]).ravel())[0, 1]
    assert len(before) > 2000 and follows == pytest.approx(0.9, abs=0.02)  # a mutated gene follows its predecessor
    shifted = ops.shift(genomes, np.random.default_rng(1), correlation=0.9)
    assert np.array_equal(shifted[:, :-1], genomes[:, 1:])
    appended = ops._to_normal(shifted[:, -2:])
    assert np.corrcoef(appended[:, 0].ravel(), appended[:, 1].ravel())[0, 1] == pytest.approx(0.9, abs=0.02)


def test_correlated_sampling_finds_a_steady_optimum_better_at_the_same_budget():
    steady = ToyModel(TARGET[:1])  # the same best action at every step
    wins = 0
    for seed in range(10):
        returns = []
        for rho in (0.0, 0.95):
            cfg = toy_cfg(name="random_shooting", horizon=10, generations=7, population=8, gene_correlation=rho)
            planner = make_planner(cfg, steady, np.random.default_rng(seed))
            planner.act(ToyState(torch.zeros(1, dtype=torch.long)))
            returns.append(float(-((torch.from_numpy(planner.last_plan) - TARGET[0]) ** 2).sum()))
        wins += returns[1] > returns[0]
    assert wins >= 8


def test_decode_caps_gas_and_brake_and_keeps_them_exclusive():
    genomes = np.random.default_rng(0).uniform(-1, 1, (100, 5, 2))
    actions = ops.decode(genomes, PlannerConfig(gas_cap=0.3))
    assert actions[..., 1].max() <= 0.3 and not ((actions[..., 1] > 0) & (actions[..., 2] > 0)).any()
    assert actions[..., 2].max() > 0.95  # brakes are not capped unless asked
    capped = ops.decode(genomes, PlannerConfig(gas_cap=0.3, brake_cap=0.2))
    assert np.allclose(capped[..., 2], actions[..., 2] * 0.2) and np.array_equal(capped[..., :2], actions[..., :2])
    both = ops.decode(np.random.default_rng(0).uniform(-1, 1, (100, 5, 3)),
                      PlannerConfig(gas_cap=0.3, exclusive_gas_brake=False))
    assert both[..., 1].max() <= 0.3 and both[..., 2].max() <= 1 and both.min() >= -1


# -- the fast model step -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def mdrnn():
    torch.manual_seed(0)
    return MDRNN(32, 64, 5).eval()


def test_float32_step_equals_the_mdrnn_module(mdrnn):
    env = SimulatedEnv(mdrnn, 0.0, "float32")
    z, a = torch.randn(6, 32), torch.rand(6, 3)
    state = env.initial_state(z)
    state = LatentState(z, torch.randn(6, 64) * 0.3, torch.randn(6, 64) * 0.3)
    nxt, reward, terminal = env.step(a, state)
    with torch.no_grad():
        pred, (h, c) = mdrnn.step(z, a, (state.h, state.c))
    mode = pred.mu[torch.arange(6), pred.log_pi.argmax(-1)]
    assert torch.allclose(nxt.h, h, atol=1e-6) and torch.allclose(nxt.c, c, atol=1e-6)
    assert torch.allclose(nxt.z, mode, atol=1e-5) and torch.allclose(reward, pred.reward, atol=1e-6)
    assert torch.allclose(terminal, pred.terminal_logit, atol=1e-6)


def stepped_rewards(env, actions, root):
    """Plans (N, T, 3) from one root state, one ``env.step`` at a time -> rewards (T, N), final state."""
    rewards, state = [], root.repeat(len(actions))
    for t in range(actions.shape[1]):
        state, reward, _ = env.step(actions[:, t], state)
        rewards.append(reward)
    return torch.stack(rewards), state


def test_a_tile_event_model_imagines_the_expected_reward_of_its_module():
    """Planning reads the reward a tile-event head implies (chance x tile + penalty), step by step
    as in whole plans; the steps before a row's first stay 0, which the planners' sums rely on."""
    torch.manual_seed(0)
    mdrnn = MDRNN(32, 64, 5, reward_head="tile_event", tile_reward=3.3, step_reward=-0.1).eval()
    env = SimulatedEnv(mdrnn, 0.0, "float32")
    state = LatentState(torch.randn(6, 32), torch.randn(6, 64) * 0.3, torch.randn(6, 64) * 0.3)
    actions = torch.rand(6, 3)
    _, reward, _ = env.step(actions, state)
    with torch.no_grad():
        pred, _ = mdrnn.step(state.z, actions, (state.h, state.c))
    assert torch.allclose(reward, pred.reward, atol=1e-6)
    root = LatentState(torch.randn(1, 32), torch.zeros(1, 64), torch.zeros(1, 64))
    plans = torch.rand(4, 5, 3)
    full = env.imagine(plans, root)
    assert torch.allclose(full.reward, stepped_rewards(env, plans, root)[0], atol=1e-6)  # as a step reads it
    first = np.array([0, 0, 2, 5])
    rows = torch.arange(4)
    part = env.imagine(plans, root, first, LatentState(full.z[first, rows], full.h[first, rows], full.c[first, rows]))
    assert torch.allclose(part.reward[2:, 2], full.reward[2:, 2], atol=1e-6)
    assert (part.reward[:2, 2] == 0).all() and (part.reward[:, 3] == 0).all()


@pytest.mark.parametrize("precision", ["auto", "bfloat16", "int8"])
def test_low_precision_plans_rank_like_float32(mdrnn, precision):
    """Fitness of 64 random 10-step plans: each precision this CPU runs fast and faithfully (and
    ``auto``, which play and benchmark use) keeps the ranking (Spearman > 0.95)."""
    if precision != "auto" and not supported(precision):
        pytest.skip(f"{precision}: this CPU lacks {' or '.join(NEEDS[precision])} ({cpu_summary()})")
    cfg = PlannerConfig(precision="float32")
    genomes = np.random.default_rng(0).uniform(-1, 1, (64, 10, 2))
    start = LatentState(torch.randn(1, 32), *mdrnn.initial_state(1))
    ranks = []
    for p in ("float32", precision):
        planner = make_planner(replace(cfg, precision=p), SimulatedEnv(mdrnn, 0.0, p))
        ranks.append(np.argsort(np.argsort(planner.evaluate(genomes, start))))
    assert np.corrcoef(*ranks)[0, 1] > 0.95


@pytest.fixture
def avx2_only(monkeypatch):
    """This machine taken for a CPU with AVX2 but neither VNNI nor BF16 (most laptops)."""
    from worldplan.planning import precision

    monkeypatch.setattr(precision, "cpu_info", lambda: ("an AVX2 laptop", frozenset({"avx2", "fma", "avx_vnni"})))


def test_int8_never_takes_the_saturating_path_without_vnni(mdrnn, avx2_only):
    """Without VNNI fbgemm sums pairs of u8 x s8 products in int16: int8 there quantises activations
    to 7 bits, whatever the precision was asked as."""
    for asked in ("auto", "int8"):
        model = SimulatedEnv(mdrnn, 0.0, asked)
        assert model.precision == "int8" and model._lstm.reduce_range and model._head.reduce_range


@pytest.mark.skipif(not supported("int8"), reason=f"fbgemm does not serve this CPU ({cpu_summary()})")
def test_int8_with_7_bit_activations_ranks_plans_like_float32(mdrnn, avx2_only):
    """What an AVX2 CPU computes (7-bit activations do not saturate there, so its sums are exact
    as here): the ranking of 64 random plans holds (Spearman > 0.95)."""
    genomes = np.random.default_rng(0).uniform(-1, 1, (64, 10, 2))
    start = LatentState(torch.randn(1, 32), *mdrnn.initial_state(1))
    ranks = []
    for p in ("float32", "int8"):
        model = SimulatedEnv(mdrnn, 0.0, p)
        assert model._lstm.reduce_range == (p == "int8")
        planner = make_planner(PlannerConfig(precision=p), model)
        ranks.append(np.argsort(np.argsort(planner.evaluate(genomes, start))))
    assert np.corrcoef(*ranks)[0, 1] > 0.95


def test_auto_precision_follows_the_cpu_flags():
    assert resolve("auto", frozenset({"avx2", "avx512f", "avx512_vnni", "avx512_bf16"})) == "int8"
    assert resolve("auto", frozenset({"avx2", "avx512f", "avx512_bf16"})) == "bfloat16"
    assert resolve("auto", frozenset({"avx2", "avx512f", "avx_vnni"})) == "int8"  # with 7-bit activations
    assert int8_reduce_range(frozenset({"avx2", "avx_vnni"})) and not int8_reduce_range(frozenset({"avx512_vnni"}))
    assert resolve("auto", frozenset({"asimd", "neon"})) == "float32"  # ARM: fbgemm does not serve it
    assert "no fbgemm" in describe_choice("auto", frozenset({"asimd"}))
    assert "7-bit" in describe_choice("auto", frozenset({"avx2"})) and describe_choice(
        "auto", frozenset({"avx512_vnni"})) == "int8 (VNNI)"
    assert resolve("auto", frozenset()) == "float32" and resolve("int8", frozenset()) == "int8"
    with pytest.raises(ValueError, match="precision"):
        resolve("int4")
    assert SimulatedEnv(MDRNN(4, 8, 2), 0.0, "auto").precision == resolve("auto")


def test_a_rollout_started_mid_plan_continues_exactly(mdrnn):
    """Rows started from remembered states at step first[i] end where the full rollout ends (to
    float32 rounding: the BLAS of some CPUs, AVX2-only ones among them, rounds a row's product
    differently with the number of rows beside it, so a row may differ in its last bits)."""
    env = SimulatedEnv(mdrnn, 0.0, "float32")
    root = LatentState(torch.randn(1, 32), torch.randn(1, 64) * 0.3, torch.randn(1, 64) * 0.3)
    actions = torch.rand(5, 7, 3)
    full = env.imagine(actions, root)
    stepped, state = stepped_rewards(env, actions, root)
    assert torch.allclose(full.reward, stepped, atol=1e-6)
    assert torch.allclose(full.final().h, state.h, atol=1e-6)
    first = np.array([0, 0, 3, 3, 7])
    rows = torch.arange(5)
    starts = LatentState(full.z[first, rows], full.h[first, rows], full.c[first, rows])
    part = env.imagine(actions, root, first, starts)
    assert torch.allclose(part.final().h, full.final().h, atol=1e-6)
    assert torch.allclose(part.final().z, full.final().z, atol=1e-5)
    assert torch.allclose(part.reward[3:, 2:4], full.reward[3:, 2:4], atol=1e-6) and (part.reward[:3, 2:] == 0).all()


@pytest.mark.parametrize("name, mutation", [("rhea", "uniform_all"), ("rhea", "uniform_subset"), ("rmhc", "uniform_1")])
def test_prefix_reuse_chooses_the_same_plans_with_fewer_model_steps(mdrnn, name, mutation):
    """At float32 the plans chosen with prefix reuse equal those chosen without it, same seed,
    over several decisions (shift buffer on, actions held 2 steps), for fewer model steps."""
    cfg = PlannerConfig(name=name, population=8, horizon=6, generations=6, mutation=mutation, shift_buffer=True,
                        action_repeat=2, precision="float32")
    runs = {}
    for reuse in (False, True):
        planner = make_planner(replace(cfg, reuse_prefixes=reuse), SimulatedEnv(mdrnn, 0.0, "float32"),
                               np.random.default_rng(3))
        torch.manual_seed(1)
        plans, fitness = [], []
        for _ in range(4):
            start = LatentState(torch.randn(1, 32), torch.randn(1, 64) * 0.3, torch.randn(1, 64) * 0.3)
            plans.append(planner.act(start))
            fitness.append(planner.last_fitness)
        runs[reuse] = np.array(plans), np.concatenate(fitness), planner.evaluate.latent_steps
    assert np.array_equal(runs[False][0], runs[True][0])
    assert np.allclose(runs[False][1], runs[True][1], atol=1e-5)
    assert runs[True][2] < 0.9 * runs[False][2]


def test_sampling_temperature_in_the_fast_step(mdrnn):
    """At temperature 1 the kernel draws next z from the MDRNN's mixture (mean and variance per
    dimension within sampling error); at 0 it returns the likeliest component's mean."""
    g = torch.Generator().manual_seed(0)
    n = 4000
    env = SimulatedEnv(mdrnn, 1.0, "float32", generator=g)
    z0, a = torch.randn(1, 32, generator=g), torch.rand(1, 3, generator=g)
    state = env.initial_state(z0).repeat(n)
    draws = env.step(a.expand(n, 3), state)[0].z
    with torch.no_grad():
        law, _ = mdrnn.step(z0, a, mdrnn.initial_state(1))
    pi = law.log_pi.exp()[0][:, None]  # (K, 1)
    mu, var = law.mu[0], (2 * law.log_sigma[0]).exp()  # (K, N_z)
    mean = (pi * mu).sum(0)
    variance = (pi * (var + mu ** 2)).sum(0) - mean ** 2
    assert ((draws.mean(0) - mean).abs() < 5 * (variance / n).sqrt()).all()
    assert ((draws.var(0) / variance - 1).abs() < 0.15).all()
    mode, _, _ = SimulatedEnv(mdrnn, 0.0, "float32").step(a.expand(n, 3), state)
    assert torch.allclose(mode.z[0], mu[law.log_pi[0].argmax()], atol=1e-5) and (mode.z.std(0) < 1e-6).all()


def test_the_mixture_mean_is_imagined_step_after_step_and_refused_with_sampling(mdrnn):
    """With latent "mean" every imagined z is the mixture's mean of the step before's prediction (the
    components' means weighed by their probabilities), fed back as the next input: the model's own
    cell and head, one step at a time, give the same rollout."""
    g = torch.Generator().manual_seed(2)
    actions = torch.rand(3, 6, 3, generator=g) * 2 - 1
    root = LatentState(torch.randn(1, 32, generator=g), torch.randn(1, 64, generator=g) * 0.3,
                       torch.randn(1, 64, generator=g) * 0.3)
    imagined = SimulatedEnv(mdrnn, 0.0, "float32", latent="mean").imagine(actions, root)
    z, state = root.repeat(3).z, (root.repeat(3).h, root.repeat(3).c)
    with torch.no_grad():
        for t in range(6):
            law, state = mdrnn.step(z, actions[:, t], state)
            z = (law.log_pi.exp()[..., None] * law.mu).sum(1)
            assert torch.allclose(imagined.z[t + 1], z, atol=1e-5)
            assert torch.allclose(imagined.reward[t], law.reward, atol=1e-5)
    likeliest = SimulatedEnv(mdrnn, 0.0, "float32").imagine(actions, root)
    assert not torch.allclose(likeliest.z[1], imagined.z[1], atol=1e-3)  # the two differ on a random model
    with pytest.raises(ValueError, match="temperature 0"):
        SimulatedEnv(mdrnn, 1.0, "float32", latent="mean")
    with pytest.raises(ConfigError, match="imagined_latent"):
        load_config(overrides=["planner.imagined_latent=mean", "planner.temperature=0.5"])


def test_a_workers_agent_imagines_as_its_planner_says(tiny_checkpoints):
    """A worker keeps one simulator per way of imagining: an agent asking for the mixture's mean gets
    it even after one that asked for the likeliest component (and the other way round)."""
    from worldplan.config import EnvConfig
    from worldplan.evaluation import workers
    from worldplan.models.world_model import ModelFiles

    vae, mdrnn_path = tiny_checkpoints
    workers.setup_agent_worker(EnvConfig(), workers.model_payload(ModelFiles(vae, mdrnn_path)))
    cfg = PlannerConfig(precision="float32")
    for latent in ("likeliest", "mean", "likeliest"):
        assert workers.worker_agent(replace(cfg, imagined_latent=latent)).model.latent == latent


class CountingModel(ToyModel):
    def __init__(self):
        super().__init__()
        self.steps = 0

    def step(self, actions, state):
        self.steps += 1
        return super().step(actions, state)


def test_fitness_options_action_repeat_and_monte_carlo():
    from worldplan.planning.base import PlanEvaluator

    genomes = np.random.default_rng(0).uniform(-1, 1, (5, 3, 2))
    start = ToyState(torch.zeros(1, dtype=torch.long))
    model = CountingModel()
    total = PlanEvaluator(toy_cfg(), model, np.random.default_rng(0))(genomes, start)
    assert model.steps == 3
    # discounted: step t's reward weighs gamma^t
    rewards = []
    actions = torch.from_numpy(PlanEvaluator(toy_cfg(), model, np.random.default_rng(0)).actions(genomes))
    s = start.repeat(5)
    for t in range(3):
        s, r, _ = ToyModel().step(actions[:, t], s)
        rewards.append(r)
    discounted_cfg = toy_cfg(fitness="discounted", gamma=0.5)
    discounted = PlanEvaluator(discounted_cfg, model, np.random.default_rng(0))(genomes, start)
    expected = rewards[0] + 0.5 * rewards[1] + 0.25 * rewards[2]
    assert np.allclose(discounted, expected.numpy(), atol=1e-5) and np.allclose(total, sum(rewards).numpy(), atol=1e-5)
    model.steps = 0
    PlanEvaluator(toy_cfg(action_repeat=2), model, np.random.default_rng(0))(genomes, start)
    assert model.steps == 6  # each planned action held for two model steps
    model.steps = 0
    with_mc = PlanEvaluator(toy_cfg(mc_rollouts=4, mc_length=2), model, np.random.default_rng(0))(genomes, start)
    assert model.steps == 5 and (with_mc < total).all()  # random continuations only add (negative) reward


def test_every_scored_plan_is_kept_for_plots():
    cfg = toy_cfg(name="rhea", generations=5, population=8, elitism=2)
    planner = make_planner(cfg, ToyModel(), np.random.default_rng(0))
    planner.act(ToyState(torch.zeros(1, dtype=torch.long)))
    assert planner.last_evaluated.shape == (8 + 5 * 6, 3, 3)  # initial population + children
    assert planner.last_plans.shape == (8, 3, 3) and np.array_equal(planner.last_plan, planner.last_plans[0])


# -- a value past the horizon ------------------------------------------------------------------


class CliffModel:
    """Steering right pays 0.1 a step within the horizon, but beyond it lies a cliff: the value
    of a state falls by 1 per unit right. The best plan within the horizon steers right; the best
    plan with the value steers left. ``terminal`` sets the terminal logit of every step."""

    has_value = True

    def __init__(self, terminal: float = -30.0):
        self.terminal = terminal

    def step(self, actions, state):
        return ToyState(state.t + actions[:, 0]), 0.1 * actions[:, 0], torch.full((len(state),), self.terminal)

    def value(self, state):
        return -state.t


@pytest.mark.parametrize("name", ["rhea", "rmhc", "cem", "random_shooting", "mcts"])
def test_a_value_shows_the_planner_an_optimum_beyond_its_horizon(name):
    steer = {}
    for weight in (0.0, 1.0):
        cfg = toy_cfg(name=name, value_weight=weight, gamma=1.0, generations=60 if name == "rmhc" else 20,
                      mcts_iterations=200)
        steer[weight] = make_planner(cfg, CliffModel(), np.random.default_rng(0)).act(ToyState(torch.zeros(1)))[0]
    assert steer[0.0] > 0.3 and steer[1.0] < -0.3, steer


def test_the_terminal_head_masks_the_future_and_the_value():
    from worldplan.planning.base import PlanEvaluator

    genomes = np.full((1, 3, 2), 0.5)  # steer 0.5 for 3 steps: rewards 0.05 each, value -1.5
    cfg = toy_cfg(value_weight=1.0, gamma=1.0)
    alive = PlanEvaluator(cfg, CliffModel(-30.0), np.random.default_rng(0))(genomes, ToyState(torch.zeros(1)))
    assert np.allclose(alive, 3 * 0.05 - 1.5, atol=1e-6)
    ended = PlanEvaluator(cfg, CliffModel(30.0), np.random.default_rng(0))(genomes, ToyState(torch.zeros(1)))
    assert np.allclose(ended, 0.05, atol=1e-6)  # the game surely ends after the first step: nothing after counts
    with pytest.raises(ValueError, match="no value head"):
        make_planner(cfg, ToyModel())


def test_prefix_reuse_with_a_value_scores_as_without(mdrnn):
    """The value and the terminal mask through the reused path equal the step-by-step ones."""
    valued = mdrnn.with_value_head(8)
    cfg = PlannerConfig(population=8, horizon=6, generations=5, mutation="uniform_all", action_repeat=2,
                        value_weight=0.7, gamma=0.9, precision="float32")
    start = LatentState(torch.randn(1, 32), torch.randn(1, 64) * 0.3, torch.randn(1, 64) * 0.3)
    runs = []
    for reuse in (False, True):
        planner = make_planner(replace(cfg, reuse_prefixes=reuse), SimulatedEnv(valued, 0.0, "float32"),
                               np.random.default_rng(3))
        runs.append((planner.act(start), planner.last_fitness))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.allclose(runs[0][1], runs[1][1], atol=1e-5)


# -- the ensemble: disagreement, and plans that pay for it -------------------------------------------


def _with_ensemble(mdrnn, members=4):
    torch.manual_seed(1)
    model = mdrnn.with_ensemble(members).eval()
    with torch.no_grad():
        model.ensemble_head.weight.mul_(3.0)  # members that disagree visibly
    return model


@pytest.mark.parametrize("precision", ["float32", "int8"])
def test_the_ensemble_leaves_imagination_as_it_was_and_its_spread_is_the_members(mdrnn, precision):
    if not supported(precision):
        pytest.skip(f"{precision} is not supported on this CPU")
    model = _with_ensemble(mdrnn)
    root = LatentState(torch.randn(1, 32), torch.randn(1, 64) * 0.3, torch.randn(1, 64) * 0.3)
    actions = torch.rand(5, 7, 3) * 2 - 1
    plain, ensembled = SimulatedEnv(mdrnn, 0.0, precision), SimulatedEnv(model, 0.0, precision)
    a, b = plain.imagine(actions, root), ensembled.imagine(actions, root)
    tolerance = 1e-6 if precision == "float32" else 0.05  # int8's dynamic scales see the extra rows' outputs
    assert torch.allclose(a.z, b.z, atol=tolerance) and torch.allclose(a.reward, b.reward, atol=tolerance)
    assert (a.disagreement == 0).all() and (a.latent_disagreement == 0).all()
    with torch.no_grad():
        rewards, latents = model.members(b.h[1:])  # the members after each step, (T, N, M) and (T, N, M, N_z)
    assert torch.allclose(b.disagreement, rewards.std(-1, unbiased=False), atol=tolerance)
    assert torch.allclose(b.latent_disagreement, latents.var(-2, unbiased=False).mean(-1).sqrt(), atol=tolerance)
    assert (b.disagreement > 0).all()


def test_a_pessimistic_planner_counts_the_disagreement_against_each_step(mdrnn):
    """fitness(lambda) = fitness(0) - lambda sum_t spread_t, plan by plan; and a model without an
    ensemble is refused in one line."""
    from worldplan.config import ConfigError
    from worldplan.planning.base import PlanEvaluator

    model = SimulatedEnv(_with_ensemble(mdrnn), 0.0, "float32")
    cfg = PlannerConfig(horizon=5, action_repeat=2, precision="float32")
    genomes = ops.random_genomes(np.random.default_rng(0), 6, 5, 2)
    root = LatentState(torch.randn(1, 32), torch.randn(1, 64) * 0.3, torch.randn(1, 64) * 0.3)
    plain = PlanEvaluator(cfg, model, np.random.default_rng(0))(genomes, root)
    imagined = model.imagine(torch.from_numpy(PlanEvaluator(cfg, model, np.random.default_rng(0)).actions(genomes)),
                             root)
    for reuse in (True, False):
        pessimistic = replace(cfg, pessimism=2.0, latent_pessimism=0.5, reuse_prefixes=reuse)
        fitness = PlanEvaluator(pessimistic, model, np.random.default_rng(0))(genomes, root)
        penalty = (2.0 * imagined.disagreement + 0.5 * imagined.latent_disagreement).sum(0).double().numpy()
        assert np.allclose(fitness, plain - penalty, atol=1e-4)
    with pytest.raises(ConfigError, match="planner.pessimism is 1.0 but the world model has no ensemble"):
        PlanEvaluator(replace(cfg, pessimism=1.0), SimulatedEnv(mdrnn, 0.0, "float32"), np.random.default_rng(0))


def test_a_planner_may_pay_each_step_the_members_mean_reward(mdrnn):
    """reward_source = "members": a plan's fitness is the sum of the ensemble members' mean reward
    along it (pessimism counted against it as before), with and without prefix reuse; a model
    without an ensemble is refused in one line."""
    from worldplan.config import ConfigError
    from worldplan.planning.base import PlanEvaluator

    model = SimulatedEnv(_with_ensemble(mdrnn), 0.0, "float32")
    cfg = PlannerConfig(horizon=5, action_repeat=2, precision="float32", reward_source="members")
    genomes = ops.random_genomes(np.random.default_rng(1), 6, 5, 2)
    root = LatentState(torch.randn(1, 32), torch.randn(1, 64) * 0.3, torch.randn(1, 64) * 0.3)
    imagined = model.imagine(torch.from_numpy(PlanEvaluator(cfg, model, np.random.default_rng(0)).actions(genomes)),
                             root)
    assert not torch.allclose(imagined.member_reward, imagined.reward)  # the two sources differ
    for reuse in (True, False):
        for lam in (0.0, 1.5):
            fitness = PlanEvaluator(replace(cfg, reuse_prefixes=reuse, pessimism=lam), model,
                                    np.random.default_rng(0))(genomes, root)
            expected = (imagined.member_reward - lam * imagined.disagreement).sum(0).double().numpy()
            assert np.allclose(fitness, expected, atol=1e-4)
    with pytest.raises(ConfigError, match="reward_source is 'members' but the world model has no ensemble"):
        PlanEvaluator(cfg, SimulatedEnv(mdrnn, 0.0, "float32"), np.random.default_rng(0))


def test_without_the_members_latents_their_rewards_are_the_same_and_cost_fewer_rows(mdrnn):
    """A planner that counts no latent spread plans in a simulator that multiplies only the members'
    reward rows: the same rewards and reward spread, no latent spread; one that counts it gets them."""
    from worldplan.planning.agent import planning_model

    model = _with_ensemble(mdrnn)
    root = LatentState(torch.randn(1, 32), torch.randn(1, 64) * 0.3, torch.randn(1, 64) * 0.3)
    actions = torch.rand(5, 7, 3) * 2 - 1
    full = SimulatedEnv(model, 0.0, "float32").imagine(actions, root)
    lean_model = planning_model(model, PlannerConfig(precision="float32", pessimism=1.0))
    lean = lean_model.imagine(actions, root)
    assert lean_model.member_width == 1 and planning_model(model, PlannerConfig(latent_pessimism=0.5)).member_width > 1
    for name in ("reward", "disagreement", "member_reward", "z"):
        assert torch.allclose(getattr(lean, name), getattr(full, name), atol=1e-6), name
    assert (lean.latent_disagreement == 0).all() and (full.latent_disagreement > 0).all()
