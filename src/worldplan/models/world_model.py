"""A world model is one thing in one directory: the ConvVAE (vision) and the MDRNN with its heads
(next latent, reward, terminal, and the value and policy heads where trained), named by one manifest.

``DIR/model.json``::

    {"format": "worldplan-model", "name": "road8-round1",
     "parts": {"vae": {"file": "vae.pt", "sha256": "...", "bytes": 17798433},
               "mdrnn": {"file": "mdrnn.pt", "sha256": "...", "bytes": 6686341}},
     "arch": {"vae": {"n_z": 64, ...}, "mdrnn": {"hidden": 512, ...}},
     "heads": ["next_latent", "reward", "terminal", "value"],
     "planners": {"rhea": "rhea.toml", "rmhc": "rmhc.toml"}, "card": "CARD.md", "lineage": "lineage.json"}

A part's ``file`` is relative to the directory and may lie in another model's directory (a model
that kept its parent's VAE names ``../parent/vae.pt``). Loading checks each part's sha256 against the
manifest, so a model directory is what its manifest says or a one-line error. A directory without a
manifest that holds ``vae.pt`` and ``mdrnn.pt`` reads as a model too (the directories made before
manifests). Inside a run (an iterate round's MDRNN beside the VAE it kept) the parts may be named
without a directory; on the command line a model is always a directory (``--model DIR``).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from worldplan.files import shown_path, write_json_atomic
from worldplan.models.checkpoint import CheckpointError, ModelBytes, check_partner, load_world_model, read_checkpoint
from worldplan.models.mdrnn import MDRNN
from worldplan.models.vae import ConvVAE

MANIFEST = "model.json"
FORMAT = "worldplan-model"
PARTS = ("vae", "mdrnn")
PART_FILES = {"vae": "vae.pt", "mdrnn": "mdrnn.pt"}  # each part's file in a kept or shipped model directory


@dataclass(frozen=True)
class ModelFiles:
    """Where a world model's parts lie on disk, and the directory that names them (None for parts
    named inside a run, e.g. an iterate round's MDRNN beside the VAE it kept)."""

    vae: Path
    mdrnn: Path
    folder: Path | None = None

    @property
    def name(self) -> str:
        """The manifest's name, else the directory's (or the MDRNN file's) name."""
        if self.folder is not None:
            manifest = read_manifest(self.folder)
            return (manifest or {}).get("name") or self.folder.name
        return shown_path(self.mdrnn)

    def planner_file(self, planner: str) -> Path | None:
        """The planner parameters tuned for this model (``planners`` in the manifest, else
        ``DIR/<planner>.toml``), None where it has none or no directory."""
        if self.folder is None:
            return None
        manifest = read_manifest(self.folder) or {}
        named = manifest.get("planners", {}).get(planner) if manifest else f"{planner}.toml"
        path = self.folder / named if named else None
        return path if path is not None and path.is_file() else None

    def paths(self) -> dict[str, Path]:
        """{"vae": path, "mdrnn": path}: a run's inputs, checked when it resumes."""
        return {"vae": self.vae, "mdrnn": self.mdrnn}

    def recorded(self) -> dict[str, str]:
        """{"vae", "mdrnn"}: the parts as a record (an iterate round's entry) keeps them."""
        return {part: str(path) for part, path in self.paths().items()}

    @staticmethod
    def of_record(entry: dict, vae: Path | None = None) -> ModelFiles:
        """The parts a record names (:meth:`recorded`); ``vae`` where it names no VAE (a round that
        kept the given one, in records from before rounds named it)."""
        return ModelFiles(Path(entry.get("vae", vae)), Path(entry["mdrnn"]))

    def with_mdrnn(self, mdrnn: Path) -> ModelFiles:
        """The same VAE with another MDRNN (a head fitted on it, a round fine-tuned from it)."""
        return ModelFiles(self.vae, Path(mdrnn))

    def shown(self) -> dict[str, str]:
        """{"vae", "mdrnn"}: the parts' paths as records write them (relative where they can be)."""
        return {part: shown_path(path) for part, path in self.paths().items()}

    def read(self) -> ModelPayload:
        """The parts' bytes, checked against the manifest's sha256: what workers load."""
        payload = ModelPayload(ModelBytes.read(self.vae), ModelBytes.read(self.mdrnn))
        if self.folder is not None:
            manifest = read_manifest(self.folder)
            for part, data in zip(PARTS, (payload.vae, payload.mdrnn), strict=True):
                wanted = (manifest or {}).get("parts", {}).get(part, {}).get("sha256")
                if wanted and hashlib.sha256(data.data).hexdigest() != wanted:
                    raise CheckpointError(f"{data.name}: its sha256 is not the one {self.folder / MANIFEST} names "
                                          f"for the {part} ({wanted[:12]}...): the file was changed or replaced")
        return payload

    def load(self) -> WorldModel:
        return self.read().load(self)

    def partner_warning(self) -> str | None:
        """One line where the MDRNN's data was encoded by another VAE than this model's, else None."""
        return check_partner(self.vae, self.mdrnn)

    def same_parts(self, other: ModelFiles) -> bool:
        """Whether both name the same VAE and MDRNN files (wherever their directories are)."""
        return self.vae.resolve() == other.vae.resolve() and self.mdrnn.resolve() == other.mdrnn.resolve()


