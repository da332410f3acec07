"""Planning speed on this CPU: ms per decision of every planning path at every precision it offers, side by side.

    python benchmarks/speed/planning_speed.py                      # the table, one thread, the shipped model
    python benchmarks/speed/planning_speed.py --decisions 100 --out benchmarks/results/speed/planning-speed-DATE.json
    python benchmarks/speed/planning_speed.py --quick              # the shipped planner only, 5 decisions: seconds

The shipped MDRNN (N_z 64, 512 LSTM units, 5 Gaussians, with the value head its rhea.toml plans
with; ``--model`` another model's) planning from one state. For each planner setting (``--settings``),
every path is timed in the same run, interleaved in blocks of 5 decisions, as the median over
decisions:

- ``naive float32``: the MDRNN module's own step (two matmuls, the full head), plan by plan;
- ``stepwise P``: the fused step of ``SimulatedEnv`` at precision P, every plan from its first
  step (the planner before prefix reuse);
- ``imagine P``: ``SimulatedEnv.imagine`` at P with prefix reuse and the shared first step, what
  ``play`` and ``benchmark`` run (at the precision ``auto`` picks).

P runs over float32, bfloat16 and int8 (``--precision`` names fewer), each where this CPU does it
fast and faithfully (``worldplan.planning.precision.supported``); a precision it lacks gets a row
that says skipped and why. A setting that weighs a value needs a model with a value head, else it
is skipped too. "x naive" is each path's median against the naive float32 one, "x float32" against
the same path at float32, both from this one run. "computed steps/s" counts the model steps
actually run; "plan steps/s" counts the steps of every plan scored, reused or not: the rate a
planner without reuse would need to match. The CPU model and its flags head the table; ``--out``
writes the rows as JSON and the table beside it (``.md``).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import sys
import time
import tomllib
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from worldplan import pretrained
from worldplan.config import PlannerConfig
from worldplan.files import shown_path
from worldplan.models.mdrnn import MDRNN
from worldplan.models.world_model import model_files
from worldplan.planning.factory import make_planner
from worldplan.planning.precision import CHOICES, NEEDS, PRECISIONS, cpu_summary, describe_choice, resolve, supported
from worldplan.planning.simulated_env import LatentState, MDRNNHeads, SimulatedEnv

BLOCK = 5  # decisions per path in a row before the next path takes its turn
WARM_UP = 3  # decisions per planner before timing (TorchScript optimises its kernels on the first runs)
QUICK = {"settings": ["rhea"], "decisions": BLOCK}


class NaiveModel(MDRNNHeads):
    """The MDRNN's own one-step module as the planning model (the baseline being sped up)."""

    def __init__(self, mdrnn: MDRNN):
        self.mdrnn = mdrnn

    @torch.no_grad()
    def step(self, actions, state):
        pred, (h, c) = self.mdrnn.step(state.z, actions, (state.h, state.c))
        z = pred.mu[torch.arange(len(h)), pred.log_pi.argmax(-1)]
        return LatentState(z, h, c), pred.reward, pred.terminal_logit


@dataclass
class PlanningPath:
    """One planning path: the model planners run on, its precision, and whether it reuses prefixes."""

    name: str
    precision: str
    model: object
    reuse: bool


def shipped(name: str) -> PlannerConfig:
    """The planner parameters shipped in ``pretrained/<name>.toml``, value weight included."""
    return PlannerConfig(**tomllib.loads(pretrained.tuned_planner(name).read_text())["planner"])


def settings() -> dict[str, tuple[str, PlannerConfig]]:
    """key -> (label, config): the thesis setting, the shipped tuned planners as shipped, and the
    baselines at the thesis setting's compute (8 x 16 = 128 plans of 10 actions a decision)."""
    thesis, rhea = PlannerConfig(), shipped("rhea")
    value = f", value w {rhea.value_weight:g}" if rhea.value_weight else ""
    return {"thesis": ("thesis RHEA: pop 8, h10, 15 gen", thesis),
            "rhea": (f"shipped RHEA (pretrained/rhea.toml{value})", rhea),
            "rhea_p32g3": ("shipped RHEA, population 32, 3 generations", replace(rhea, population=32, generations=3)),
            "rhea_p48g2": ("shipped RHEA, population 48, 2 generations", replace(rhea, population=48, generations=2)),
            "rmhc": ("tuned RMHC (pretrained/rmhc.toml)", shipped("rmhc")),
            "rmhc127": ("RMHC, 127 generations, h10", replace(thesis, name="rmhc", generations=127)),
            "cem": ("CEM, 16 rounds of 8, h10", replace(thesis, name="cem", generations=16)),
            "shooting": ("random shooting, 128 plans, h10", replace(thesis, name="random_shooting"))}


