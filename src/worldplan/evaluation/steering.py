"""``worldplan steering``: does the dream follow the steering?

``worldplan fooled`` splits the planner's optimism in two: almost all of it is in the imagined
states, little in the reward read from them; in the grass scenario the imagined car hardly turns at
full lock and drives on down the road. This measures how far the imagined car goes where the real
one went, on real driving, with the episode's own actions.

Probes (MLPs on the VAE's z, fitted on the real frames of the ``--probe-data`` episodes) read where
the car is from one latent: its signed offset from the centre line and its angle to the road (on
frames near the road, where both are in view) and whether all four wheels are on the grass. The
labels are privileged, recorded beside each episode, and used here only to fit and score the
probes. On the measured episodes (none of them the probes'), from many starts t0 the world model
is synced on the real latents up to t0 and imagines H steps open-loop (``horizon.open_loop``, as
``worldplan horizon``); the same probe reads each imagined z and the real mu of the same step, so
the probe's own error is common to both sides. Per step k:

- **latent gain**: sum over windows of (z^_{t0+k} - mu_{t0}) . (mu_{t0+k} - mu_{t0}) over the sum of
  |mu_{t0+k} - mu_{t0}|^2, with no probe: the share of the real motion in latent space that the
  dream makes (0 for z held, 1 for the real latents; an honest guess under uncertainty makes less
  than all of it, so compare models rather than read it against 1);
- **gain** (offset, angle): the least-squares slope of the imagined change probe(z^_{t0+k}) -
  probe(mu_{t0}) on the real change probe(mu_{t0+k}) - probe(mu_{t0}), over the windows that stay
  near the road the track's way: 1 where the dream moves the car as far as the game did, 0 where it
  holds it; with the correlation of the two changes;
- **leaving the road**: of the windows that start on the road and whose real car has every wheel on
  the grass at t0+k (the label), the share the probe puts on the grass in the dream (``recall``) and
  on the real frame (``probe_recall``, the ceiling); of those still on the road, the share the dream
  puts on the grass (``false_alarm``).

Grouped by the true speed at t0 (``horizon.SPEED_BINS``) as well as over all windows.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure

from worldplan.config import Config, ConfigError
from worldplan.data.dataset import Dataset
from worldplan.data.episode import Episode
from worldplan.evaluation.horizon import SPEED_BINS, correlation, open_loop
from worldplan.evaluation.probe import NEAR_ROAD, TARGETS, score, train_probe
from worldplan.files import write_json_atomic
from worldplan.models.world_model import WorldModel
from worldplan.planning.simulated_env import SimulatedEnv
from worldplan.training.data import encode_episodes
from worldplan.training.figures import save_figure

RESULT_FILE = "steering.json"
FIGURE_FILE = "steering.png"
READ = ("offset", "angle", "on_grass")  # the probed labels, in TARGETS' names
REPORTED = (5, 10, 15, 30)
MIN_PROBE_FRAMES = 50  # frames a probe is fitted on, at the least
TRACK_WAY = math.pi / 2  # |angle to the road| under this: heading the track's way (angles differ without wrapping)


@dataclass
class SteeringSamples:
    """S open-loop windows of H steps, each label probed on the imagined and the real latents."""

    imagined: dict[str, np.ndarray]  # label -> (S, H) probe on z^_{t0+k}, k = 1..H
    real: dict[str, np.ndarray]  # label -> (S, H) probe on mu_{t0+k}
    start: dict[str, np.ndarray]  # label -> (S,) probe on mu_{t0}
    truth: dict[str, np.ndarray]  # label -> (S, H + 1) the recorded label at t0 .. t0 + H
    speed: np.ndarray  # (S,) true speed at t0
    latent_dot: np.ndarray  # (S, H) (z^_{t0+k} - mu_{t0}) . (mu_{t0+k} - mu_{t0}): dream along the real motion
    latent_real: np.ndarray  # (S, H) |mu_{t0+k} - mu_{t0}|^2

    def select(self, rows: np.ndarray) -> SteeringSamples:
        return SteeringSamples(*({k: v[rows] for k, v in part.items()} for part in
                                 (self.imagined, self.real, self.start, self.truth)), self.speed[rows],
                               self.latent_dot[rows], self.latent_real[rows])

    @staticmethod
    def concat(parts: list[SteeringSamples]) -> SteeringSamples:
        def joined(name: str) -> dict[str, np.ndarray]:
            return {k: np.concatenate([getattr(p, name)[k] for p in parts]) for k in getattr(parts[0], name)}

        return SteeringSamples(joined("imagined"), joined("real"), joined("start"), joined("truth"),
                               *(np.concatenate([getattr(p, name) for p in parts])
                                 for name in ("speed", "latent_dot", "latent_real")))


def _labelled(episodes: list[Episode], what: str) -> list[Episode]:
    kept = [e for e in episodes if e.labels is not None
            and {t.source for t in TARGETS} <= set(e.meta.get("label_names", []))]
    if not kept:
        raise ConfigError(f"steering: none of the {len(episodes)} {what} episodes has probe labels (speed, "
                          f"grass_wheels, angle, offset); collect them with this version (episode format 2)")
    return kept


def _truth(episode: Episode) -> dict[str, np.ndarray]:
    """(T + 1,) recorded labels of every frame, in READ's names, and the speed."""
    names = episode.meta["label_names"]
    target = {t.name: t for t in TARGETS}
    return {name: target[name].values(episode.labels, names) for name in (*READ, "speed")}


