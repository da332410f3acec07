"""The configuration's schema: one dataclass per component, every field with a one-line doc and,
where it makes sense, a range or a set of choices (:func:`param`), and :class:`ConfigError`."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import tomli_w

POLICY_NAMES = ("brownian", "expert", "noisy_expert", "passive", "agent")
START_MODES = ("default", "random", "corner", "grass")
UNPRIVILEGED_POLICIES = ("brownian", "passive")  # what learning from nothing may start from
# the planner's numbers that iterate.collect_planner may change for collection (how hard and how far it drives)
COLLECT_PLANNER_KEYS = ("gas_cap", "brake_cap", "horizon", "generations", "population", "value_weight",
                        "pessimism")


class ConfigError(ValueError):
    """A configuration problem; the message is one line and names the offending key."""


def param(default: Any, doc: str, *, low: float | None = None, high: float | None = None,
          choices: tuple[str, ...] | None = None, keys: tuple[str, ...] | None = None,
          proportions: bool = True) -> Any:
    """A config field with a one-line ``doc``, an optional inclusive range and allowed values.

    ``keys`` restricts the keys of a ``dict[str, float]`` field; such a field holds proportions (not
    empty, not all zero) unless ``proportions`` is false (weights: any or none may be given).
    """
    meta = {"doc": doc, "low": low, "high": high, "choices": choices, "keys": keys, "proportions": proportions}
    if isinstance(default, (dict, list)):
        return field(default_factory=lambda: type(default)(default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass
class EnvConfig:
    """The CarRacing-v3 layer."""

    frame_size: int = param(64, "side of the square observation in pixels: 64 (resized) or 96 (raw)",
                            choices=(64, 96))
    zoom_frames: int = param(50, "no-op frames run inside reset() while the camera zooms in; "
                                 "they count towards the score and the time limit", low=0, high=100)
    time_limit: int = param(1000, "game frames per episode including the zoom frames (the game's own "
                                  "limit is 1000)", low=1)
    corner_turn: float = param(0.7, "heading change in radians over corner_span tiles that marks a corner",
                               low=0.1, high=3.2)
    corner_span: int = param(12, "tiles over which a corner's heading change is measured", low=2)
    corner_lead: int = param(10, "a corner start puts the car this many tiles before the corner", low=1)
    renderer: str = param("fast", "how the road and grass are drawn: 'fast' (vectorised, byte-identical frames) or "
                                  "gymnasium's own 'stock' code (the same frames, slower)",
                          choices=("fast", "stock"))


@dataclass
class BrownianConfig:
    """Brownian random policy: ``a_{t+1} = clip(a_t + sqrt(dt) * N(0, 1))`` per component."""

    dt: float = param(0.02, "time step of the Brownian motion (default: one game frame, 1/50 s); larger is jumpier",
                      low=1e-6, high=10.0)
    exclusive_gas_brake: bool = param(False, "one component in [-1, 1] drives gas (>0) or brake (<0), "
                                             "never both")
    pedal_bias: float = param(0.0, "with exclusive_gas_brake: added to that component before it is split "
                                   "into gas and brake (> 0: more gas, less brake; the walk itself is unchanged)",
                              low=-1.0, high=1.0)


@dataclass
class ExpertConfig:
    """Expert driver on privileged state: pure pursuit plus a curvature speed profile."""

    lookahead: float = param(6.0, "pure-pursuit look-ahead distance at standstill (world units)", low=0.5)
    lookahead_per_speed: float = param(0.25, "extra look-ahead per unit of speed (seconds)", low=0.0)
    steer_gain: float = param(1.0, "steering command per radian of pursuit angle", low=0.0)
    yaw_damping: float = param(0.1, "seconds of the car's turn rate subtracted from the pursuit angle "
                                    "(damps spins and overshoot)", low=0.0)
    max_speed: float = param(95.0, "target speed on straights (world units per second)", low=1.0)
    lateral_accel: float = param(100.0, "lateral acceleration the speed profile allows in corners "
                                        "(speed^2 * curvature)", low=1.0)
    brake_accel: float = param(40.0, "deceleration the speed profile assumes when braking before a "
                                     "corner (units/s^2)", low=1.0)
    curvature_window: int = param(5, "tiles over which the curvature of the centre line is measured", low=1)
    recovery_speed: float = param(30.0, "target speed while off the road or facing away from it", low=1.0)
    gas: float = param(0.6, "gas applied when below the target speed", low=0.0, high=1.0)
    brake: float = param(0.7, "brake applied when well above the target speed", low=0.0, high=1.0)
    steer_noise: float = param(0.1, "noisy_expert: std of the (smoothed) steering noise", low=0.0)
    drift_prob: float = param(0.004, "noisy_expert: chance per step of starting a drift-out", low=0.0, high=1.0)
    drift_steps: int = param(15, "noisy_expert: length of a drift-out (hard steer and full gas) in steps",
                             low=1)
    stall_prob: float = param(0.0, "noisy_expert: chance that a drift-out ends in a stall on the spot (full "
                                   "brake for stall_steps steps, then drive back to the road)", low=0.0, high=1.0)
    stall_steps: int = param(60, "noisy_expert: steps of full brake a stall after a drift-out lasts", low=1)
    overspeed_prob: float = param(0.0, "chance per step of starting a reckless stretch: full gas up to the speed "
                                       "cap, no braking for corners, so corners are entered too fast; once off "
                                       "the road it brakes and drives back (recorded)", low=0.0, high=1.0)
    overspeed_steps: int = param(100, "length of a reckless stretch in steps", low=1)
    speed_change_prob: float = param(0.0, "chance per step of drawing a new speed cap and new pedal strengths "
                                          "(0: always the full profile); varied speeds teach the model what "
                                          "gas and brake do", low=0.0, high=1.0)
    stop_prob: float = param(0.25, "with speed_change_prob > 0: share of the drawn speed caps that are a stop "
                                   "(cap 0)", low=0.0, high=1.0)
    turn_prob: float = param(0.0, "chance per step of turning round to drive the track the wrong way for "
                                  "turn_steps steps, over the road it has driven (which pays nothing), and "
                                  "then turning back: what a spin teaches the planner to undo", low=0.0, high=1.0)
    turn_steps: int = param(150, "steps a turn round lasts before the driver turns back", low=1)


@dataclass
class CollectConfig:
    """Data collection."""

    episodes: int = param(8, "number of episodes the dataset must hold", low=1, high=1_000_000)
    workers: int = param(2, "worker processes", low=1, high=256)
    seed: int = param(0, "base seed: episode i uses track seed seed + i", low=0)
    max_steps: int = param(1000, "cap on recorded steps per episode", low=1)
    policy: str = param("brownian", "collection policy, or 'mixed' to draw one per episode from mix",
                        choices=POLICY_NAMES + ("mixed",))
    start: str = param("default", "where episodes start: the game's start, a random road tile, a corner; "
                                  "'mixed' draws from start_mix", choices=START_MODES + ("mixed",))
    mix: dict = param({"expert": 0.2, "noisy_expert": 0.4, "brownian": 0.3, "passive": 0.1},
                      "policy proportions for policy='mixed'", keys=POLICY_NAMES, high=1e6)
    start_mix: dict = param({"default": 0.3, "random": 0.4, "corner": 0.3},
                            "start proportions for start='mixed'", keys=START_MODES, high=1e6)
    agent_model: str = param("", "policy 'agent': the model directory (model.json; a trainer's run directory is "
                                 "one) of the planning agent that drives")
    agent_noise: float = param(0.1, "policy 'agent': std of the Gaussian exploration noise added to its actions",
                               low=0.0)
    agent_excursions: float = param(0.0, "policy 'agent': the chance at each step (outside one) that an excursion "
                                    "begins: a random action (steer in [-1, 1], gas in [0, 1], no brake) held for "
                                    "agent_excursion_steps steps in place of the planner's; 0: none", low=0.0, high=1.0)
    agent_excursion_steps: int = param(15, "policy 'agent': steps one excursion holds its random action", low=1)


@dataclass
class VaeConfig:
    """ConvVAE."""

    n_z: int = param(32, "latent size N_z", choices=(32, 64))
    kl_weight: float = param(1.0, "weight of the KL term against the per-image summed MSE", low=0.0)
    kl_tolerance: float = param(0.0, "free bits: each image's KL is floored at this many nats per latent "
                                     "dimension times N_z (World Models: 0.5), so z may keep detail the prior "
                                     "would squeeze out",
                                low=0.0, high=10.0)
    hud_weight: float = param(1.0, "reconstruction weight of the indicator strip (the bottom 8 of 64 rows: the "
                                   "true-speed bar among them)", low=0.0, high=1000.0)
    edge_weight: float = param(0.0, "extra reconstruction weight of pixels that differ from a neighbour (road "
                                    "edges, the grass squares' borders, the strip's bars): weight 1 + this",
                               low=0.0, high=1000.0)
    road_gain: float = param(1.0, "the stretch of the road's shading the VAE sees: new tiles are drawn in three "
                                  "grays 2-5/255 apart, touched ones flat, so this shows the road already driven "
                                  "(1: the raw frames)", low=1.0, high=50.0)


@dataclass
class MdrnnConfig:
    """MDRNN."""

    hidden: int = param(256, "LSTM units (thesis: 256, 512 or 1024)", low=4, high=4096)
    gaussians: int = param(5, "mixture components K", low=1, high=64)
    log_sigma_min: float = param(-6.0, "lower clamp of the mixture's log sigma (guards collapsing components)")
    log_sigma_max: float = param(2.0, "upper clamp of the mixture's log sigma")
    gmm_weight: float = param(1.0, "loss weight of the GMM negative log-likelihood (per latent dim)", low=0.0)
    reward_weight: float = param(1.0, "loss weight of the reward head's loss", low=0.0)
    reward_head: str = param("expected", "what the reward head learns: the step's reward by MSE ('expected'), or "
                                         "the chance the step reaches a new tile by BCE ('tile_event'; reward = "
                                         "chance x tile reward + time penalty, both from the training data)",
                             choices=("expected", "tile_event"))
    reward_clip: float = param(0.0, "clip the 'expected' head's reward targets above at this (the thesis code: 3; "
                                    "0: off)", low=0.0)
    terminal_weight: float = param(1.0, "loss weight of the terminal BCE", low=0.0)
    temperature: float = param(1.0, "sampling temperature of imagined rollouts (0: most likely mean)", low=0.0)
    overshoot: int = param(0, "train also open-loop over this many steps (a multi-step loss): from every "
                              "overshoot_every-th step of each window the model is fed its own likeliest mean, "
                              "as planning does, and scored against the real latents (0: one step only)", low=0)
    overshoot_every: int = param(25, "steps between two open-loop starts in a training window", low=1)
    overshoot_weight: float = param(1.0, "loss weight of the open-loop steps' loss (same parts and weights)",
                                    low=0.0)


@dataclass
class ValueConfig:
    """The MDRNN's value head V(z, h), fitted to TD(lambda) returns of real episodes."""

    hidden: int = param(256, "units of the value head's hidden layer", low=1, high=4096)
    gamma: float = param(0.99, "discount of the returns the value estimates (use the same planner.gamma)",
                         low=0.0, high=0.9999)
    lam: float = param(0.95, "TD(lambda) mixing: 0 bootstraps after one step, 1 uses the whole recorded return",
                       low=0.0, high=1.0)