@dataclass(frozen=True)
class ModelPayload:
    """A world model's parts read into memory: what travels to workers that may not share the disk,
    and the bytes a record's sha256 are taken of."""

    vae: ModelBytes
    mdrnn: ModelBytes

    def load(self, files: ModelFiles | None = None) -> WorldModel:
        """The parts loaded and checked to fit together (a CheckpointError in one line where not)."""
        vae, mdrnn = load_world_model(self.vae, self.mdrnn)
        return WorldModel(vae, mdrnn, files)

    def hashes(self) -> dict[str, str]:
        """{"vae_sha256", "mdrnn_sha256"}: which weights a run used, whatever their paths are called later."""
        return {f"{part}_sha256": hashlib.sha256(data.data).hexdigest()
                for part, data in (("vae", self.vae), ("mdrnn", self.mdrnn))}


@dataclass
class WorldModel:
    """The parts of one world model, loaded, and where they came from."""

    vae: ConvVAE
    mdrnn: MDRNN
    files: ModelFiles | None = None

    @property
    def n_z(self) -> int:
        return self.mdrnn.n_z

    @property
    def hidden(self) -> int:
        return self.mdrnn.hidden


def read_manifest(folder: Path) -> dict | None:
    """``folder/model.json``, checked for format; None where the folder has none."""
    path = Path(folder) / MANIFEST
    if not path.is_file():
        return None
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{path}: not a readable model manifest ({err})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT or \
            not all(isinstance(manifest.get("parts", {}).get(p, {}).get("file"), str) for p in PARTS):
        raise CheckpointError(f"{path}: not a worldplan model manifest (format {FORMAT!r} with parts vae and mdrnn)")
    return manifest


def model_files(folder: Path | str) -> ModelFiles:
    """The model in ``folder``: its manifest's parts, or ``vae.pt`` and ``mdrnn.pt`` where it has no
    manifest; a CheckpointError in one line where it is neither."""
    folder = Path(folder)
    if folder.is_file():
        raise CheckpointError(f"{folder}: is a file; --model takes a model directory (with {MANIFEST}, or vae.pt "
                              f"and mdrnn.pt)")
    if not folder.is_dir():
        raise CheckpointError(f"{folder}: no such model directory")
    manifest = read_manifest(folder)
    if manifest is None:
        if all((folder / name).is_file() for name in PART_FILES.values()):
            return ModelFiles(*(folder / name for name in PART_FILES.values()), folder)
        raise CheckpointError(f"{folder}: holds no {MANIFEST} and not both vae.pt and mdrnn.pt")
    files = {p: Path(os.path.normpath(folder / manifest["parts"][p]["file"])) for p in PARTS}
    for part, path in files.items():
        if not path.is_file():
            hint = " (a retired or candidate model: `worldplan restore-model NAME` brings its " \
                   "weights back)" if "benchmarks/models" in path.resolve().as_posix() else ""
            raise CheckpointError(f"{folder / MANIFEST} names the {part} {manifest['parts'][part]['file']}, which is "
                                  f"not there{hint}")
    return ModelFiles(files["vae"], files["mdrnn"], folder)


def heads(mdrnn: MDRNN) -> list[str]:
    """The MDRNN's heads by name."""
    optional = {"value": mdrnn.value_head, "policy": mdrnn.policy_head}
    return ["next_latent", "reward", "terminal"] + [name for name, head in optional.items() if head is not None]


def build_manifest(folder: Path, parts: dict[str, tuple[str, bytes]], name: str, present: set[str]) -> dict:
    """The manifest of a model directory ``folder`` whose parts are ``{"vae": (file, bytes), "mdrnn":
    (file, bytes)}`` (files relative to ``folder``) and which holds the files named ``present``:
    the parts' sha256, sizes and architectures, the heads, and its planner files, card and lineage."""
    entries, arch, loaded = {}, {}, {}
    for part in PARTS:
        file, data = parts[part]
        entries[part] = {"file": file, "sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
        arch[part] = read_checkpoint(ModelBytes(f"{folder}/{file}", data))["arch"]
        loaded[part] = ModelBytes(f"{folder}/{file}", data)
    _, mdrnn = load_world_model(loaded["vae"], loaded["mdrnn"])
    manifest = {"format": FORMAT, "name": name, "parts": entries, "arch": arch, "heads": heads(mdrnn),
                "planners": {p: f"{p}.toml" for p in ("rhea", "rmhc") if f"{p}.toml" in present}}
    return manifest | {key: file for key, file in (("card", "CARD.md"), ("lineage", "lineage.json")) if file in present}


def write_manifest(folder: Path, vae: Path, mdrnn: Path, name: str | None = None) -> dict:
    """Write ``folder/model.json`` for the parts ``vae`` and ``mdrnn`` (files in ``folder`` or beside
    it) and the planner files, card and lineage the folder holds; returns the manifest."""
    folder = Path(folder)
    parts = {part: (_relative(Path(path), folder), Path(path).read_bytes())
             for part, path in zip(PARTS, (vae, mdrnn), strict=True)}
    manifest = build_manifest(folder, parts, name or folder.name, {p.name for p in folder.iterdir()})
    write_json_atomic(folder / MANIFEST, manifest, indent=1)
    return manifest


def _relative(path: Path, folder: Path) -> str:
    """``path`` relative to ``folder`` (``../other/vae.pt`` for a part kept in another directory)."""
    return Path(os.path.relpath(path.resolve(), folder.resolve())).as_posix()
