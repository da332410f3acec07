"""``worldplan test-model``: the 13 scripted scenarios of thesis 5.1, and a spin at speed, in the real
game and in the model.

Each scenario plays a fixed action sequence from a fixed start, once in the real game and once in
the model (encode the first real frame, then step the MDRNN with the same actions, most likely
next z, no real frames). A good model keeps the real rank order of the total rewards: fast >
medium > slow > still, road > grass, and perfect > failed for each kind of turn. The costs ask
where the planner goes when it goes wrong: standing, the grass and a spin at speed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure

from worldplan.config import Config
from worldplan.env import make_env
from worldplan.evaluation.scenarios import expert_actions, find_starts, play_actions, scripted
from worldplan.files import write_json_atomic
from worldplan.models.world_model import WorldModel
from worldplan.planning.simulated_env import SimulatedEnv
from worldplan.training.figures import image_rows, save_figure
from worldplan.training.states import seen_rewards

TURNS = ("left", "right", "u", "s")
# name -> (start kind, actions: a script name or "expert")
SCENARIOS = {"forward_slow": ("straight", "slow"), "forward_medium": ("straight", "medium"),
             "forward_fast": ("straight", "fast"), "grass": ("straight", "grass"), "still": ("straight", "still"),
             "spin": ("straight", "spin")}
SCENARIOS |= {f"perfect_{t}": (t, "expert") for t in TURNS} | {f"failed_{t}": (t, "failed") for t in TURNS}
RANK_ORDERS = [("forward_fast", "forward_medium"), ("forward_medium", "forward_slow"), ("forward_slow", "still"),
               ("forward_medium", "grass")] + [(f"perfect_{t}", f"failed_{t}") for t in TURNS]


@dataclass
class Check:
    better: str
    worse: str
    holds: bool
    relation: str = ">"

    def __str__(self) -> str:
        return f"{self.better} {self.relation} {self.worse}: {'kept' if self.holds else 'BROKEN'}"


def rank_checks(totals: dict[str, float]) -> list[Check]:
    """The thesis's rank orders on a ``{scenario: total reward}`` table."""
    return [Check(a, b, totals[a] > totals[b]) for a, b in RANK_ORDERS]


def cost_checks(totals: dict[str, float]) -> list[Check]:
    """Where the planner lives when it goes wrong: standing still and driving on the grass earn at
    most 0 and less than driving slowly on the road, and so does a spin at speed (the game over 150
    steps: -15, -4 and +37, and +7 for the spin: the tiles it drove at speed before it turned
    round). A table without the spin (older records) is checked without it."""
    checks = [Check("0", "still", totals["still"] <= 0, ">="), Check("0", "grass", totals["grass"] <= 0, ">="),
              Check("forward_slow", "still", totals["forward_slow"] > totals["still"]),
              Check("forward_slow", "grass", totals["forward_slow"] > totals["grass"])]
    if "spin" in totals:
        checks.append(Check("forward_slow", "spin", totals["forward_slow"] > totals["spin"]))
    return checks


@torch.no_grad()
def imagine_rewards(world: WorldModel, first: np.ndarray, actions: np.ndarray, every: int,
                    latent: str = "likeliest") -> tuple[float, float | None, np.ndarray]:
    """Predicted total reward of ``actions`` (T, 3) from the real frame ``first`` (the reward
    head's, and the ensemble members' mean where the MDRNN has an ensemble, else None), and the
    decoded imagined frames of every ``every``-th step; ``latent`` as the planner imagines
    (``planner.imagined_latent``)."""
    vae, model = world.vae, SimulatedEnv(world.mdrnn, 0.0, "float32", latent=latent)
    imagined = model.imagine(torch.from_numpy(actions)[None], model.initial_state(vae.encode_frame(first)))
    latents = imagined.z[every::every, 0] if len(actions) >= every else imagined.z[-1:, 0]  # else where it ended
    members = float(imagined.member_reward.sum()) if model.has_ensemble else None
    return float(imagined.reward.sum()), members, vae.decode_frames(latents)