def _probed(target, episodes: list[Episode]) -> tuple[torch.Tensor, torch.Tensor]:
    """One target's labels over every frame of ``episodes`` (F,) and the frames it is probed on (F,) bool."""
    names = [e.meta["label_names"] for e in episodes]
    y = np.concatenate([target.values(e.labels, n) for e, n in zip(episodes, names, strict=True)])
    mask = np.concatenate([target.frames(e.labels, n) for e, n in zip(episodes, names, strict=True)])
    return torch.from_numpy(y), torch.from_numpy(mask)


def fit_readers(world: WorldModel, episodes: list[Episode], cfg: Config) -> dict:
    """MLP probes from z to each of READ (label -> reader), fitted on every labelled frame of
    ``episodes`` (angle and offset on those near the road)."""
    z = torch.cat([e.mu for e in encode_episodes(world.vae, episodes)])
    readers = {}
    for target in (t for t in TARGETS if t.name in READ):
        y, mask = _probed(target, episodes)
        if mask.sum() < MIN_PROBE_FRAMES:
            raise ConfigError(f"steering: {int(mask.sum())} probe frames for {target.name}; collect more episodes")
        readers[target.name] = train_probe("mlp", target, z[mask], y[mask], cfg.probe)
    return readers


def probe_scores(readers: dict, encoded: list, episodes: list[Episode]) -> dict:
    """Each reader's score (``probe.score``) on the real frames of the measured episodes: R^2, or accuracy."""
    z = torch.cat([e.mu for e in encoded])
    scores = {}
    for target in (t for t in TARGETS if t.name in READ):
        y, mask = _probed(target, episodes)
        scores[target.name] = score(target, readers[target.name](z[mask]), y[mask]) | {"frames": int(mask.sum())}
    return scores


def episode_steering(model: SimulatedEnv, readers: dict, mu: torch.Tensor, actions: torch.Tensor,
                     truth: dict[str, np.ndarray], horizon: int, stride: int, context: int) -> SteeringSamples | None:
    """The windows of one episode (mu (T + 1, N_z), actions (T, 3), truth: label -> (T + 1,))."""
    starts = np.arange(context, len(actions) - horizon + 1, stride)
    if len(starts) == 0:
        return None
    _, windows, imagined = open_loop(model, mu, actions, starts, horizon)
    dreamt = imagined.z[1:].transpose(0, 1)  # (S, H, N_z)
    real = mu[windows + 1]
    root_z = mu[torch.from_numpy(starts)][:, None]  # (S, 1, N_z)
    shape = windows.shape
    steps = np.arange(horizon + 1)[None] + starts[:, None]  # (S, H + 1): t0 .. t0 + H
    read = {name: lambda x, r=readers[name]: r(x.reshape(-1, x.shape[-1])).reshape(shape).numpy() for name in READ}
    return SteeringSamples(
        imagined={name: read[name](dreamt) for name in READ},
        real={name: read[name](real) for name in READ},
        start={name: readers[name](mu[torch.from_numpy(starts)]).numpy() for name in READ},
        truth={name: truth[name][steps] for name in READ},
        speed=truth["speed"][starts].astype(np.float32),
        latent_dot=((dreamt - root_z) * (real - root_z)).sum(-1).numpy(),
        latent_real=(real - root_z).pow(2).sum(-1).numpy())