@dataclass
class EnsembleConfig:
    """The MDRNN's ensemble: M heads on the LSTM state, each predicting the step's reward and the
    next latent, fitted on the frozen model's states along real episodes, each member on its own
    bootstrap draw of them; where they disagree the model does not know (``planner.pessimism``)."""

    members: int = param(5, "heads in the ensemble", low=2, high=64)
    latent_weight: float = param(1.0, "weight of the next latent's squared error (mean over its dimensions) beside "
                                      "the reward's", low=0.0, high=1000.0)
    bootstrap: bool = param(True, "each member learns from its own draw of the training episodes (Poisson(1) "
                                  "weights); else every member from every episode, only their first weights differ")


@dataclass
class PriorConfig:
    """The MDRNN's policy head pi(z, h), distilled from the actions a planning agent chose along its
    own episodes (collection policy 'agent', best with collect.agent_noise = 0 so that they are the
    planner's): the policy prior that seeds a planner's population (``planner.prior_plans``)."""

    hidden: int = param(256, "units of the policy head's hidden layer", low=1, high=4096)


@dataclass
class TrainConfig:
    """One trainer (``train_vae`` or ``train_mdrnn``)."""

    epochs: int = param(10, "maximum number of epochs", low=1)
    batch_size: int = param(32, "images (VAE) or sequences (MDRNN) per batch", low=1)
    lr: float = param(1e-3, "Adam learning rate", low=1e-8, high=1.0)
    lr_patience: int = param(2, "epochs without a better test loss before the learning rate is halved", low=0)
    early_stop: int = param(5, "epochs without a better test loss before training stops", low=1)
    grad_clip: float = param(1.0, "clip the gradient norm to this (0: no clipping)", low=0.0)
    test_fraction: float = param(0.1, "share of episodes held out for testing (split by episode)",
                                 low=0.0, high=0.9)
    seed: int = param(0, "seed of the split, the batches and the latent samples", low=0)
    max_bad_steps: int = param(20, "consecutive NaN/inf losses tolerated (each step is skipped) before the "
                                    "run stops", low=1)
    seq_len: int = param(64, "MDRNN only: training sequence length (thesis: 64 or 500)", low=1)
    batches_per_epoch: int = param(0, "cap on batches per epoch (0: one pass over the training data)", low=0)
    error_weight: float = param(0.0, "MDRNN (fine-tuning from a model: iterate's rounds, init) and ensemble only: "
                                     "alpha in [0, 1]; each training episode counts (1 - alpha) + alpha e / mean(e) "
                                     "times (the MDRNN: its windows an epoch; the ensemble: its steps' weight), e "
                                     "the starting (the ensemble: the frozen) model's mean absolute open-loop reward "
                                     "error on it over error_horizon steps (learn most where the model was wrong); "
                                     "0: off", low=0.0, high=1.0)
    error_horizon: int = param(30, "MDRNN and ensemble only: the open-loop steps of error_weight's error (the "
                                   "planner's 15 genes of 2 frames)", low=1, high=1000)
    policy_weights: dict = param({}, "MDRNN, value and ensemble only: an epoch draws from each training episode "
                                     "this many times its windows (value: its steps; ensemble: its steps' weight), "
                                     "by the policy that drove it "
                                     "(meta.policy; e.g. {brownian = 0.25}; a policy not named: 1)",
                                 keys=POLICY_NAMES, proportions=False, high=100.0)
    device: str = param("auto", "where the model trains: cpu, cuda, or auto (cuda when torch sees a GPU)",
                        choices=("auto", "cpu", "cuda"))


