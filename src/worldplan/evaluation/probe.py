"""What the world model knows about driving: probes from its latent state to privileged labels.

A probe is a small model fitted to predict a label the simulator knows (true speed, wheels on the
grass, the car's angle to the road, its distance from the centre line) from what the agent has:
the VAE's ``z`` of one frame alone, or ``z`` with the LSTM state ``h`` that has seen the episode
so far. A label a linear probe reads well is in the representation; one that only an MLP reads is
there but tangled; one that neither reads is lost, and a planner on this model cannot act on it.

The labels are recorded beside each episode by ``worldplan collect`` (episode format 2) and are
used here only: nothing the agent learns from reads them. Episodes are split into train and test
by episode, so a probe is scored on tracks it never saw.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure
from torch import nn

from worldplan.config import Config, ConfigError, ProbeConfig
from worldplan.data.dataset import Dataset
from worldplan.data.episode import Episode
from worldplan.env.privileged import all_on_grass
from worldplan.files import write_json_atomic
from worldplan.models.world_model import ModelFiles, WorldModel
from worldplan.training.data import load_split
from worldplan.training.figures import save_figure
from worldplan.training.states import states_of

RESULT_FILE = "probe.json"
FIGURE_FILE = "probe.png"
NEAR_ROAD = 1.5  # road half-widths from the centre line: the road is in view, so angle and offset are knowable


@dataclass(frozen=True)
class Target:
    """One probed quantity, derived from the recorded labels."""

    name: str
    kind: str  # "regression" (scored by R^2) or "classification" (accuracy)
    doc: str
    near_road: bool = False  # probed only on the frames within NEAR_ROAD of the centre line

    def values(self, labels: np.ndarray, names: list[str]) -> np.ndarray:
        """(F,) float32 targets from (F, K) recorded labels."""
        column = labels[:, names.index(self.source)]
        return all_on_grass(column).astype(np.float32) if self.name == "on_grass" else column

    def frames(self, labels: np.ndarray, names: list[str]) -> np.ndarray:
        """(F,) bool: the frames this target is probed on."""
        if not self.near_road:
            return np.ones(len(labels), bool)
        return np.abs(labels[:, names.index("offset")]) < NEAR_ROAD

    @property
    def source(self) -> str:
        return "grass_wheels" if self.name == "on_grass" else self.name


TARGETS = (
    Target("speed", "regression", "true speed (the HUD's bar shows it)"),
    Target("on_grass", "classification", "all four wheels off the road"),
    Target("angle", "regression", f"the car's heading minus the road's, radians (frames within {NEAR_ROAD:g} "
                                  f"half-widths of the centre line: the road in view)", near_road=True),
    Target("offset", "regression", f"signed distance from the centre line in road half-widths (frames within "
                                   f"{NEAR_ROAD:g})", near_road=True),
)
FEATURES = ("z", "z+h")
PROBES = ("linear", "mlp")


@dataclass
class ProbeData:
    """Every frame of a set of episodes: what the agent has, and the labels."""

    z: torch.Tensor  # (F, N_z) VAE posterior mean of each frame
    h: torch.Tensor  # (F, hidden) LSTM state on reaching that frame (real latents and actions before it)
    targets: dict[str, torch.Tensor]  # name -> (F,)
    masks: dict[str, torch.Tensor]  # name -> (F,) bool: the frames the target is probed on

    def features(self, which: str) -> torch.Tensor:
        return self.z if which == "z" else torch.cat([self.z, self.h], 1)


def probe_data(world: WorldModel, episodes: list[Episode]) -> ProbeData:
    """Encode ``episodes`` and run the MDRNN along them with their real latents and actions."""
    states = states_of(world, episodes)
    frames = torch.arange(states.z.shape[1])[None] <= states.lengths[:, None]  # (E, T + 1): T + 1 frames each
    labels = {t.name: np.concatenate([t.values(e.labels, e.meta["label_names"]) for e in episodes])
              for t in TARGETS}
    masks = {t.name: np.concatenate([t.frames(e.labels, e.meta["label_names"]) for e in episodes]) for t in TARGETS}
    return ProbeData(states.z[frames], states.h[frames], {k: torch.from_numpy(v) for k, v in labels.items()},
                     {k: torch.from_numpy(v) for k, v in masks.items()})


def _mlp(n_in: int, hidden: int) -> nn.Module:
    return nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, 1))


def _fit_linear(x: torch.Tensor, y: torch.Tensor, regression: bool, ridge: float) -> nn.Module:
    """Least squares with a small ridge in closed form, or logistic regression by L-BFGS."""
    model = nn.Linear(x.shape[1], 1).double()
    x, y = x.double(), y.double()
    with torch.no_grad():
        ones = torch.cat([x, torch.ones(len(x), 1, dtype=x.dtype)], 1)
        gram = ones.T @ ones + ridge * len(x) * torch.eye(ones.shape[1], dtype=x.dtype)
        solution = torch.linalg.solve(gram, ones.T @ (y if regression else 2 * y - 1))
        model.weight.copy_(solution[:-1, None].T)
        model.bias.copy_(solution[-1:])
    if not regression:  # start from the least-squares separator
        optimiser = torch.optim.LBFGS(model.parameters(), max_iter=200, line_search_fn="strong_wolfe")

        def closure():
            optimiser.zero_grad()
            loss = nn.functional.binary_cross_entropy_with_logits(model(x).squeeze(1), y) \
                + ridge * model.weight.pow(2).sum()
            loss.backward()
            return loss

        optimiser.step(closure)
    return model.float()


def train_probe(kind: str, target: Target, x_train: torch.Tensor, y_train: torch.Tensor,
                cfg: ProbeConfig) -> Callable[[torch.Tensor], torch.Tensor]:
    """Fit one probe (features standardised on the training side); returns its reader: (F, D)
    features -> (F,) the label's value for a regression, the probability for a classification."""
    mean, std = x_train.mean(0), x_train.std(0).clamp_min(1e-6)
    x_train = (x_train - mean) / std
    regression = target.kind == "regression"
    y_mean, y_std = (y_train.mean(), y_train.std().clamp_min(1e-6)) if regression else (0.0, 1.0)
    y = (y_train - y_mean) / y_std
    torch.manual_seed(cfg.seed)
    if kind == "linear":
        model = _fit_linear(x_train, y, regression, cfg.weight_decay)
    else:
        model = _mlp(x_train.shape[1], cfg.hidden)
        optimiser = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        loss_fn = nn.MSELoss() if regression else nn.BCEWithLogitsLoss()
        generator = torch.Generator().manual_seed(cfg.seed)
        for _ in range(cfg.epochs):
            for batch in torch.randperm(len(x_train), generator=generator).split(cfg.batch_size):
                optimiser.zero_grad()
                loss_fn(model(x_train[batch]).squeeze(1), y[batch]).backward()
                optimiser.step()

    @torch.no_grad()
    def read(x: torch.Tensor) -> torch.Tensor:
        out = model((x - mean) / std).squeeze(1)
        return out * y_std + y_mean if regression else torch.sigmoid(out)

    return read