def precisions(asked: list[str], flags: frozenset[str] | None = None) -> dict[str, str | None]:
    """Each precision asked for (``auto`` resolved), in the order float32, bfloat16, int8 -> None
    where it is timed on a CPU with ``flags`` (default: this one), else why it is skipped."""
    wanted = {resolve(p, flags) for p in asked}
    return {p: None if supported(p, flags) else f"skipped: needs {' or '.join(NEEDS[p])}, which this CPU lacks"
            for p in PRECISIONS if p in wanted}


def paths(mdrnn: MDRNN, timed: list[str]) -> list[PlanningPath]:
    """The naive float32 baseline, then the stepwise and the imagine path at each timed precision."""
    out = [PlanningPath("naive", "float32", NaiveModel(mdrnn), False)]
    for kind, reuse in (("stepwise", False), ("imagine", True)):
        out += [PlanningPath(kind, p, SimulatedEnv(mdrnn, 0.0, p), reuse) for p in timed]
    return out


def time_decisions(planner, state, decisions: int) -> list[float]:
    """ms of each of ``decisions`` decisions from ``state``."""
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


def warmed_planner(cfg: PlannerConfig, path: PlanningPath, state: LatentState):
    """A planner of ``cfg`` on ``path``, warmed up, its step counts starting from zero."""
    planner = make_planner(replace(cfg, precision=path.precision, reuse_prefixes=path.reuse), path.model,
                           np.random.default_rng(0))
    time_decisions(planner, state, WARM_UP)
    planner.evaluate.latent_steps = 0
    planner.evaluate = Counter(planner.evaluate)
    return planner


def time_setting(cfg: PlannerConfig, all_paths: list[PlanningPath], state: LatentState, decisions: int) -> list[dict]:
    """Every path planning with ``cfg``, interleaved in blocks: one timing row per path."""
    planners = [warmed_planner(cfg, path, state) for path in all_paths]
    times: list[list[float]] = [[] for _ in all_paths]
    for _ in range(decisions // BLOCK):
        for planner, ms in zip(planners, times, strict=True):
            ms += time_decisions(planner, state, BLOCK)
    rows = []
    for path, planner, ms in zip(all_paths, planners, times, strict=True):
        t, seconds = np.array(ms), sum(ms) / 1e3
        rows.append({"path": path.name, "precision": path.precision, "ms_p50": float(np.median(t)),
                     "ms_p95": float(np.percentile(t, 95)), "decisions": len(t),
                     "computed_steps_per_s": planner.evaluate.evaluate.latent_steps / seconds,
                     "plan_steps_per_s": planner.evaluate.steps / seconds})
    add_ratios(rows)
    return rows


def add_ratios(rows: list[dict]) -> None:
    """x naive (naive float32's median / the row's) and x float32 (the same path's at float32 / the row's)."""
    naive = next(r["ms_p50"] for r in rows if r["path"] == "naive")
    at_float32 = {r["path"]: r["ms_p50"] for r in rows if r["precision"] == "float32"}
    for r in rows:
        r["x_naive"] = naive / r["ms_p50"]
        r["x_float32"] = at_float32[r["path"]] / r["ms_p50"] if r["path"] in at_float32 else None


def skipped_rows(reasons: dict[str, str | None], why: str | None) -> list[dict]:
    """The rows of a setting's paths that are not timed: every path when ``why`` (the setting
    cannot run), else those of the precisions this CPU lacks."""
    if why:
        return [{"path": "all paths", "precision": "-", "skipped": why}]
    return [{"path": kind, "precision": p, "skipped": reason}
            for kind in ("stepwise", "imagine") for p, reason in reasons.items() if reason]


HEADER = ["| setting | path | precision | ms p50 | p95 | x naive | x float32 | computed steps/s | plan steps/s |",
          "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]


def markdown_row(r: dict) -> str:
    if "skipped" in r:
        return f"| {r['setting']} | {r['path']} | {r['precision']} | {r['skipped']} | | | | | |"
    x_float32 = "-" if r["x_float32"] is None else f"{r['x_float32']:.2f}x"
    return (f"| {r['setting']} | {r['path']} | {r['precision']} | {r['ms_p50']:.1f} | {r['ms_p95']:.1f} | "
            f"{r['x_naive']:.2f}x | {x_float32} | {r['computed_steps_per_s']:.0f} | {r['plan_steps_per_s']:.0f} |")


def value_missing(cfg: PlannerConfig, mdrnn: MDRNN) -> str | None:
    if cfg.value_weight > 0 and mdrnn.value_head is None:
        return f"skipped: planner.value_weight is {cfg.value_weight:g} but the model has no value head"
    return None


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    keys = list(settings())
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decisions", type=int, default=40,
                        help=f"decisions timed per setting and path (a multiple of {BLOCK}, rounded down)")
    parser.add_argument("--precision", nargs="+", default=list(PRECISIONS), choices=CHOICES,
                        help="precisions of the stepwise and imagine paths (default: all; auto: what play uses here)")
    parser.add_argument("--settings", nargs="+", default=keys, choices=keys, help="planner settings (default: all)")
    parser.add_argument("--model", type=Path, default=pretrained.FOLDER, metavar="DIR",
                        help="the model directory whose MDRNN plans (default: the shipped model)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (benchmark workers use 1)")
    parser.add_argument("--out", "--json", dest="out", type=Path, default=None,
                        help="also write the rows here as JSON, and the table beside it (.md)")
    parser.add_argument("--quick", action="store_true",
                        help=f"only the shipped RHEA, {QUICK['decisions']} decisions a path: a check in seconds")
    args = parser.parse_args(argv)
    if args.quick:
        args.settings, args.decisions = QUICK["settings"], QUICK["decisions"]
    if args.decisions < BLOCK:
        parser.error(f"--decisions must be at least {BLOCK}")
    return args


def start_state(mdrnn: MDRNN) -> LatentState:
    """The state every decision plans from: a latent drawn from the VAE's prior, a fresh LSTM state."""
    return LatentState(torch.randn(1, mdrnn.n_z), *mdrnn.initial_state(1))


def write(out: Path, record: dict, table: str) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=1) + "\n")
    out.with_suffix(".md").write_text(table + "\n")
    print(f"wrote {out} and {out.with_suffix('.md')}")