def head_training() -> TrainConfig:
    """The defaults of every head fitted on a frozen world model's states (value, prior, ensemble):
    their batches are single steps, so larger and more of them than the MDRNN's windows."""
    return TrainConfig(epochs=30, batch_size=256, lr=1e-3, early_stop=6)


PLANNERS = ("rhea", "rmhc", "random_shooting", "cem", "mcts", "random", "nothing")


@dataclass
class PlannerConfig:
    """Planning in the learned model; the defaults are the thesis's best RHEA."""

    name: str = param("rhea", "planner", choices=PLANNERS)
    horizon: int = param(10, "plan length in (macro) actions", low=1, high=500)
    generations: int = param(15, "RHEA/RMHC generations (CEM: iterations) per decision", low=1, high=10_000)
    population: int = param(8, "individuals per generation (RMHC: always 1; random shooting: plans = "
                                "population x generations)", low=1, high=100_000)
    elitism: int = param(1, "best individuals carried unchanged into the next generation", low=0)
    fitness: str = param("total", "sum of predicted rewards, or discounted with gamma", choices=("total", "discounted"))
    gamma: float = param(0.95, "discount for fitness='discounted', and of the value past the horizon", low=0.0,
                         high=1.0)
    value_weight: float = param(0.0, "weight w of the learned value past the horizon: fitness + w gamma^T V(s_T), "
                                     "steps masked by the terminal head (MCTS: the value of its leaves; 0: no "
                                     "value; needs an MDRNN with a value head)", low=0.0, high=1000.0)
    pessimism: float = param(0.0, "weight lambda of the ensemble's disagreement on the reward: each imagined step "
                                  "counts r - lambda std_k(r_k), so a plan through what the model has not seen pays "
                                  "for it (needs an MDRNN with an ensemble)", low=0.0, high=1000.0)
    latent_pessimism: float = param(0.0, "weight of the ensemble's disagreement on the next latent (the RMS over "
                                         "its dimensions of the members' spread), counted against each imagined "
                                         "step's reward like planner.pessimism", low=0.0, high=1000.0)
    reward_source: str = param("model", "what an imagined step pays: the MDRNN's own reward head ('model'), or the "
                                        "mean of its ensemble's members ('members', fitted on the frozen model's "
                                        "states along real driving; needs an MDRNN with an ensemble)",
                               choices=("model", "members"))
    mutation: str = param("uniform_subset", "which genes a mutation resamples",
                          choices=("uniform_1", "uniform_all", "uniform_subset"))
    genetic_operator: str = param("both", "how children are made", choices=("crossover", "mutation", "both"))
    selection: str = param("tournament", "how parents are picked",
                           choices=("uniform", "tournament", "rank", "roulette"))
    crossover: str = param("one_point", "crossover of two parents", choices=("uniform", "one_point", "two_point"))
    shift_buffer: bool = param(False, "keep the evolved population for the next step: drop each plan's first "
                                      "action, append a random one")
    gene_correlation: float = param(0.0, "correlation rho of consecutive fresh genes of rhea, rmhc and "
                                         "random_shooting (new plans, the shift buffer's appended gene, mutations): "
                                         "each gene still uniform in [-1, 1], consecutive ones alike; 0: "
                                         "independent (thesis)",
                                    low=0.0, high=0.99)
    exclusive_gas_brake: bool = param(True, "one gene in [-1, 1] gives gas (>0) or brake (<0), never both")
    gas_cap: float = param(0.3, "largest gas a plan may use (thesis benchmarks: 0.3)", low=0.0, high=1.0)
    brake_cap: float = param(1.0, "largest brake a plan may use (thesis: 1, no cap)", low=0.0, high=1.0)
    action_repeat: int = param(1, "model steps each planned action is held for (macro actions)", low=1)
    hold_actions: bool = param(False, "the agent plays each planned action for action_repeat real frames too, "
                                      "planning once per action (so the shift buffer keeps the plans' clock); "
                                      "false: it plans every frame and plays one frame of each first action")
    mc_rollouts: int = param(0, "random rollouts past the horizon added to each plan's fitness (0: none)", low=0,
                             high=1_000)
    mc_length: int = param(5, "length of each Monte Carlo rollout past the horizon", low=1, high=1_000)
    temperature: float = param(0.0, "sampling temperature of z in the plans (0: most likely mean, deterministic)",
                               low=0.0)
    imagined_latent: str = param("likeliest", "the next z a plan imagines at temperature 0: the likeliest "
                                              "mixture component's mean ('likeliest'), or the mixture's mean "
                                              "('mean': the least-squares guess, every component weighed by its "
                                              "probability)", choices=("likeliest", "mean"))
    precision: str = param("auto", "precision of the LSTM matmul in planning steps (the bulk of the cost); auto: "
                                   "int8 where the CPU has VNNI, else bfloat16 where it has AVX-512 BF16, else float32",
                           choices=("auto", "float32", "bfloat16", "int8"))
    prior_plans: int = param(0, "rhea/rmhc: plans of each decision's first population replaced (the least fit "
                                    "first) by the policy prior's plan, driven in the model from the state, and "
                                    "noisy copies of it; needs an MDRNN with a policy head (worldplan train-prior)",
                             low=0, high=100_000)
    prior_noise: float = param(0.2, "std of the Gaussian noise on the genes of the prior's copies after the first",
                               low=0.0)
    reuse_prefixes: bool = param(True, "start each plan where it first differs from a plan already imagined for this "
                                       "decision (same fitness at float32 and temperature 0, fewer model steps)")
    cem_elites: int = param(4, "CEM: plans the next sampling distribution is fitted to", low=1)
    mcts_actions: int = param(3, "MCTS: steering values of the discrete action set (times 2 pedal values)",
                              low=2, high=9)
    mcts_iterations: int = param(60, "MCTS: simulations per decision", low=1, high=1_000_000)
    mcts_exploration: float = param(1.4, "MCTS: UCB exploration constant", low=0.0)
    seed: int = param(0, "seed of the planner's random generator", low=0)


