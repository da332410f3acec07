"""The epoch loop both trainers share: Adam, LR schedule, early stopping, NaN guard, resume.

Resuming. After every epoch the whole training state (weights, optimiser, schedule, history,
counters) is written atomically to ``train_state.pt``; a rerun of the same command loads it and
goes on with the next epoch. Every epoch draws its randomness from generators seeded by
``(seed, epoch)``, so an interrupted-and-resumed run gives the same weights as one that ran
straight through.

Bad numbers. A step whose loss or gradient is NaN or inf is skipped and counted;
``max_bad_steps`` in a row stop the run with :class:`TrainingError`. ``model.pt`` is written only
for a finite, better test loss, and the training state only when all weights are finite, so a
bad model never replaces a good one.
"""

from __future__ import annotations

import dataclasses
import io
import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from worldplan.config import TrainConfig
from worldplan.files import remove_stale_temporaries, write_atomic
from worldplan.models.checkpoint import save_model

STATE_FILE = "train_state.pt"
MODEL_FILE = "model.pt"


class TrainingError(RuntimeError):
    """Training cannot go on; the message says why and what was kept."""


class Objective(Protocol):
    """What a trainer needs to know about one model's data and loss."""

    def batches(self, rng: np.random.Generator, generator: torch.Generator) -> Iterator[Any]: ...

    def n_batches(self) -> int: ...

    def loss(self, model: nn.Module, batch: Any) -> dict[str, torch.Tensor]:
        """Losses of one batch; key ``loss`` is the one minimised."""
        ...

    def frames(self, batch: Any) -> int:
        """Frames (images or sequence steps) in a batch, for the throughput figure."""
        ...

    def evaluate(self, model: nn.Module) -> dict[str, float]:
        """Test-set metrics; key ``loss`` decides schedule, early stopping and the best model."""
        ...


def _epoch_generators(seed: int, epoch: int) -> tuple[np.random.Generator, torch.Generator]:
    return np.random.default_rng([seed, epoch]), torch.Generator().manual_seed(seed * 1_000_003 + epoch)


def resolve_device(name: str) -> torch.device:
    """``auto`` is CUDA when torch sees a GPU, else the CPU; ``cuda`` without a GPU is an error."""
    if name == "cuda" and not torch.cuda.is_available():
        raise TrainingError("train.device is 'cuda' but torch sees no GPU; use 'cpu' or 'auto'")
    return torch.device("cuda" if name != "cpu" and torch.cuda.is_available() else "cpu")


def to_device(batch: Any, device: torch.device) -> Any:
    """A batch (tensor, tuple/list of them, or a dataclass of tensors) on ``device``; other
    values (e.g. a random generator) are left where they are."""
    if isinstance(batch, torch.Tensor):
        return batch.to(device, non_blocking=True)
    if isinstance(batch, (tuple, list)):
        return type(batch)(to_device(b, device) for b in batch)
    if dataclasses.is_dataclass(batch) and not isinstance(batch, type):
        return dataclasses.replace(batch, **{f.name: to_device(getattr(batch, f.name), device)
                                             for f in dataclasses.fields(batch)})
    return batch


def model_device(model: nn.Module) -> torch.device:
    return next(model.parameters()).device


def _finite(model: nn.Module) -> bool:
    return all(torch.isfinite(p).all() for p in model.parameters())