def steering_samples(world: WorldModel, readers: dict, episodes: list[Episode], encoded: list, horizon: int,
                     stride: int, context: int, precision: str = "auto", latent: str = "likeliest") -> SteeringSamples:
    """Every window of every episode (``encoded``: theirs by ``encode_episodes``; see the module
    docstring); ``latent`` as the planner imagines."""
    if horizon < 1 or stride < 1 or context < 0:
        raise ConfigError(f"horizon ({horizon}) and stride ({stride}) must be >= 1 and context ({context}) >= 0")
    model = SimulatedEnv(world.mdrnn, 0.0, precision, latent=latent)
    parts = [part for episode, e in zip(episodes, encoded, strict=True)
             if (part := episode_steering(model, readers, e.mu, e.actions, _truth(episode),
                                          horizon, stride, context)) is not None]
    if not parts:
        raise ConfigError(f"no episode is longer than context + horizon = {context + horizon} steps")
    return SteeringSamples.concat(parts)


def _slope(x: np.ndarray, y: np.ndarray) -> float | None:
    """Least-squares slope of y on x through the origin."""
    return float((x * y).sum() / (x * x).sum()) if len(x) >= 3 and (x * x).sum() > 0 else None


def _share(x: np.ndarray) -> float | None:
    return float(x.mean()) if len(x) else None


def summarize(s: SteeringSamples) -> dict:
    """Per step k = 1..H (lists of H): for offset and angle the gain, the correlation, the windows
    counted and the mean absolute real and imagined change; for leaving the road the windows that did,
    recall, probe_recall and false_alarm."""
    horizon = s.imagined["offset"].shape[1]
    dot, real_motion = s.latent_dot.sum(0), s.latent_real.sum(0)
    out = {"windows": len(s.speed),
           "latent_gain": [float(d / r) if r > 0 else None for d, r in zip(dot, real_motion, strict=True)]}
    near = {k: (np.abs(s.truth["offset"][:, k]) < NEAR_ROAD) & (np.abs(s.truth["angle"][:, k]) < TRACK_WAY)
            for k in range(horizon + 1)}
    for name in ("offset", "angle"):
        entry = out[name] = {"gain": [], "corr": [], "windows": [], "real_change": [], "imagined_change": []}
        for k in range(horizon):
            rows = near[0] & near[k + 1]
            real = s.real[name][rows, k] - s.start[name][rows]
            dreamt = s.imagined[name][rows, k] - s.start[name][rows]
            entry["gain"].append(_slope(real, dreamt))
            entry["corr"].append(correlation(real, dreamt))
            entry["windows"].append(int(rows.sum()))
            entry["real_change"].append(float(np.abs(real).mean()) if rows.any() else None)
            entry["imagined_change"].append(float(np.abs(dreamt).mean()) if rows.any() else None)
    on_road = s.truth["on_grass"][:, 0] < 0.5
    grass = out["leaving"] = {"windows": [], "recall": [], "probe_recall": [], "false_alarm": []}
    for k in range(horizon):
        left = on_road & (s.truth["on_grass"][:, k + 1] > 0.5)
        stayed = on_road & ~left
        grass["windows"].append(int(left.sum()))
        grass["recall"].append(_share(s.imagined["on_grass"][left, k] > 0.5))
        grass["probe_recall"].append(_share(s.real["on_grass"][left, k] > 0.5))
        grass["false_alarm"].append(_share(s.imagined["on_grass"][stayed, k] > 0.5))
    return out


def steering_report(samples: SteeringSamples) -> dict:
    """``summarize`` over all windows and for each speed bin that has any."""
    groups = {"all": summarize(samples)}
    for name, (low, high) in SPEED_BINS.items():
        rows = (samples.speed >= low) & (samples.speed < high)
        if rows.sum() >= 3:
            groups[name] = summarize(samples.select(np.flatnonzero(rows)))
    return groups


