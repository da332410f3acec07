"""TensorBoard scalars for a run directory (``loss/*``, ``eval/*``, ``perf/*`` namespaces)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def open_writer(run_dir: Path) -> Iterator:
    """A TensorBoard SummaryWriter logging into ``run_dir/tb``, closed on exit."""
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(log_dir=str(Path(run_dir) / "tb"))
    try:
        yield writer
    finally:
        writer.close()