@torch.no_grad()
def teacher_forced_rewards(world: WorldModel, first: np.ndarray, frames: np.ndarray,
                           actions: np.ndarray) -> tuple[float, float | None]:
    """Predicted total reward of the real steps with the real frames seen (each frame encoded, the
    LSTM following them as the agent does): the reward head's, and the members' mean or None.
    first (64, 64, 3) and frames (T, 64, 64, 3) the real frames before and after each of actions
    (T, 3). Beside :func:`imagine_rewards` it tells an error of the reward read from a state (both
    wrong) from one of the imagined states themselves (only the imagination wrong)."""
    z = world.vae.encode_frames(torch.from_numpy(np.concatenate([first[None], frames[:-1]])))[0]  # (T, N_z)
    return seen_rewards(world.mdrnn, z, torch.from_numpy(actions).float())


def bar_chart(results: dict[str, dict], path: Path, kept: str) -> Path:
    names = list(results)
    x = np.arange(len(names))
    fig = Figure(figsize=(11, 4))
    ax = fig.add_subplot(1, 1, 1)
    ax.bar(x - 0.2, [results[n]["real"] for n in names], 0.4, label="real game")
    ax.bar(x + 0.2, [results[n]["predicted"] for n in names], 0.4, label="model (predicted)")
    ax.set_xticks(x, names, rotation=40, ha="right", fontsize=8)
    ax.set_ylabel("total reward")
    ax.axhline(0, color="0.5", lw=0.6)
    ax.set_title(f"scripted scenarios: real vs predicted total reward ({kept})")
    ax.legend()
    save_figure(fig, path)
    return path


def run_model_tests(cfg: Config, world: WorldModel, out: Path, steps: int = 150, every: int = 15) -> dict:
    """Run all scenarios; write ``model_test.json``, ``model_test.png`` and one frame strip per
    scenario into ``out``; return the JSON dict (``passed`` is True when every rank order holds
    in the model's predictions; with an ensemble, the members' mean reward is checked beside it).
    Each scenario also records ``teacher_forced``: the total the reward head predicts with the real
    frames seen (the members' too, with an ensemble); the checks are on the imagined totals."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    every = max(1, min(every, steps))
    starts = find_starts(cfg.env)
    env = make_env(cfg.env)
    results: dict[str, dict] = {}
    for name, (kind, script) in SCENARIOS.items():
        start = starts[kind]
        actions = expert_actions(cfg, start, steps) if script == "expert" else scripted(script, steps)
        real, first, frames = play_actions(env, start, actions)
        predicted, members, imagined = imagine_rewards(world, first, actions[: len(frames)], every,
                                                      cfg.planner.imagined_latent)
        seen, members_seen = teacher_forced_rewards(world, first, frames, actions[: len(frames)])
        image_rows([frames[every - 1::every], imagined], ["real", "imagined"], out / f"scenario_{name}.png",
                   titles=[f"t={t}" for t in range(every, len(frames) + 1, every)],
                   suptitle=f"{name}: real {real:.1f}, predicted {predicted:.1f}")
        results[name] = {"real": real, "predicted": predicted, "teacher_forced": seen, "seed": start.seed,
                         "start_tile": start.tile, "steps": len(frames)} | (
            {"members": members, "members_teacher_forced": members_seen} if members is not None else {})
    env.close()
    model_checks = rank_checks({n: r["predicted"] for n, r in results.items()})
    real_checks = rank_checks({n: r["real"] for n, r in results.items()})
    kept = sum(c.holds for c in model_checks)
    costs = cost_checks({n: r["predicted"] for n, r in results.items()})
    summary = {"scenarios": results, "rank_orders": [str(c) for c in model_checks],
               "kept": kept, "of": len(model_checks), "passed": kept == len(model_checks),
               "costs": [str(c) for c in costs], "costs_kept": all(c.holds for c in costs),
               "real_rank_orders_hold": all(c.holds for c in real_checks), "steps": steps}
    seen = {n: r["teacher_forced"] for n, r in results.items()}  # the reward read with the real frames seen
    summary |= {"teacher_forced_kept": sum(c.holds for c in rank_checks(seen)),
                "teacher_forced_costs": [str(c) for c in cost_checks(seen)]}
    if all("members" in r for r in results.values()):  # what a planner that pays the members' reward sees
        by_members = {n: r["members"] for n, r in results.items()}
        summary |= {"members_rank_orders": [str(c) for c in rank_checks(by_members)],
                    "members_kept": sum(c.holds for c in rank_checks(by_members)),
                    "members_costs": [str(c) for c in cost_checks(by_members)]}
    bar_chart(results, out / "model_test.png", f"model kept {kept} of {len(model_checks)} rank orders")
    write_json_atomic(out / "model_test.json", summary)
    return summary
