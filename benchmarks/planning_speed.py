"""Planning speed on this CPU: ms per decision and model steps per second, every path side by side.

    python benchmarks/planning_speed.py                      # the table, one thread
    python benchmarks/planning_speed.py --decisions 100 --json speed.json

A model of the shipped size (N_z 64, 512 LSTM units, 5 Gaussians; random weights: speed does not
depend on them) planning from one state. For each planner setting, three paths are timed in the
same run, interleaved in blocks of 5 decisions, as the median over decisions:

- ``naive float32``: the MDRNN module's own step (two matmuls, the full head), plan by plan;
- ``stepwise int8``: the fused step of ``SimulatedEnv`` at int8, every plan from its first step
  (the default before prefix reuse);
- ``new``: ``SimulatedEnv.imagine`` at ``--precision`` (default ``auto``: what ``play`` and
  ``benchmark`` use on this CPU) with prefix reuse and the shared first step.

"computed steps/s" counts the model steps actually run; "plan steps/s" counts the steps of every
plan scored, reused or not: the rate a planner without reuse would need to match. The ratio column
is each path's median against the naive float32 one. The CPU model and its flags head the table.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
import tomllib
import warnings
from dataclasses import replace
from importlib import resources

import numpy as np
import torch

from worldplan.config import PlannerConfig
from worldplan.models.mdrnn import MDRNN
from worldplan.planning.factory import make_planner
from worldplan.planning.precision import CHOICES, cpu_summary, resolve
from worldplan.planning.simulated_env import LatentState, SimulatedEnv


class NaiveModel:
    """The MDRNN's own one-step module as the planning model (the baseline being sped up)."""

    def __init__(self, mdrnn: MDRNN):
        self.mdrnn = mdrnn

    @torch.no_grad()
    def step(self, actions, state):
        pred, (h, c) = self.mdrnn.step(state.z, actions, (state.h, state.c))
        z = pred.mu[torch.arange(len(h)), pred.log_pi.argmax(-1)]
        return LatentState(z, h, c), pred.reward, pred.terminal_logit


def shipped(name: str) -> PlannerConfig:
    text = resources.files("worldplan.pretrained").joinpath(f"{name}.toml").read_text()
    return PlannerConfig(**tomllib.loads(text)["planner"])


def settings() -> list[tuple[str, PlannerConfig]]:
    """The thesis setting, the shipped tuned planners, and the baselines at the thesis setting's
    compute (8 x 16 = 128 plans of 10 actions a decision)."""
    thesis = PlannerConfig()
    return [("thesis RHEA: pop 8, h10, 15 gen", thesis),
            ("tuned RHEA (pretrained/rhea.toml)", shipped("rhea")),
            ("tuned RMHC (pretrained/rmhc.toml)", shipped("rmhc")),
            ("RMHC, 127 generations, h10", replace(thesis, name="rmhc", generations=127)),
            ("CEM, 16 rounds of 8, h10", replace(thesis, name="cem", generations=16)),
            ("random shooting, 128 plans, h10", replace(thesis, name="random_shooting"))]


def time_decisions(planner, state, decisions: int) -> list[float]:
    out = []
    for _ in range(decisions):
        start = time.perf_counter()
        planner.act(state)
        out.append((time.perf_counter() - start) * 1e3)
    return out


class Counter:
    """Counts the plan steps a planner scores (reused or computed)."""

    def __init__(self, evaluate):
        self.evaluate, self.steps = evaluate, 0

    def __getattr__(self, name):  # clear(), genes, scored_plans(): the evaluator's own
        return getattr(self.evaluate, name)

    def __call__(self, genomes, state):
        self.steps += genomes.shape[0] * genomes.shape[1] * self.evaluate.cfg.action_repeat
        return self.evaluate(genomes, state)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decisions", type=int, default=40, help="decisions timed per setting and path")
    parser.add_argument("--precision", default="auto", choices=CHOICES, help="precision of the new path")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (benchmark workers use 1)")
    parser.add_argument("--json", default=None, help="also write the table here")
    args = parser.parse_args()
    if args.decisions < 5:
        parser.error("--decisions must be at least 5")
    warnings.filterwarnings("ignore", message=".*quantiz.*")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    mdrnn = MDRNN(64, 512, 5).eval()
    new_precision = resolve(args.precision)
    print(f"cpu: {cpu_summary()}; {platform.machine()}, torch {torch.__version__}, {args.threads} thread(s)")
    print(f"new path precision: {args.precision} -> {new_precision}")
    state = LatentState(torch.randn(1, 64), *mdrnn.initial_state(1))
    paths = {"naive float32": (NaiveModel(mdrnn), "float32", False),
             "stepwise int8": (SimulatedEnv(mdrnn, 0.0, "int8"), "int8", False),
             f"new {new_precision}": (SimulatedEnv(mdrnn, 0.0, new_precision), new_precision, True)}
    rows = []
    print(f"{'setting':<36}{'path':>16}{'ms p50':>9}{'p95':>8}{'x naive':>9}{'computed steps/s':>18}"
          f"{'plan steps/s':>14}")
    for label, cfg in settings():
        planners, times = {}, {}
        for name, (model, precision, reuse) in paths.items():
            planner = make_planner(replace(cfg, precision=precision, reuse_prefixes=reuse), model,
                                   np.random.default_rng(0))
            time_decisions(planner, state, 3)  # warm-up
            planner.evaluate.latent_steps = 0
            planner.evaluate = Counter(planner.evaluate)
            planners[name], times[name] = planner, []
        for _ in range(args.decisions // 5):
            for name, planner in planners.items():
                times[name] += time_decisions(planner, state, 5)
        naive = float(np.median(times["naive float32"]))
        for name, planner in planners.items():
            t = np.array(times[name])
            seconds = t.sum() / 1e3
            row = {"setting": label, "path": name, "ms_p50": float(np.median(t)), "ms_p95": float(np.percentile(t, 95)),
                   "ratio_to_naive": naive / float(np.median(t)),
                   "computed_steps_per_s": planner.evaluate.evaluate.latent_steps / seconds,
                   "plan_steps_per_s": planner.evaluate.steps / seconds}
            rows.append(row)
            print(f"{label:<36}{name:>16}{row['ms_p50']:>9.1f}{row['ms_p95']:>8.1f}{row['ratio_to_naive']:>8.1f}x"
                  f"{row['computed_steps_per_s']:>18.0f}{row['plan_steps_per_s']:>14.0f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"cpu": cpu_summary(), "torch": torch.__version__, "threads": args.threads,
                       "new_precision": new_precision, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