@dataclass
class TuneConfig:
    """Tuning planner parameters on the planner scenario suite (thesis 5.2)."""

    tuner: str = param("ntbea", "ntbea (ours) or optuna (TPE)", choices=("ntbea", "optuna"))
    evals: int = param(100, "evaluations (each one run of the five planner test cases, or drive_tracks whole "
                            "drives)", low=1, high=100_000)
    fitness: str = param("cases", "what an evaluation scores: the five planner test cases (steps real steps "
                                  "each, summed reward), or whole drives (the mean score of drive_tracks random "
                                  "tracks, new tracks every evaluation)", choices=("cases", "drives"))
    space: str = param("thesis", "the search space: the thesis's (table 5.3), or the drive space around the "
                                 "shipped planner (gas and brake caps, horizon, population, generations, "
                                 "mutation, value weight and gamma)", choices=("thesis", "drive"))
    drive_tracks: int = param(4, "fitness = drives: random tracks of one evaluation", low=1, high=10_000)
    drive_seed: int = param(50_000, "fitness = drives: evaluation i drives tracks drive_seed + i * drive_tracks "
                                    "onwards (never the benchmark's or the selection tracks)", low=0)
    k: float = param(2.0, "NTBEA exploration factor", low=0.0)
    epsilon: float = param(0.5, "NTBEA: added to counts in the exploration term", low=1e-6)
    neighbours: int = param(50, "NTBEA neighbours considered per step", low=1)
    mutation_p: float = param(0.5, "NTBEA: chance that a neighbour changes each dimension", low=0.0, high=1.0)
    steps: int = param(100, "real steps per planner test case", low=1)
    seed: int = param(0, "seed of the tuner", low=0)