def described(reasons: dict[str, str | None]) -> dict[str, str]:
    """Each precision -> what it plans in here (int8: with 8- or 7-bit activations), or why it is skipped."""
    return {p: reason or describe_choice(p) for p, reason in reasons.items()}


def header(args: argparse.Namespace, mdrnn: MDRNN, reasons: dict[str, str | None], load: float) -> list[str]:
    """The lines above the table: the CPU and its flags, the machine's load, the model, the
    precisions, the timing."""
    shown = [text if reasons[p] is None else f"{p} {text}" for p, text in described(reasons).items()]
    return [f"cpu: {cpu_summary()}; {platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
            f"{args.threads} thread(s); load average {load:.1f} at the start",
            f"model: {shown_path(args.model)} {mdrnn.arch()}",
            f"precisions: {', '.join(shown)}; auto picks {describe_choice('auto')} here",
            f"{args.decisions // BLOCK * BLOCK} decisions a path, interleaved in blocks of {BLOCK}", "", *HEADER]


def record(args: argparse.Namespace, argv: list[str] | None, mdrnn: MDRNN, reasons: dict[str, str | None],
           loads: list[float], rows: list[dict]) -> dict:
    """What ``--out`` keeps: the machine, the model, the settings and every row."""
    chosen = settings()
    return {"date": datetime.date.today().isoformat(),
            "command": " ".join(["python benchmarks/speed/planning_speed.py",
                                 *(sys.argv[1:] if argv is None else argv)]),
            "cpu": cpu_summary(), "machine": platform.machine(), "cores": os.cpu_count(), "torch": torch.__version__,
            "threads": args.threads, "load_average": loads, "decisions": args.decisions // BLOCK * BLOCK,
            "model": shown_path(args.model), "arch": mdrnn.arch(), "auto": resolve("auto"),
            "precisions": described(reasons),
            "settings": {key: {"label": chosen[key][0], "planner": dataclasses.asdict(chosen[key][1])}
                         for key in args.settings},
            "rows": rows}


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    warnings.filterwarnings("ignore", message=".*quantiz.*")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    mdrnn = model_files(args.model).load().mdrnn
    reasons = precisions(args.precision)
    all_paths = paths(mdrnn, [p for p, reason in reasons.items() if reason is None])
    state, chosen, loads = start_state(mdrnn), settings(), [os.getloadavg()[0]]
    lines = header(args, mdrnn, reasons, loads[0])
    print("\n".join(lines), flush=True)
    rows = []
    for key in args.settings:
        label, cfg = chosen[key]
        why = value_missing(cfg, mdrnn)
        done = ([] if why else time_setting(cfg, all_paths, state, args.decisions)) + skipped_rows(reasons, why)
        for r in done:
            r.update(setting=label, key=key)
            lines.append(markdown_row(r))
            print(lines[-1], flush=True)
        rows += done
    loads.append(os.getloadavg()[0])
    lines += ["", f"load average {loads[1]:.1f} at the end"]
    print("\n".join(lines[-2:]))
    if args.out:
        write(args.out, record(args, argv, mdrnn, reasons, loads, rows), "\n".join(lines))


if __name__ == "__main__":
    main()
