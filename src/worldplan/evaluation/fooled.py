"""``worldplan fooled``: how far the planner's imagination is from what the real game pays for the same plans.

A planner that searches a learned model harder finds more of the model's mistakes. This measures
it. Real drives of an agent are sampled at every ``every``-th decision. At each sampled decision
the final population of plans (the chosen one first) is scored twice:

- **imagined**: the rewards the model predicts along the plan from the decision's state, summed
  over the plan's frames (each action played ``action_repeat`` frames, as the planner imagines it);
  the planner's fitness (which may add the learned value) is kept beside it;
- **real**: what the game pays for the same frames, played from the same real state: the track's
  seed is reset, the actions the agent played so far are replayed without drawing (the car's
  position is checked to be the recorded one, bit for bit), then the plan is played;
- **seen**, for the chosen plan: what the model's reward head predicts along it with the real
  frames of that replay seen (each encoded, the LSTM following them from the decision's state, as
  the agent would). Imagined minus seen is the error of the imagined states (the dream leaving
  reality), seen minus real the error of the reward read from real states: the optimism split in two.
- **the dream against the replay**, for the chosen plan: its imagined latents against the real
  ones of that replay, per frame: the share of the real motion the dream makes (``gain``, as
  ``worldplan steering`` measures it along recorded actions) and the latent error against z held
  (as ``worldplan horizon``): whether the dream follows the planner's own plans as it follows the
  driving it learned from.

Per setting (a name and ``--set``-style overrides of the planner, e.g. a gas cap or a larger search),
three numbers, their standard errors taken over tracks (a track's decisions are not independent):

- **optimism**: imagined minus real, for the chosen plan;
- **rank correlation** (Spearman, ties averaged) of imagined and real across the population;
- **selection gain**: the chosen plan's real return minus the population's mean real return.

Each finished track is one JSON line in ``DIR/fooled.jsonl`` (a killed run loses only the tracks in
flight; the same command goes on); ``summary.json``, ``fooled.md`` and ``fooled.png`` are written
from all of them. The agent never sees the simulator: the replays and the car's speed at each
decision are read for the measurement only.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure
from tqdm import tqdm

from worldplan.config import Config, ConfigError, PlannerConfig, with_overrides
from worldplan.env.car_racing import CarRacingEnv
from worldplan.env.privileged import PrivilegedView
from worldplan.evaluation.benchmark import check_same_models, git_revision
from worldplan.evaluation.workers import model_payload, setup_agent_worker, worker_agent, worker_env
from worldplan.executors import Task, check_local_workers, worker_pool
from worldplan.files import (
    JsonLinesWriter,
    hold_run_directory,
    read_json_lines,
    write_atomic,
    write_json_atomic,
)
from worldplan.models.world_model import ModelFiles
from worldplan.planning.agent import frames_per_decision
from worldplan.planning.precision import cpu_summary
from worldplan.training.figures import save_figure
from worldplan.training.states import seen_rewards

ROWS = "fooled.jsonl"
SUMMARY = "summary.json"


@dataclass(frozen=True)
class Setting:
    """A planner setting to measure: a name and ``section.key=value`` overrides of the config."""

    name: str
    overrides: tuple[str, ...] = ()

    @classmethod
    def parse(cls, text: str) -> Setting:
        """``'gas0.5:planner.gas_cap=0.5,planner.brake_cap=0.3'`` or a bare name (no overrides)."""
        name, _, rest = text.partition(":")
        name = name.strip()
        if not name or any(c in name for c in "/\\ "):
            raise ConfigError(f"--setting {text!r}: expected NAME or NAME:section.key=value[,...] (a name "
                              "without spaces or slashes)")
        overrides = tuple(part.strip() for part in rest.split(",") if part.strip())
        for item in overrides:
            if "=" not in item or not item.startswith("planner."):
                raise ConfigError(f"--setting {text!r}: {item!r} is not planner.key=value (a setting changes "
                                  "the planner only)")
        return cls(name, overrides)


def rank_correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman correlation of two (P,) arrays, tied values sharing their mean rank; NaN when
    either is constant (a population whose plans all paid the same has no order to agree with)."""
    ra, rb = (_average_ranks(np.asarray(x, dtype=float)) for x in (a, b))
    ra, rb = ra - ra.mean(), rb - rb.mean()
    denominator = np.sqrt((ra ** 2).sum() * (rb ** 2).sum())
    return float((ra * rb).sum() / denominator) if denominator > 0 else float("nan")