@dataclass
class IterateConfig:
    """The iterative trainer: plan with the current model, collect, retrain, repeat."""

    iterations: int = param(3, "rounds of collect-with-the-agent and retrain", low=1, high=1_000)
    initial_episodes: int = param(50, "episodes the first model is trained on (from nothing)", low=2)
    initial_policy: str = param("brownian", "who drives those episodes: a policy that reads nothing of the "
                                            "simulator (never the expert)", choices=UNPRIVILEGED_POLICIES)
    initial_start: str = param("random", "where those episodes start ('mixed': collect.start_mix)",
                               choices=START_MODES + ("mixed",))
    episodes_per_iteration: int = param(20, "episodes the agent collects after each round", low=1)
    collect_planner: dict = param({}, "planner keys the agent collects with, over the planner it is judged by (the "
                                      "settings that fail today, so that the model sees its own spins and grass): "
                                      "e.g. {gas_cap = 0.5, generations = 10}; empty: the same planner",
                                  keys=COLLECT_PLANNER_KEYS, proportions=False)
    fine_tune: bool = param(True, "start each round's models from the best round's weights (else from random "
                                  "weights, on all the data)")
    benchmark_trials: int = param(4, "random tracks of the small benchmark after each round", low=1)
    benchmark_seed: int = param(10_000, "track seed of the first of those tracks (the same tracks every round)",
                                low=0)
    keep_margin: float = param(0.0, "a round is kept when its mean over the check tracks, paired, beats the best "
                                    "round's by more than this")
    model_test_steps: int = param(150, "steps per scripted scenario in the model tests", low=1)
    workers: int = param(2, "processes for collection and the benchmark", low=1, high=4096)
    random_only: bool = param(False, "refuse every episode driven by a policy that reads the simulator (expert, "
                                     "noisy_expert) and every model that learned from one, in every mode (from "
                                     "nothing, or --model --data) and every trainer of every round")