def table(report: dict, steps: tuple[int, ...] = REPORTED) -> str:
    """A markdown table, one row per group: the latent, offset and angle gains, and the dream's recall of
    leaving the road (the probe's on the real frames in brackets), at ``steps``."""
    horizon = len(report["all"]["offset"]["gain"])
    steps = tuple(k for k in steps if k <= horizon)

    def cell(value, digits=2) -> str:
        return "-" if value is None else f"{value:.{digits}f}"

    header = [*(f"{part} gain k={k}" for part in ("latent", "offset", "angle") for k in steps),
              *(f"off the road k={k}: dream (real frame)" for k in steps)]
    lines = ["| group | windows | " + " | ".join(header) + " |", "| --- | ---: |" + " ---: |" * len(header)]
    for name, g in report.items():
        cells = [cell(g[part]["gain"][k - 1] if part != "latent" else g["latent_gain"][k - 1])
                 for part in ("latent", "offset", "angle") for k in steps]
        cells += [f"{cell(g['leaving']['recall'][k - 1])} ({cell(g['leaving']['probe_recall'][k - 1])}) "
                  f"of {g['leaving']['windows'][k - 1]}" for k in steps]
        lines.append(f"| {name} | {g['windows']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def steering_figure(report: dict, samples: SteeringSamples, path: Path, title: str = "") -> Path:
    """Left: the gain of offset, angle and the latent against k; middle: leaving the road, the dream's recall (solid)
    and the probe's on the real frames (dashed); right: imagined against real offset change at k = H."""
    fig = Figure(figsize=(14, 4.2))
    gain, leaving, scatter = fig.subplots(1, 3)
    for name, g in report.items():
        steps = np.arange(1, len(g["offset"]["gain"]) + 1)
        line, = gain.plot(steps, [np.nan if v is None else v for v in g["offset"]["gain"]], marker="o", ms=3,
                          label=f"{name}: offset")
        gain.plot(steps, [np.nan if v is None else v for v in g["angle"]["gain"]], ls=":", color=line.get_color(),
                  label=f"{name}: angle")
        gain.plot(steps, [np.nan if v is None else v for v in g["latent_gain"]], ls="--", color=line.get_color(),
                  label=f"{name}: latent")
        leaving.plot(steps, [np.nan if v is None else v for v in g["leaving"]["recall"]], color=line.get_color(),
                     marker="o", ms=3, label=name)
        leaving.plot(steps, [np.nan if v is None else v for v in g["leaving"]["probe_recall"]], ls="--",
                     color=line.get_color(), alpha=0.6)
    gain.axhline(1, color="grey", lw=0.6)
    gain.axhline(0, color="black", lw=0.6)
    gain.set_xlabel("steps imagined open-loop (k)")
    gain.set_ylabel("gain: imagined change / real change")
    gain.legend(fontsize=7)
    leaving.set_ylim(-0.02, 1.02)
    leaving.set_xlabel("steps imagined open-loop (k)")
    leaving.set_ylabel("left the road: share the dream left too")
    leaving.legend(fontsize=7, title="dashed: the probe on the real frame", title_fontsize=7)
    k = samples.imagined["offset"].shape[1] - 1
    rows = ((np.abs(samples.truth["offset"][:, [0, k + 1]]) < NEAR_ROAD).all(1)
            & (np.abs(samples.truth["angle"][:, [0, k + 1]]) < TRACK_WAY).all(1))
    real = samples.real["offset"][rows, k] - samples.start["offset"][rows]
    dreamt = samples.imagined["offset"][rows, k] - samples.start["offset"][rows]
    scatter.scatter(real, dreamt, s=3, alpha=0.3)
    top = float(np.abs(real).max()) if len(real) else 1.0
    scatter.plot([-top, top], [-top, top], color="black", lw=0.6)
    scatter.set_xlabel(f"real offset change over {k + 1} steps (probe, half-widths)")
    scatter.set_ylabel("imagined offset change")
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)


def run_steering(cfg: Config, world: WorldModel, probe_dirs: list[Path], data_dirs: list[Path], horizon: int,
                 stride: int, context: int, skip_bad: bool = False) -> dict:
    """The report on every labelled episode of ``data_dirs``, the probes fitted on ``probe_dirs``."""
    probe_set, measured = Dataset(probe_dirs, skip_bad=skip_bad), Dataset(data_dirs, skip_bad=skip_bad)
    shared = {ref.path.resolve() for ref in probe_set.episodes} & {ref.path.resolve() for ref in measured.episodes}
    if shared:
        raise ConfigError(f"steering: {len(shared)} episodes are both probe data and measured (e.g. "
                          f"{sorted(shared)[0]}); the probes must not have seen the measured frames")
    world.vae.eval(), world.mdrnn.eval()
    readers = fit_readers(world, _labelled(list(probe_set), "probe"), cfg)
    episodes = _labelled(list(measured), "measured")
    encoded = encode_episodes(world.vae, episodes)
    samples = steering_samples(world, readers, episodes, encoded, horizon, stride, context, cfg.planner.precision,
                               cfg.planner.imagined_latent)
    return {"probe_episodes": len(probe_set), "episodes": len(episodes), "horizon": horizon, "stride": stride,
            "imagined_latent": cfg.planner.imagined_latent,
            "context": context, "probe_scores": probe_scores(readers, encoded, episodes), "probe": asdict(cfg.probe),
            "groups": steering_report(samples), "samples": samples}


def write_steering(out: Path, result: dict, title: str) -> tuple[Path, Path]:
    """``steering.json`` (everything but the samples) and ``steering.png``."""
    out.mkdir(parents=True, exist_ok=True)
    record = {k: v for k, v in result.items() if k != "samples"}
    write_json_atomic(out / RESULT_FILE, record)
    return out / RESULT_FILE, steering_figure(result["groups"], result["samples"], out / FIGURE_FILE, title)
