"""Training the ConvVAE on the frames of collected episodes."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch

from worldplan.config import Config, ConfigError, VaeConfig
from worldplan.data.dataset import Dataset, data_id
from worldplan.data.lineage import training_lineage
from worldplan.files import write_json_atomic
from worldplan.models.checkpoint import load_model
from worldplan.models.vae import ConvVAE, pixel_weights, to_frames, to_input, vae_loss
from worldplan.runs import check_and_write_run_config
from worldplan.training.data import load_split, stack_frames
from worldplan.training.figures import image_rows, loss_curves
from worldplan.training.logging import open_writer
from worldplan.training.loop import MODEL_FILE, Trainer, model_device

PIXELS = 64 * 64 * 3


class VaeObjective:
    """Batches of frames; the loss is the per-image MSE + KL objective."""

    def __init__(self, train: torch.Tensor, test: torch.Tensor, batch_size: int, vae: VaeConfig,
                 batches_per_epoch: int = 0):
        if len(train) == 0 or len(test) == 0:
            raise ConfigError("the VAE needs frames on both sides of the train/test split")
        self.train, self.test = train, test
        self.batch_size, self.vae, self.cap = batch_size, vae, batches_per_epoch

    def n_batches(self) -> int:
        n = math.ceil(len(self.train) / self.batch_size)
        return min(n, self.cap) if self.cap else n

    def batches(self, rng: np.random.Generator, generator: torch.Generator) -> Iterator:
        order = rng.permutation(len(self.train))
        for b in range(self.n_batches()):
            index = torch.from_numpy(order[b * self.batch_size:(b + 1) * self.batch_size])
            yield to_input(self.train[index]), generator

    def frames(self, batch) -> int:
        return len(batch[0])

    def loss(self, model: ConvVAE, batch) -> dict[str, torch.Tensor]:
        x, generator = batch
        seen = model.target(x)  # stretched once, for the encoder and as the loss target
        recon, mu, logvar = model(seen, generator=generator, seen=True)
        loss, mse, kl = objective(recon, seen, mu, logvar, self.vae)
        return {"loss": loss, "mse": mse / PIXELS, "kl": kl}

    @torch.no_grad()
    def evaluate(self, model: ConvVAE) -> dict[str, float]:
        return evaluate_vae(model, self.test, self.vae)


def objective(recon: torch.Tensor, x: torch.Tensor, mu: torch.Tensor, logvar: torch.Tensor, vae: VaeConfig):
    """The training loss of ``vae``'s settings: (loss, unweighted mse, kl)."""
    return vae_loss(recon, x, mu, logvar, vae.kl_weight, vae.kl_tolerance,
                    pixel_weights(x, vae.hud_weight, vae.edge_weight))


@torch.no_grad()
def evaluate_vae(model: ConvVAE, frames: torch.Tensor, vae: VaeConfig | None = None, batch_size: int = 256) -> dict:
    """Test metrics with the posterior mean: per-pixel MSE (frames in [0, 1], unweighted, against
    what the model sees: :meth:`ConvVAE.target`), KL and the loss of ``vae``'s settings (default:
    the plain objective)."""
    vae = vae or VaeConfig()
    sums = {"loss": 0.0, "mse": 0.0, "kl": 0.0}
    device = model_device(model)
    for start in range(0, len(frames), batch_size):
        x = to_input(frames[start:start + batch_size]).to(device)
        seen = model.target(x)
        mu, logvar = model.encode(seen, seen=True)
        loss, mse, kl = objective(model.decode(mu), seen, mu, logvar, vae)
        for key, value in (("loss", loss), ("mse", mse / PIXELS), ("kl", kl)):
            sums[key] += float(value) * len(x)
    return {k: v / len(frames) for k, v in sums.items()}


@torch.no_grad()
def reconstruction_figure(model: ConvVAE, frames: torch.Tensor, path: Path, n: int = 10) -> Path:
    picks = torch.linspace(0, len(frames) - 1, min(n, len(frames))).long()
    x = to_input(frames[picks])
    seen = model.target(x)
    recon = model.decode_frames(model.encode(seen, seen=True)[0])
    label = "real" if model.road_gain == 1.0 else f"road x{model.road_gain:g}"
    return image_rows([to_frames(seen), recon], [label, "VAE"], path, suptitle="test frames and reconstructions")


def train_vae(cfg: Config, data_dirs: list[Path], out: Path, skip_bad: bool = False, progress: bool = True,
              log=print, init: Path | None = None, random_only: bool = False) -> dict:
    """Train (or resume training) a ConvVAE in ``out``; returns the evaluation dict it wrote.
    ``init``: a VAE checkpoint to start from (fine-tuning) instead of random weights; with
    ``random_only``, episodes or an ``init`` of a policy that reads the simulator are refused."""
    if cfg.train_vae.policy_weights:
        raise ConfigError("train_vae.policy_weights: the VAE's frames are not weighed by policy (the MDRNN's and "
                          "the value's are: train_mdrnn.policy_weights, train_value.policy_weights)")
    out = Path(out)
    dataset = Dataset(data_dirs, skip_bad=skip_bad)  # what it learns from is checked before anything is written
    lineage = training_lineage(dataset, [init] if init is not None else [], random_only, "the VAE's training", log)
    out.mkdir(parents=True, exist_ok=True)
    check_and_write_run_config(out, cfg, ("vae", "train_vae"), growable=("train_vae.epochs",))
    train_eps, test_eps = load_split(dataset, cfg.train_vae.test_fraction, cfg.train_vae.seed)
    train, test = stack_frames(train_eps), stack_frames(test_eps)
    log(f"VAE: {len(train)} training frames from {len(train_eps)} episodes, {len(test)} test frames from "
        f"{len(test_eps)} episodes")
    torch.manual_seed(cfg.train_vae.seed)
    model = ConvVAE(cfg.vae.n_z, cfg.vae.road_gain)
    if init is not None:
        model.load_state_dict(load_model(init, "vae", n_z=cfg.vae.n_z).state_dict())
    task = VaeObjective(train, test, cfg.train_vae.batch_size, cfg.vae, cfg.train_vae.batches_per_epoch)
    with open_writer(out) as writer:
        history = Trainer(model, task, cfg.train_vae, out, cfg.to_dict(), writer=writer, progress=progress,
                          log=log, data_id=data_id(dataset), meta={"lineage": lineage}).run()
    best = load_model(out / MODEL_FILE, "vae")
    metrics = evaluate_vae(best, test, cfg.vae)
    result = {"vae": {"test_mse": metrics["mse"], "test_kl": metrics["kl"], "test_loss": metrics["loss"],
                      "epochs": len(history), "train_frames": len(train), "test_frames": len(test)},
              "lineage": lineage}
    reconstruction_figure(best, test, out / "reconstructions.png")
    loss_curves(history, out / "loss_curves.png", "ConvVAE")
    write_json_atomic(out / "eval.json", result)
    return result
