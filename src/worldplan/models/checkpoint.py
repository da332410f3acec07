"""Self-describing checkpoints: the file carries the architecture, loading needs only the path.

A checkpoint is a plain dict of tensors and primitives (``kind``, ``arch``, ``state_dict``,
``config``, ``meta``), loaded with ``torch.load(weights_only=True)``, so opening a file never runs
code from it.
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from worldplan.files import write_atomic
from worldplan.models.mdrnn import MDRNN
from worldplan.models.vae import ConvVAE

FORMAT = "worldplan-checkpoint"
# the VAE each committed MDRNN learned from, for the files made before a checkpoint carried it
# (rewriting them would change the sha256 that every committed record names them by)
PARTNERS_FILE = Path(__file__).with_name("partners.json")
KINDS: dict[str, type[nn.Module]] = {"vae": ConvVAE, "mdrnn": MDRNN}


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the file and the problem."""


def _missing(path: Path) -> CheckpointError:
    """The error for a checkpoint path that is not a readable file, in the right words."""
    if path.is_dir():
        return CheckpointError(f"{path}: is a directory, not a checkpoint file")
    if path.is_symlink():
        return CheckpointError(f"{path}: is a broken symlink or a symlink loop")
    return CheckpointError(f"{path}: checkpoint does not exist")


def kind_of(model: nn.Module) -> str:
    for kind, cls in KINDS.items():
        if isinstance(model, cls):
            return kind
    raise TypeError(f"no checkpoint kind for {type(model).__name__}")


def save_model(path: Path | str, model: nn.Module, config: dict | None = None, meta: dict | None = None,
               dtype: torch.dtype | None = None) -> None:
    """Write ``model`` with its architecture (atomically: a crash never leaves half a file).
    ``dtype`` (e.g. torch.float16) stores the floating-point weights smaller; loading casts them
    back into the float32 model."""
    def stored(t: torch.Tensor) -> torch.Tensor:
        t = t.detach().cpu()
        return t.to(dtype) if dtype is not None and t.is_floating_point() else t

    buffer = io.BytesIO()
    torch.save({"format": FORMAT, "kind": kind_of(model), "arch": model.arch(),
                "state_dict": {k: stored(v) for k, v in model.state_dict().items()},
                "config": config or {}, "meta": meta or {}}, buffer)
    write_atomic(Path(path), buffer.getvalue())


@dataclass(frozen=True)
class ModelBytes:
    """A checkpoint file read into memory: what travels to workers that may not share the disk."""

    name: str  # the file it was read from, for messages
    data: bytes

    @classmethod
    def read(cls, path: Path | str) -> ModelBytes:
        path = Path(path)
        if not path.is_file():
            raise _missing(path)
        return cls(str(path), path.read_bytes())


Source = Path | str | ModelBytes


def read_checkpoint(source: Source) -> dict[str, Any]:
    """The raw checkpoint dict, checked for format; raises CheckpointError."""
    if isinstance(source, ModelBytes):
        path, stream = source.name, io.BytesIO(source.data)
    else:
        path = stream = Path(source)
        if not path.is_file():
            raise _missing(path)
    try:
        data = torch.load(stream, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a bad file: unpickling, zip, EOF
        # torch's own message may advise weights_only=False, unsafe for a file of unknown origin
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        if "weights_only" in reason or len(reason) > 200:
            reason = type(err).__name__
        raise CheckpointError(f"{path}: not a readable worldplan checkpoint ({reason}); it may be damaged or "
                              f"another kind of file") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a worldplan checkpoint")
    if data.get("kind") not in KINDS or not isinstance(data.get("arch"), dict) \
            or not isinstance(data.get("state_dict"), dict):
        raise CheckpointError(f"{path}: a damaged worldplan checkpoint (kind {data.get('kind')!r}, arch or weights "
                              f"missing or of the wrong type)")
    return data


def load_model(path: Source, kind: str | None = None, **expect: Any) -> nn.Module:
    """Rebuild the model stored at ``path`` from its own architecture, in eval mode.

    ``kind`` ('vae' or 'mdrnn') and ``expect`` (e.g. ``n_z=64``) are checked against the file, so
    a checkpoint of another architecture is refused with an error that names the difference."""
    data = read_checkpoint(path)
    path = path.name if isinstance(path, ModelBytes) else path
    if kind is not None and data["kind"] != kind:
        raise CheckpointError(f"{path}: holds a {data['kind']} model, expected a {kind}")
    for key, value in expect.items():
        if data["arch"].get(key) != value:
            raise CheckpointError(f"{path}: architecture mismatch: {key} is {data['arch'].get(key)!r} "
                                  f"in the file, {value!r} expected")
    try:
        model = KINDS[data["kind"]](**data["arch"])
    except (TypeError, ValueError, RuntimeError) as err:
        raise CheckpointError(f"{path}: its architecture {data['arch']} cannot be built ({err})") from None
    try:
        model.load_state_dict(data["state_dict"])
    except RuntimeError as err:
        first = str(err).strip().splitlines()
        raise CheckpointError(f"{path}: weights do not fit architecture {data['arch']}: "
                              f"{' '.join(line.strip() for line in first[:3])}") from None
    return model.eval()


def load_world_model(vae_path: Source, mdrnn_path: Source) -> tuple[ConvVAE, MDRNN]:
    """A VAE and an MDRNN that fit together (same N_z), or a CheckpointError saying why not."""
    vae = load_model(vae_path, "vae")
    mdrnn = load_model(mdrnn_path, "mdrnn", n_z=vae.n_z)
    return vae, mdrnn


def _sha256(source: Source) -> str:
    data = source.data if isinstance(source, ModelBytes) else ModelBytes.read(source).data
    return hashlib.sha256(data).hexdigest()


def partner_vae(mdrnn: Source) -> str | None:
    """The sha256 of the VAE whose latents ``mdrnn`` learned from: its checkpoint's
    ``meta.vae_sha256`` (written by ``train-mdrnn`` and ``train-value``), else the committed
    table for older files; None where neither knows."""
    recorded = read_checkpoint(mdrnn).get("meta", {}).get("vae_sha256")
    if recorded:
        return recorded
    table = json.loads(PARTNERS_FILE.read_text()) if PARTNERS_FILE.is_file() else {}
    return table.get(_sha256(mdrnn))


def check_partner(vae: Source, mdrnn: Source) -> str | None:
    """Refuse an MDRNN with a VAE other than the one its training data was encoded with (a
    CheckpointError in one line); returns a warning where the MDRNN does not say which VAE."""
    def name(source: Source) -> str:
        return source.name if isinstance(source, ModelBytes) else str(source)

    wanted = partner_vae(mdrnn)
    if wanted is None:
        return f"{name(mdrnn)} does not record the VAE it learned from; it is taken to fit {name(vae)}"
    given = _sha256(vae)
    if given != wanted:
        raise CheckpointError(f"{name(mdrnn)} learned from the latents of a VAE with sha256 {wanted[:12]}..., not "
                              f"{name(vae)} ({given[:12]}...); give its own VAE, or --accept-vae to plan with "
                              f"this one anyway")
    return None