def _average_ranks(x: np.ndarray) -> np.ndarray:
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(len(x), dtype=float)
    for value in np.unique(x):
        tied = x == value
        ranks[tied] = ranks[tied].mean()
    return ranks


class ReplayMismatch(RuntimeError):
    """Replaying a track's actions did not bring the car back to where it was: no real return can
    be measured from that state."""


def real_returns(env: CarRacingEnv, seed: int, start: str | int, played: np.ndarray, position: np.ndarray,
                 plans: np.ndarray, repeat: int) -> tuple[np.ndarray, np.ndarray]:
    """What the game pays for each of ``plans`` (P, H, 3), each action played ``repeat`` frames,
    from the state after ``played`` (t, 3) actions on the track of ``seed`` -> (real return (P,),
    frames played (P,): fewer than H * repeat where the game ended). Raises ReplayMismatch when the
    replayed car is not at ``position`` (2,)."""
    view = PrivilegedView(env)
    returns, frames = np.zeros(len(plans)), np.zeros(len(plans), dtype=np.int64)
    for p, plan in enumerate(plans):
        env.reset(seed=seed, options={"start": start})
        for action in played:
            env.step_undrawn(action)
        if not np.array_equal(view.car().position, position):
            raise ReplayMismatch(f"track {seed}: after replaying {len(played)} actions the car is at "
                                 f"{view.car().position}, not at {position} where it was")
        for action in np.repeat(plan, repeat, axis=0):
            reward, terminated = env.step_undrawn(action)
            returns[p] += reward
            frames[p] += 1
            if terminated:
                break
    return returns, frames


@torch.no_grad()
def seen_replay(env: CarRacingEnv, world, seed: int, start: str | int, played: np.ndarray, plan: np.ndarray,
                repeat: int, root) -> tuple[float, torch.Tensor]:
    """The reward head's total along ``plan`` (H, 3), each action held ``repeat`` frames, with the
    real frames of its replay seen, and those frames' latents (F, N_z), F = H x repeat or fewer where
    the game ended: from the state after ``played`` (t, 3) on the track of ``seed`` (the car where
    :func:`real_returns` checked it), the plan played with drawing, each frame encoded by ``world``'s
    VAE, and its MDRNN (float32) followed along all but the last from ``root`` (the decision's
    :class:`LatentState`: the first frame's z and the LSTM state, B = 1)."""
    env.reset(seed=seed, options={"start": start})
    for action in played:
        env.step_undrawn(action)
    actions, frames = np.repeat(np.asarray(plan, dtype=np.float32), repeat, axis=0), []
    for action in actions:
        frame, _, terminated, _, _ = env.step(action)
        frames.append(frame)
        if terminated:
            break
    latents = world.vae.encode_frames(torch.from_numpy(np.stack(frames)))[0]  # (F, N_z)
    z = torch.cat([root.z.float(), latents[:-1]])
    reward = seen_rewards(world.mdrnn, z, torch.from_numpy(actions[:len(frames)]), (root.h.float(), root.c.float()))[0]
    return reward, latents


def dream_motion(dreamt: torch.Tensor, real: torch.Tensor, start: torch.Tensor) -> dict[str, list[float]]:
    """Per frame k of a plan, the imagined latents dreamt (F', N_z) against the replay's real ones real
    (F, N_z), both after each frame, from the decision's latent start (N_z,), over min(F', F) frames:
    ``dot`` (z^_k - z_0) . (z_k - z_0), ``real`` |z_k - z_0|^2 and ``error`` |z^_k - z_k|^2."""
    frames = min(len(dreamt), len(real))
    dreamt, real = dreamt[:frames] - start, real[:frames] - start
    return {"dot": _rounded((dreamt * real).sum(1).numpy(), 4), "real": _rounded(real.pow(2).sum(1).numpy(), 4),
            "error": _rounded((dreamt - real).pow(2).sum(1).numpy(), 4)}