@dataclass
class BenchmarkConfig:
    """``worldplan benchmark``: which real tracks an agent drives, and on how many workers."""

    trials: int = param(10, "tracks driven (trials)", low=1, high=100_000)
    tracks: str = param("random", "random tracks (seeds first_seed + i) or the simple track every time",
                        choices=("random", "simple"))
    first_seed: int = param(0, "track seed of the first random trial", low=0)
    workers: int = param(2, "trials driven at once (worker processes or Ray actors)", low=1, high=4096)


@dataclass
class PlayConfig:
    """``worldplan play``: one real track."""

    steps: int = param(1000, "stop after this many decisions at most (the game ends an episode at env.time_limit "
                             "frames anyway)", low=1)


@dataclass
class ProbeConfig:
    """``worldplan probe``: linear and MLP probes from the model's latent state to privileged labels."""

    test_fraction: float = param(0.25, "share of episodes held out to score the probes (split by episode)",
                                 low=0.05, high=0.9)
    seed: int = param(0, "seed of the split, the probes' initial weights and their batches", low=0)
    epochs: int = param(20, "passes over the training frames per MLP probe (the linear probe is solved exactly)",
                        low=1)
    hidden: int = param(128, "units of each of the MLP probe's two hidden layers", low=1, high=4096)
    lr: float = param(1e-3, "Adam learning rate", low=1e-6, high=1.0)
    weight_decay: float = param(1e-4, "L2 penalty: the MLP's Adam weight decay; the linear probe's ridge (per "
                                      "frame)", low=0.0)
    batch_size: int = param(512, "frames per batch", low=1)