def fit_probe(kind: str, target: Target, x_train: torch.Tensor, y_train: torch.Tensor, x_test: torch.Tensor,
              cfg: ProbeConfig) -> torch.Tensor:
    """Fit one probe and return its test predictions (F_test,) (see ``train_probe``)."""
    return train_probe(kind, target, x_train, y_train, cfg)(x_test)


def score(target: Target, prediction: torch.Tensor, truth: torch.Tensor) -> dict[str, float]:
    """Held-out R^2 (regression) or accuracy, balanced accuracy and the majority-class accuracy."""
    if target.kind == "regression":
        total = float(((truth - truth.mean()) ** 2).sum())
        r2 = 1 - float(((prediction - truth) ** 2).sum()) / total if total > 0 else float("nan")
        return {"r2": r2}
    guess, truth = prediction > 0.5, truth > 0.5
    recall = [float((guess[truth == c] == c).float().mean()) for c in (False, True) if (truth == c).any()]
    share = float(truth.float().mean())
    return {"accuracy": float((guess == truth).float().mean()), "balanced_accuracy": float(np.mean(recall)),
            "majority_accuracy": max(share, 1 - share), "positive_share": share}


def headline(target: Target, metrics: dict[str, float]) -> float:
    """The one number of a probe: R^2, or balanced accuracy (0.5 is chance)."""
    return metrics["r2"] if target.kind == "regression" else metrics["balanced_accuracy"]


def probe_figure(results: dict, test: ProbeData, speed: dict[str, torch.Tensor], path: Path) -> Path:
    """Left: the headline score of every (label, features, probe); right: predicted against true
    speed on the test frames, by the MLP from z alone and from (z, h) (``speed``: features ->
    predictions)."""
    fig = Figure(figsize=(12, 4.2))
    bars, scatter = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    combos = [(f, p) for f in FEATURES for p in PROBES]
    width = 0.8 / len(combos)
    for k, (f, p) in enumerate(combos):
        heights = [headline(t, results["targets"][t.name][f][p]) for t in TARGETS]
        bars.bar(np.arange(len(TARGETS)) + (k - (len(combos) - 1) / 2) * width, heights, width, label=f"{p} on {f}")
    bars.set_xticks(range(len(TARGETS)), [f"{t.name}\n({'R²' if t.kind == 'regression' else 'bal. acc.'})"
                                          for t in TARGETS])
    bars.axhline(0, color="black", linewidth=0.6)
    bars.axhline(0.5, color="grey", linewidth=0.6, linestyle=":")
    bars.set_ylim(min(0.0, bars.get_ylim()[0]), 1.0)
    bars.set_title(f"held-out probe scores ({results['test_frames']} frames of {results['test_episodes']} episodes)")
    bars.legend(fontsize=8, loc="lower left")
    truth = test.targets["speed"].numpy()
    pick = np.random.default_rng(0).permutation(len(truth))[:5000]
    for features, prediction in speed.items():
        r2 = results["targets"]["speed"][features]["mlp"]["r2"]
        scatter.scatter(truth[pick], prediction.numpy()[pick], s=2, alpha=0.25,
                        label=f"MLP on {features} (R² {r2:.2f})")
    top = float(max(truth.max(), 1.0))
    scatter.plot([0, top], [0, top], color="black", linewidth=0.6)
    scatter.set_xlabel("true speed")
    scatter.set_ylabel("probed speed")
    scatter.set_title("speed, test frames")
    scatter.legend(fontsize=8, markerscale=4)
    return save_figure(fig, path)