@torch.no_grad()
def imagined_returns(model, state, plans: np.ndarray, repeat: int) -> tuple[np.ndarray, ...]:
    """The rewards ``model`` (a SimulatedEnv) predicts along each of ``plans`` (P, H, 3) from one
    ``state``, each action held ``repeat`` steps, summed -> (P,), and along each plan (P,) each: the
    ensemble's disagreement on the reward and on the latent (zeros without an ensemble), and the
    members' mean reward (the model's own without an ensemble); last, the first plan's imagined
    latents after each step (H x repeat, N_z)."""
    actions = torch.from_numpy(np.repeat(np.asarray(plans, dtype=np.float32), repeat, axis=1))
    imagined = model.imagine(actions, state)
    return tuple(x.sum(0).double().numpy() for x in (imagined.reward, imagined.disagreement,
                                                      imagined.latent_disagreement, imagined.member_reward)) \
        + (imagined.z[1:, 0].float(),)


def sampled_frames(steps: int, every: int, hold: int) -> list[int]:
    """The frames whose decisions are measured: every ``every``-th from frame ``every // 2`` on,
    below ``steps``, each moved back to the decision that planned it (one in ``hold`` frames)."""
    frames = [t - t % hold for t in range(every // 2, steps, every)]
    return sorted(set(frames))


def measure_track(cfg: PlannerConfig, setting: str, index: int, seed: int, steps: int, every: int) -> dict:
    """One track on a worker: drive it with a fresh agent (seeded by planner.seed + index) up to the
    last sampled frame, keep each sampled decision's population, then replay each of its plans."""
    from worldplan.evaluation.episode import run_episode

    env, agent = worker_env(), worker_agent(replace(cfg, seed=cfg.seed + index), member_latents=True)  # recorded
    view, hold = PrivilegedView(env), frames_per_decision(cfg)
    frames = sampled_frames(steps, every, hold)
    wanted, played, kept = set(frames), [], []

    def keep(t: int, frame, action) -> None:
        if t in wanted and agent.planner.last_plans is not None:
            car = view.car()
            plans = np.asarray(agent.planner.last_plans, dtype=np.float32)
            imagined, spread, latent_spread, members, dreamt = imagined_returns(agent.model, agent.planned_from,
                                                                                plans, cfg.action_repeat)
            kept.append({"frame": t, "played": np.array(played, dtype=np.float32).reshape(-1, 3),
                         "root": agent.planned_from,
                         "position": np.array(car.position), "speed": car.speed,
                         "grass": bool(car.wheels_on_grass.all()), "plans": plans,
                         "fitness": np.asarray(agent.planner.last_fitness, dtype=float), "imagined": imagined,
                         "disagreement": spread, "latent_disagreement": latent_spread, "members": members,
                         "dreamt": dreamt})
        played.append(np.asarray(action, dtype=np.float32))

    episode = run_episode(env, agent, seed, max_steps=frames[-1] + 1, on_step=keep)
    decisions = []
    for d in kept:
        real, lengths = real_returns(env, seed, "default", d["played"], d["position"], d["plans"], cfg.action_repeat)
        seen, latents = seen_replay(env, agent.world, seed, "default", d["played"], d["plans"][0], cfg.action_repeat,
                                    d["root"])
        decisions.append({"frame": d["frame"], "speed": round(d["speed"], 3), "grass": d["grass"],
                          "imagined": _rounded(d["imagined"]), "fitness": _rounded(d["fitness"]),
                          "real": _rounded(real), "real_frames": lengths.tolist(), "seen": round(seen, 3),
                          "dream_motion": dream_motion(d["dreamt"], latents, d["root"].z[0].float())}
                         | ({"disagreement": _rounded(d["disagreement"]), "members_imagined": _rounded(d["members"]),
                             "latent_disagreement": [round(float(v), 5) for v in d["latent_disagreement"]]}
                            if agent.model.members else {}))
    return {"setting": setting, "trial": index, "seed": seed, "frames_driven": episode.steps,
            "plan_frames": cfg.horizon * cfg.action_repeat, "precision": agent.model.precision,
            "cpu": cpu_summary(), "decisions": decisions}


def read_rows(path: Path) -> list[dict]:
    """The finished tracks of a ``fooled.jsonl``, one per (setting, seed), in file order; torn or
    foreign lines are skipped."""
    seen, out = set(), []
    for row in read_json_lines(path):
        key = (row.get("setting"), row.get("seed"))
        if isinstance(row.get("decisions"), list) and "planner" in row and key not in seen:
            seen.add(key)
            out.append(row)
    return out


def _rounded(x: np.ndarray, digits: int = 3) -> list[float]:
    return [round(float(v), digits) for v in x]


def summarise(rows: list[dict]) -> dict:
    """Per setting: decisions, tracks, and the optimism, rank correlation and selection gain (each
    the mean over decisions with the standard error over tracks of their per-track means), the
    median optimism, the population's mean optimism, the fitness's rank correlation with the
    real returns, and the chosen plan's optimism split: imagined minus seen (``imagination_error``)
    and seen minus real (``reading_error``; None for records without ``seen``)."""
    out = {}
    for setting in dict.fromkeys(r["setting"] for r in rows):
        mine = [r for r in rows if r["setting"] == setting and r["decisions"]]
        per_track = {key: [] for key in ("optimism", "spearman", "gain", "population_optimism", "fitness_spearman",
                                         "imagination_error", "reading_error")}
        every = {key: [] for key in per_track}
        for row in mine:
            found = {key: [] for key in per_track}
            for d in row["decisions"]:
                imagined, real, fitness = (np.array(d[k]) for k in ("imagined", "real", "fitness"))
                found["optimism"].append(imagined[0] - real[0])
                found["population_optimism"].append(float(np.mean(imagined - real)))
                found["gain"].append(real[0] - real.mean())
                found["spearman"].append(rank_correlation(imagined, real) if len(real) > 1 else np.nan)
                found["fitness_spearman"].append(rank_correlation(fitness, real) if len(real) > 1 else np.nan)
                seen = d.get("seen", np.nan)  # records before the split have none
                found["imagination_error"].append(imagined[0] - seen)
                found["reading_error"].append(seen - real[0])
            for key, values in found.items():
                values = np.array(values, dtype=float)
                every[key].extend(values.tolist())
                if np.isfinite(values).any():
                    per_track[key].append(float(np.nanmean(values)))
        result = {"tracks": len(mine), "decisions": sum(len(r["decisions"]) for r in mine),
                  "plans_per_decision": float(np.mean([len(d["real"]) for r in mine for d in r["decisions"]]))
                  if mine else 0.0,
                  "precision": sorted({r["precision"] for r in mine})}
        for key in per_track:
            values = np.array(every[key], dtype=float)
            values = values[np.isfinite(values)]
            tracks = np.array(per_track[key])
            result[key] = {"mean": round(float(values.mean()), 3) if len(values) else None,
                           "se": round(float(tracks.std(ddof=1) / np.sqrt(len(tracks))), 3) if len(tracks) > 1
                           else None,
                           "median": round(float(np.median(values)), 3) if len(values) else None,
                           "n": len(values)}
        result["plan_spread"] = plan_spread(mine)
        result["optimism_by_speed"] = optimism_by_speed(mine)
        motion = dream_against_replay(mine)
        if motion:
            result["dream_motion"] = motion
        result |= ensemble_agreement(mine)
        out[setting] = result
    return out


def plan_spread(rows: list[dict]) -> dict:
    """How far apart a decision's plans are, as imagined, as the fitness rates them and as the game
    pays them: the standard deviation across the population, averaged over the decisions (those of
    more than one plan). A model right on average but blind to what tells plans apart has the
    imagined spread well under the real one."""
    decisions = [d for row in rows for d in row["decisions"] if len(d["real"]) > 1]
    return {key: round(float(np.mean([np.std(d[key]) for d in decisions])), 3) if decisions else None
            for key in ("imagined", "fitness", "real")}


def dream_against_replay(rows: list[dict]) -> dict:
    """The chosen plans' dream against their replays, per frame k (lists over k; {} for records without
    it): ``gain`` sum dot / sum real (the share of the real latent motion the dream makes, as
    ``worldplan steering`` on recorded actions), ``error_x_held`` sum error / sum real (the latent
    error against holding z, as ``worldplan horizon``), and ``decisions`` that reach frame k."""
    motions = [d["dream_motion"] for row in rows for d in row["decisions"] if "dream_motion" in d]
    if not motions:
        return {}
    frames = max(len(m["real"]) for m in motions)
    sums = {key: np.zeros(frames) for key in ("dot", "real", "error")}
    counts = np.zeros(frames, dtype=int)
    for m in motions:
        for key in sums:
            sums[key][: len(m[key])] += m[key]
        counts[: len(m["real"])] += 1
    def ratio(top: np.ndarray) -> list[float | None]:  # None where the real latents never moved
        return [round(float(t / r), 3) if r > 0 else None for t, r in zip(top, sums["real"], strict=True)]

    return {"gain": ratio(sums["dot"]), "error_x_held": ratio(sums["error"]), "decisions": counts.tolist()}


SPEED_BINS = ((0.0, 30.0), (30.0, 50.0), (50.0, float("inf")))  # the car's speed at the decision (measuring only)


def optimism_by_speed(rows: list[dict]) -> dict:
    """The chosen plan's mean optimism and the decisions it is over, by the car's speed at the
    decision (read from the simulator for the record) and on the grass."""
    out = {}
    decisions = [d for row in rows for d in row["decisions"] if "speed" in d]
    for low, high in SPEED_BINS:
        mine = [d["imagined"][0] - d["real"][0] for d in decisions if low <= d["speed"] < high and not d["grass"]]
        out[f"road, speed {low:.0f}-{high:.0f}" if np.isfinite(high) else f"road, speed {low:.0f}+"] = \
            {"decisions": len(mine), "optimism": round(float(np.mean(mine)), 3) if mine else None}
    grass = [d["imagined"][0] - d["real"][0] for d in decisions if d["grass"]]
    out["grass"] = {"decisions": len(grass), "optimism": round(float(np.mean(grass)), 3) if grass else None}
    return out


def ensemble_agreement(rows: list[dict]) -> dict:
    """Where the model's ensemble disagrees, is imagination wrong? Over every plan of every decision
    (with an ensemble): the rank correlation of its summed disagreement (on the reward, and on the
    latent) with the plan's error (imagined minus real) and with the size of that error; {} without
    an ensemble."""
    plans = [(spread, latent, imagined - real) for row in rows for d in row["decisions"] if "disagreement" in d
             for spread, latent, imagined, real in zip(d["disagreement"], d["latent_disagreement"], d["imagined"],
                                                       d["real"], strict=True)]
    if len(plans) < 3:
        return {}
    spread, latent, error = (np.array(x, dtype=float) for x in zip(*plans, strict=True))

    def corr(a: np.ndarray, b: np.ndarray) -> float | None:
        value = rank_correlation(a, b)
        return round(value, 4) if np.isfinite(value) else None

    decisions = [d for row in rows for d in row["decisions"] if "members_imagined" in d]
    chosen = [d["members_imagined"][0] - d["real"][0] for d in decisions]
    ranks = [rank_correlation(np.array(d["members_imagined"]), np.array(d["real"])) for d in decisions]
    ranks = [r for r in ranks if np.isfinite(r)]
    return {"ensemble": {"plans": len(plans),
                         "members_optimism": round(float(np.mean(chosen)), 3) if chosen else None,
                         "members_rank_correlation": round(float(np.mean(ranks)), 4) if ranks else None,
                         "reward_disagreement_vs_optimism": corr(spread, error),
                         "reward_disagreement_vs_error_size": corr(spread, np.abs(error)),
                         "latent_disagreement_vs_optimism": corr(latent, error),
                         "latent_disagreement_vs_error_size": corr(latent, np.abs(error))}}


def table(summary: dict) -> list[str]:
    def cell(stat: dict, digits: int = 1) -> str:
        if stat["mean"] is None:
            return "-"
        se = f" +- {stat['se']:.{digits}f}" if stat["se"] is not None else ""
        return f"{stat['mean']:.{digits}f}{se}"

    lines = ["| setting | tracks | decisions | optimism (chosen) | median | of it: imagined - seen | seen - real | "
             "optimism (population) | rank correlation | fitness rank correlation | selection gain |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    unsplit = {"mean": None}  # summaries written before the split
    for name, s in summary.items():
        lines.append(f"| {name} | {s['tracks']} | {s['decisions']} | {cell(s['optimism'])} | "
                     f"{s['optimism']['median']:.1f} | {cell(s.get('imagination_error', unsplit))} | "
                     f"{cell(s.get('reading_error', unsplit))} | {cell(s['population_optimism'])} | "
                     f"{cell(s['spearman'], 3)} | {cell(s['fitness_spearman'], 3)} | {cell(s['gain'])} |")
    lines += ["", "optimism of the chosen plan by the car's state at the decision: " + "; ".join(
        f"{name}: " + ", ".join(f"{where} {v['optimism']:+.1f} ({v['decisions']})" for where, v in
                                s["optimism_by_speed"].items() if v["optimism"] is not None)
        for name, s in summary.items())]
    lines += ["", "how far apart a decision's plans are (standard deviation across the population): " + "; ".join(
        f"{name}: imagined {s['plan_spread']['imagined']:.2f}, fitness {s['plan_spread']['fitness']:.2f}, "
        f"real {s['plan_spread']['real']:.2f}" for name, s in summary.items()
        if s.get("plan_spread", {}).get("real") is not None)]
    motions = {name: s["dream_motion"] for name, s in summary.items() if "dream_motion" in s}
    if motions:
        lines += ["", "the chosen plan's dream against its replay, at frames 5 / 10 / 15 / 30: " + "; ".join(
            f"{name}: gain " + " / ".join(_shown(m["gain"], k) for k in (5, 10, 15, 30) if k <= len(m["gain"]))
            + ", latent error x z held " + " / ".join(_shown(m["error_x_held"], k) for k in (5, 10, 15, 30)
                                                       if k <= len(m["gain"]))
            for name, m in motions.items())]
    ensembles = {name: s["ensemble"] for name, s in summary.items() if "ensemble" in s}
    if ensembles:
        lines += ["", "| setting | plans | members' optimism (chosen) | members' rank correlation | reward "
                      "disagreement ~ optimism | ~ error size | latent disagreement ~ optimism | ~ error size |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]

        def shown(value: float | None) -> str:
            return "-" if value is None else f"{value:+.3f}"

        keys = ("members_optimism", "members_rank_correlation", "reward_disagreement_vs_optimism",
                "reward_disagreement_vs_error_size", "latent_disagreement_vs_optimism",
                "latent_disagreement_vs_error_size")
        lines += [f"| {name} | {e['plans']} | " + " | ".join(shown(e[k]) for k in keys) + " |"
                  for name, e in ensembles.items()]
    return lines


def _shown(values: list[float | None], k: int) -> str:
    return "-" if values[k - 1] is None else f"{values[k - 1]:.2f}"


def plot(rows: list[dict], summary: dict, path: Path) -> Path:
    """Imagined against real return of each chosen plan, and each setting's three numbers."""
    fig = Figure(figsize=(12, 3.8))
    scatter, bars, ranks = (fig.add_subplot(1, 3, i) for i in (1, 2, 3))
    names = list(summary)
    colours = [f"C{i}" for i in range(len(names))]
    for name, colour in zip(names, colours, strict=True):
        pairs = np.array([(d["imagined"][0], d["real"][0]) for r in rows if r["setting"] == name
                          for d in r["decisions"]]).reshape(-1, 2)
        scatter.scatter(pairs[:, 1], pairs[:, 0], s=6, alpha=0.5, color=colour, label=name)
    (x0, x1), (y0, y1) = scatter.get_xlim(), scatter.get_ylim()
    scatter.plot([min(x0, y0), max(x1, y1)], [min(x0, y0), max(x1, y1)], color="black", linewidth=0.8,
                 label="imagined = real")
    scatter.set_xlabel("real return of the chosen plan")
    scatter.set_ylabel("imagined return")
    scatter.legend(fontsize=7)
    width = 0.8 / max(1, len(names))
    for i, (name, colour) in enumerate(zip(names, colours, strict=True)):
        stats = [summary[name][k] for k in ("optimism", "gain")]
        bars.bar(np.arange(2) + i * width, [s["mean"] or 0 for s in stats], width,
                 yerr=[s["se"] or 0 for s in stats], color=colour, label=name, capsize=3)
        values = [rank_correlation(d["imagined"], d["real"]) for r in rows if r["setting"] == name
                  for d in r["decisions"] if len(d["real"]) > 1]
        values = [v for v in values if np.isfinite(v)]
        if values:
            ranks.hist(values, bins=20, range=(-1, 1), histtype="step", color=colour, label=name)
    bars.set_xticks(np.arange(2) + width * (len(names) - 1) / 2, ["optimism (chosen)", "selection gain"])
    bars.axhline(0, color="black", linewidth=0.8)
    bars.set_ylabel("return over a plan (+- se over tracks)")
    ranks.set_xlabel("rank correlation of imagined and real, per decision")
    ranks.set_ylabel("decisions")
    ranks.legend(fontsize=7)
    plan_frames = rows[0]["plan_frames"] if rows else 0
    fig.suptitle(f"imagined against real over {plan_frames}-frame plans, sampled decisions of real drives",
                 fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    return path


def fooled(cfg: Config, model: ModelFiles, out: Path, settings: list[Setting], trials: int, first_seed: int,
           steps: int, every: int, workers: int, progress: bool = True) -> tuple[dict, list[str]]:
    """Measure the missing (setting, track) pairs; returns (summary, failure messages)."""
    out = Path(out)
    if len({s.name for s in settings}) != len(settings):
        raise ConfigError("two --setting share a name")
    if every < 1 or steps <= every // 2:
        raise ConfigError(f"need --every >= 1 and --steps > --every / 2 (got --every {every}, --steps {steps})")
    planners = {s.name: with_overrides(cfg, s.overrides).planner for s in settings}
    check_local_workers(cfg.executor, min(workers, trials * len(settings)), "--workers")
    payload = model_payload(model, *planners.values())  # a setting that weighs a value needs a model with one
    hashes = payload.hashes()
    out.mkdir(parents=True, exist_ok=True)
    hold_run_directory(out)
    rows = read_rows(out / ROWS)
    check_same_models(rows, hashes, out)
    for row in rows:
        known = planners.get(row["setting"])
        if known is not None and row["planner"] != _planner_dict(known):
            raise ConfigError(f"{out} holds setting {row['setting']!r} measured with another planner; use another "
                              "--out, or the same --setting to go on")
    done = {(r["setting"], r["seed"]) for r in rows}
    todo = [(s.name, i, first_seed + i) for s in settings for i in range(trials)
            if (s.name, first_seed + i) not in done]
    extra = {**model.shown(), "git": git_revision(),
             "env": dict(cfg.env.__dict__)} | hashes
    failures: list[str] = []
    if todo:
        jobs = [Task((planners[name], name, i, seed, steps, every), f"{name} on track {seed}")
                for name, i, seed in todo]
        bar = tqdm(total=len(jobs), unit="track", disable=not progress, desc=f"fooled -> {out}")
        with JsonLinesWriter(out / ROWS) as log, \
                worker_pool(cfg.executor, min(workers, len(jobs)), setup_agent_worker, (cfg.env, payload),
                            log=bar.write, key="--workers") as pool:
            for outcome in pool.map(measure_track, jobs):
                bar.update(1)
                if outcome.ok:
                    name = outcome.result["setting"]
                    log.add(outcome.result | {"planner": _planner_dict(planners[name]),
                                              "overrides": list(next(s.overrides for s in settings
                                                                     if s.name == name))} | extra)
                else:
                    failures.append(outcome.error)
        bar.close()
    wanted = {s.name for s in settings}
    rows = [r for r in read_rows(out / ROWS) if r["setting"] in wanted]
    rows.sort(key=lambda r: ([s.name for s in settings].index(r["setting"]), r["trial"]))
    summary = summarise(rows)
    if rows:
        record = {"cpu": cpu_summary(), "torch": torch.__version__, "settings": {s.name: list(s.overrides)
                                                                                for s in settings},
                  "tracks": [first_seed, first_seed + trials - 1], "steps": steps, "every": every,
                  "summary": summary} | extra
        write_json_atomic(out / SUMMARY, record)
        write_atomic(out / "fooled.md", ("\n".join(describe_head(record) + [""] + table(summary)) + "\n").encode())
        plot(rows, summary, out / "fooled.png")
    return summary, failures


def _planner_dict(cfg: PlannerConfig) -> dict:
    return json.loads(json.dumps(cfg.__dict__))


def describe_head(record: dict) -> list[str]:
    first, last = record["tracks"]
    return [f"model: {record['vae']} + {record['mdrnn']}; tracks {first}-{last}, a decision every "
            f"{record['every']} frames of the first {record['steps']}; cpu: {record['cpu']}; git {record['git']}",
            "optimism: imagined minus real return of the chosen plan; selection gain: its real return minus the "
            "population's mean real return; +- is the standard error over tracks"]