@dataclass
class PPOConfig:
    """``worldplan train-ppo``: PPO from stable-baselines3 with rl-baselines3-zoo's CarRacing-v3
    hyperparameters, on the project's own game layer (zoom frames in reset, the fast renderer),
    seeing ``frame_stack`` grayscale frames of ``env.frame_size`` and acting every ``frame_skip``
    game frames (the action held between)."""

    frame_skip: int = param(2, "game frames each action is held for (the zoo's FrameSkip)", low=1, high=8)
    frame_stack: int = param(2, "grayscale frames the policy sees, the newest last (the zoo's frame_stack)",
                             low=1, high=8)
    envs: int = param(8, "games stepped in parallel (each in its own process)", low=1, high=64)
    n_steps: int = param(512, "steps of each game per rollout", low=8)
    batch_size: int = param(128, "samples per gradient step", low=8)
    epochs: int = param(10, "passes over each rollout", low=1, high=100)
    lr: float = param(1e-4, "learning rate at the start, decayed linearly to 0 at schedule_frames",
                      low=1e-8, high=1.0)
    schedule_frames: int = param(8_000_000, "real frames at which the learning rate reaches 0 (the zoo's 4e6 "
                                             "steps of 2 frames); checkpoints before it lie on the same schedule",
                                 low=1)
    gamma: float = param(0.99, "discount per decision", low=0.0, high=1.0)
    gae_lambda: float = param(0.95, "GAE lambda", low=0.0, high=1.0)
    clip_range: float = param(0.2, "PPO's clip of the probability ratio", low=0.0, high=1.0)
    ent_coef: float = param(0.0, "entropy bonus", low=0.0, high=1.0)
    vf_coef: float = param(0.5, "value loss weight", low=0.0, high=10.0)
    max_grad_norm: float = param(0.5, "gradient norm clip", low=0.0)
    sde_sample_freq: int = param(4, "decisions between draws of gSDE's exploration matrix", low=-1)
    log_std_init: float = param(-2.0, "initial log standard deviation of gSDE's noise", low=-10.0, high=2.0)
    hidden: int = param(256, "units of the policy's and the value's hidden layer after the CNN", low=1, high=4096)
    normalize_reward: bool = param(True, "scale rewards by a running estimate of the return's spread (VecNormalize)")
    seed: int = param(0, "seed of the weights, the sampled actions and the games' first tracks", low=0)
    first_track: int = param(20_000_000, "game i's first track is seed first_track + i + the decisions done so far "
                                          "(new ones on a resume); later ones come from its generator", low=0)