def _shown(path: Path) -> str:
    """A path as a record shows it: relative to the working directory when under it."""
    path = Path(path).resolve()
    return str(path.relative_to(Path.cwd())) if path.is_relative_to(Path.cwd()) else str(path)


def run_probe(cfg: Config, data_dirs: list[Path], model: ModelFiles, out: Path,
              skip_bad: bool = False, log=print) -> dict:
    """Fit every probe on the labelled episodes of ``data_dirs``; write ``probe.json`` and
    ``probe.png`` to ``out`` and return the results."""
    out = Path(out)
    c = cfg.probe
    dataset = Dataset(data_dirs, skip_bad=skip_bad)
    train_eps, test_eps = load_split(dataset, c.test_fraction, c.seed)
    labelled = [[e for e in side if e.labels is not None] for side in (train_eps, test_eps)]
    unlabelled = len(train_eps) + len(test_eps) - sum(map(len, labelled))
    if not labelled[0] or not labelled[1]:
        raise ConfigError(f"probe: {sum(map(len, labelled))} of the {len(dataset)} episodes in "
                          f"{', '.join(map(str, data_dirs))} have probe labels, too few to train and test on; "
                          f"collect a dataset with this version (episode format 2 records them)")
    missing = [t.source for t in TARGETS for e in labelled[0] + labelled[1]
               if t.source not in e.meta.get("label_names", [])]
    if missing:
        raise ConfigError(f"probe: the episodes' labels lack {sorted(set(missing))}")
    log(f"probe: {len(labelled[0])} training and {len(labelled[1])} test episodes"
        + (f" ({unlabelled} without labels skipped)" if unlabelled else "") + f", world model {model.mdrnn}")
    world = model.load()
    world.vae.eval(), world.mdrnn.eval()
    train, test = probe_data(world, labelled[0]), probe_data(world, labelled[1])
    results = {**{part: _shown(path) for part, path in model.paths().items()}, "data": [_shown(d) for d in data_dirs],
               "train_episodes": len(labelled[0]), "test_episodes": len(labelled[1]),
               "train_frames": len(train.z), "test_frames": len(test.z), "config": asdict(c),
               "targets": {}}
    speed = {}
    features_of = {f: (train.features(f), test.features(f)) for f in FEATURES}  # built once, not per probe
    for target in TARGETS:
        entry = results["targets"][target.name] = {"kind": target.kind, "doc": target.doc}
        for features in FEATURES:
            entry[features] = {}
            for kind in PROBES:
                seen, scored = train.masks[target.name], test.masks[target.name]
                if seen.sum() < 2 or scored.sum() < 2:
                    raise ConfigError(f"probe: too few frames for {target.name} ({int(seen.sum())} training, "
                                      f"{int(scored.sum())} test); collect more episodes")
                x_train, x_test = features_of[features]
                prediction = fit_probe(kind, target, x_train[seen], train.targets[target.name][seen], x_test[scored], c)
                metrics = score(target, prediction, test.targets[target.name][scored]) | {"frames": int(scored.sum())}
                entry[features][kind] = metrics
                log(f"  {target.name:<9}{kind:>7} on {features:<4} {headline(target, metrics):7.3f}")
                if target.name == "speed" and kind == "mlp":
                    speed[features] = prediction
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / RESULT_FILE, results)
    probe_figure(results, test, speed, out / FIGURE_FILE)
    return results


def table(results: dict) -> str:
    """A Markdown table of the headline scores."""
    combos = [(f, p) for f in FEATURES for p in PROBES]
    lines = ["| label | score | " + " | ".join(f"{p} on {f}" for f, p in combos) + " |",
             "| --- | --- |" + " ---: |" * len(combos)]
    for t in TARGETS:
        entry = results["targets"][t.name]
        cells = [f"{headline(t, entry[f][p]):.3f}" for f, p in combos]
        metric = "R²" if t.kind == "regression" else "balanced accuracy"
        lines.append(f"| {t.name} | {metric} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