class Trainer:
    """Trains ``model`` on ``task`` in ``run_dir``; ``on_epoch(epoch, record)`` sees each epoch."""

    def __init__(self, model: nn.Module, task: Objective, cfg: TrainConfig, run_dir: Path, config: dict,
                 writer: Any = None, progress: bool = True, log: Callable[[str], None] = print,
                 data_id: list | None = None, meta: dict | None = None):
        self.model, self.task, self.cfg, self.run_dir = model, task, cfg, Path(run_dir)
        self.meta = meta or {}  # written into every checkpoint (e.g. the sha256 of the VAE the data was encoded with)
        lineage = self.meta.get("lineage") or {"data": []}
        self.data_content = [entry["sha256"] for entry in lineage["data"]]  # what the episodes hold, by directory
        self.config, self.writer, self.progress, self.log = config, writer, progress, log
        self.data_id = data_id or []
        self.device = resolve_device(cfg.device)
        self.model.to(self.device)
        self.optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        self.schedule = torch.optim.lr_scheduler.ReduceLROnPlateau(self.optimizer, factor=0.5,
                                                                   patience=cfg.lr_patience)
        self.history: list[dict] = []
        self.best = math.inf
        self.since_best = 0
        self.epoch = 0  # epochs completed
        self.stopped_early = False

    # -- state -------------------------------------------------------------------------------

    def _state(self) -> dict:
        return {"model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                "schedule": self.schedule.state_dict(), "history": self.history, "best": self.best,
                "since_best": self.since_best, "epoch": self.epoch, "stopped_early": self.stopped_early,
                "data": self.data_id, "data_content": self.data_content}

    def _save_state(self) -> None:
        buffer = io.BytesIO()
        torch.save(self._state(), buffer)
        write_atomic(self.run_dir / STATE_FILE, buffer.getvalue())

    def resume(self) -> bool:
        """Load ``train_state.pt`` if there is one; True if training continues from it. Temporary
        files of a save that was killed midway are removed first."""
        for name in (STATE_FILE, MODEL_FILE):
            for stale in remove_stale_temporaries(self.run_dir, name):
                self.log(f"removed {stale.name}, left by an interrupted save")
        path = self.run_dir / STATE_FILE
        if not path.exists():
            return False
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as err:  # noqa: BLE001 - any unreadable file gets the same clear message
            raise TrainingError(f"{path} is unreadable ({type(err).__name__}); move it away to start over") from None
        if state["data"] != self.data_id:
            raise TrainingError(f"{self.run_dir} was trained on other data ({state['data']}); "
                                f"use another --out or the same data to resume")
        if state.get("data_content", self.data_content) != self.data_content:  # states before content hashes: paths
            raise TrainingError(f"{self.run_dir} was trained on other episodes under the same directories (their "
                                f"content differs: collected again?); use another --out or the same data to resume")
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.schedule.load_state_dict(state["schedule"])
        self.history, self.best = state["history"], state["best"]
        self.since_best, self.epoch, self.stopped_early = state["since_best"], state["epoch"], state["stopped_early"]
        return True

    # -- the loop ----------------------------------------------------------------------------

    def run(self) -> list[dict]:
        self.log(f"training on {self.device}" + (f" ({torch.cuda.get_device_name(self.device)})"
                                                  if self.device.type == "cuda" else ""))
        if self.resume():
            self.log(f"resuming {self.run_dir} after epoch {self.epoch}")
        if self.stopped_early:
            self.log(f"{self.run_dir}: training had stopped early at epoch {self.epoch}; nothing to do")
            return self.history
        while self.epoch < self.cfg.epochs:
            record = self._epoch(self.epoch)
            self.epoch += 1
            self.history.append(record)
            self._log(record)
            self._save_state()
            if self.since_best >= self.cfg.early_stop:
                self.stopped_early = True
                self._save_state()
                self.log(f"early stop: no better test loss for {self.since_best} epochs")
                break
        return self.history

    def _epoch(self, epoch: int) -> dict:
        rng, generator = _epoch_generators(self.cfg.seed, epoch)
        self.model.train()
        totals: dict[str, float] = {}
        steps = skipped = bad_in_a_row = frames = 0
        start = time.perf_counter()
        n_batches = self.task.n_batches()
        bar = tqdm(total=n_batches, desc=f"epoch {epoch + 1}/{self.cfg.epochs}", unit="batch",
                   disable=not self.progress, dynamic_ncols=True, leave=False)
        for batch in self.task.batches(rng, generator):
            batch = to_device(batch, self.device)
            losses = self.task.loss(self.model, batch)
            loss = losses["loss"]
            ok = bool(torch.isfinite(loss))
            if ok:
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if self.cfg.grad_clip > 0:
                    norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
                    ok = bool(torch.isfinite(norm))
            if not ok:
                skipped += 1
                bad_in_a_row += 1
                if bad_in_a_row >= self.cfg.max_bad_steps:
                    bar.close()
                    raise TrainingError(
                        f"{bad_in_a_row} NaN/inf losses or gradients in a row in epoch {epoch + 1}; stopped. "
                        f"The last good state is kept in {self.run_dir} (check the data for NaNs, or lower the "
                        f"learning rate)")
                bar.update(1)
                continue
            bad_in_a_row = 0
            self.optimizer.step()
            steps += 1
            frames += self.task.frames(batch)
            for key, value in losses.items():
                totals[key] = totals.get(key, 0.0) + float(value.detach())
            bar.update(1)
            bar.set_postfix(loss=f"{totals['loss'] / steps:.4g}")
        bar.close()
        seconds = time.perf_counter() - start
        if not _finite(self.model):
            raise TrainingError(f"weights became NaN/inf in epoch {epoch + 1}; the last good state is kept")
        self.model.eval()
        test = self.task.evaluate(self.model)
        improved = math.isfinite(test["loss"]) and test["loss"] < self.best
        if improved:
            self.best, self.since_best = test["loss"], 0
            save_model(self.run_dir / MODEL_FILE, self.model, self.config,
                       self.meta | {"epoch": epoch + 1, "test": test, "device": str(self.device)})
        else:
            self.since_best += 1
        if math.isfinite(test["loss"]):
            self.schedule.step(test["loss"])
        train = {k: v / max(steps, 1) for k, v in totals.items()}
        return {"epoch": epoch + 1, "train": train, "test": test, "skipped_steps": skipped,
                "frames_per_s": frames / seconds if seconds > 0 else 0.0, "seconds": seconds,
                "lr": self.optimizer.param_groups[0]["lr"], "improved": improved}

    def _log(self, record: dict) -> None:
        epoch = record["epoch"]
        train, test = record["train"], record["test"]
        best = " (best)" if record["improved"] else ""
        skipped = f", {record['skipped_steps']} steps skipped" if record["skipped_steps"] else ""
        self.log(f"epoch {epoch}: train loss {train.get('loss', math.nan):.4g}, test loss {test['loss']:.4g}"
                 f"{best}, {record['frames_per_s']:.0f} frames/s{skipped}")
        if self.writer is None:
            return
        for key, value in train.items():
            self.writer.add_scalar(f"loss/train_{key}", value, epoch)
        for key, value in test.items():
            self.writer.add_scalar(f"eval/{key}", value, epoch)
        self.writer.add_scalar("loss/test", test["loss"], epoch)
        self.writer.add_scalar("perf/frames_per_s", record["frames_per_s"], epoch)
        self.writer.add_scalar("perf/lr", record["lr"], epoch)
        self.writer.add_scalar("perf/skipped_steps", record["skipped_steps"], epoch)
        self.writer.flush()