@dataclass
class ExecutorConfig:
    """Where the parallel work of collect, benchmark, test-planner and tune runs."""

    name: str = param("local", "local worker processes, or the actors of a Ray cluster", choices=("local", "ray"))
    address: str = param("", "ray: the cluster to join ('auto', or host:port of the head); empty: a cluster "
                             "already started in this process, else a new local one")
    retries: int = param(1, "times a failed task (raised, or its worker died) is run again before it is reported",
                         low=0, high=20)
    threads: int = param(1, "compute threads (torch) per worker", low=1, high=256)


@dataclass
class Config:
    """Everything a command may need; each command passes on only the parts it uses."""

    env: EnvConfig = field(default_factory=EnvConfig)
    brownian: BrownianConfig = field(default_factory=BrownianConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    collect: CollectConfig = field(default_factory=CollectConfig)
    vae: VaeConfig = field(default_factory=VaeConfig)
    mdrnn: MdrnnConfig = field(default_factory=MdrnnConfig)
    train_vae: TrainConfig = field(default_factory=TrainConfig)
    train_mdrnn: TrainConfig = field(default_factory=lambda: TrainConfig(batch_size=16, lr=1e-3))
    value: ValueConfig = field(default_factory=ValueConfig)
    train_value: TrainConfig = field(default_factory=head_training)
    ensemble: EnsembleConfig = field(default_factory=EnsembleConfig)
    train_ensemble: TrainConfig = field(default_factory=head_training)
    prior: PriorConfig = field(default_factory=PriorConfig)
    train_prior: TrainConfig = field(default_factory=head_training)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    tune: TuneConfig = field(default_factory=TuneConfig)
    iterate: IterateConfig = field(default_factory=IterateConfig)
    probe: ProbeConfig = field(default_factory=ProbeConfig)
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    benchmark: BenchmarkConfig = field(default_factory=BenchmarkConfig)
    play: PlayConfig = field(default_factory=PlayConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        return dataclasses.asdict(self)

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_dict())
