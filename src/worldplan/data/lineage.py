"""What a model learned from: the lineage of its data, and the check that keeps a run random-only.

A dataset directory's lineage is its episode count and frames (steps), both by the policy that drove
them (``meta.policy``), and the sha256 of its episode list: each episode's file name, seed, policy,
start, length and the CRC-32 of each member of its archive (read from the zip's directory, so
nothing is decompressed), so data collected again under the same directory with other content has
another hash. A model's lineage is the directories it was trained on plus those of every model it
was built on (the VAE an MDRNN's data was encoded with, the MDRNN it was fine-tuned from, the world
model a head was fitted on), each directory once; ``complete`` is false where one of those models
predates lineages. Trainers write it into every checkpoint's ``meta["lineage"]`` and their
``eval.json``.

Random-only: a run declared so (``--random-only``, ``iterate.random_only``) refuses every episode
driven by a policy that reads the simulator (:data:`READS_THE_SIMULATOR`) and every model whose
lineage holds one, in one line, before it trains. The probe's labels, which also read the simulator,
are never learned from (they are for measuring), so they do not count.
"""

from __future__ import annotations

import hashlib
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from worldplan.tracks import refuse_test_tracks

READS_THE_SIMULATOR = frozenset({"expert", "noisy_expert"})  # collection policies that drive by the simulator's state


class NotRandomOnly(ValueError):
    """Data or a model that a random-only run may not learn from."""


def _members(path: Path) -> list[list]:
    with zipfile.ZipFile(path) as archive:
        return [[info.filename, info.CRC, info.file_size] for info in archive.infolist()]


def directory_lineage(directory: str, refs: list) -> dict[str, Any]:
    """The lineage of one dataset directory from its episode refs (path, meta)."""
    by_policy: dict[str, dict[str, int]] = {}
    digest = hashlib.sha256()
    for ref in refs:
        policy = str(ref.meta.get("policy"))
        counts = by_policy.setdefault(policy, {"episodes": 0, "frames": 0})
        counts["episodes"] += 1
        counts["frames"] += ref.length
        digest.update(repr([ref.path.name, ref.meta.get("seed"), policy, ref.meta.get("start"), ref.length,
                            _members(ref.path)]).encode())
    return {"dir": directory, "episodes": len(refs), "frames": sum(c["frames"] for c in by_policy.values()),
            "by_policy": dict(sorted(by_policy.items())), "sha256": digest.hexdigest()}


def dataset_lineage(dataset) -> dict[str, Any]:
    """The lineage of a :class:`~worldplan.data.dataset.Dataset`: {"data": [each directory's], "complete": True}."""
    groups: dict[Path, list] = {}
    for ref in dataset.episodes:
        groups.setdefault(ref.path.parent, []).append(ref)
    return {"data": [directory_lineage(str(directory), refs) for directory, refs in groups.items()], "complete": True}


def merged(own: dict[str, Any], parents: Iterable[dict[str, Any] | None]) -> dict[str, Any]:
    """``own`` data lineage joined with those of the models it was built on (None: a model that
    predates lineages, which makes the result incomplete); each directory once: where two models
    read it with other contents (a policy prior reads only the agent's episodes of it, the MDRNN
    all; a directory that grew in between), the entry of more episodes stands for it."""
    by_dir: dict[str, dict] = {}
    complete = own.get("complete", True)
    for lineage in (own, *parents):
        if lineage is None:
            complete = False
            continue
        complete = complete and lineage.get("complete", True)
        for entry in lineage["data"]:
            kept = by_dir.get(entry["dir"])
            if kept is None or entry["episodes"] > kept["episodes"]:
                by_dir[entry["dir"]] = entry
    return {"data": list(by_dir.values()), "complete": complete}


def totals(lineage: dict[str, Any]) -> dict[str, Any]:
    """{"episodes", "frames", "by_policy": {policy: {"episodes", "frames"}}, "random_only": True /
    False / None (not known: incomplete and no privileged policy seen)} over a lineage's directories."""
    by_policy: dict[str, dict[str, int]] = {}
    for entry in lineage["data"]:
        for policy, counts in entry["by_policy"].items():
            mine = by_policy.setdefault(policy, {"episodes": 0, "frames": 0})
            mine["episodes"] += counts["episodes"]
            mine["frames"] += counts["frames"]
    privileged = bool(READS_THE_SIMULATOR & set(by_policy))
    return {"episodes": sum(c["episodes"] for c in by_policy.values()),
            "frames": sum(c["frames"] for c in by_policy.values()), "by_policy": dict(sorted(by_policy.items())),
            "random_only": False if privileged else (True if lineage.get("complete", True) else None)}


def model_lineage(path: Path | str) -> dict[str, Any] | None:
    """The lineage a checkpoint carries (None for one trained before lineages)."""
    from worldplan.models.checkpoint import read_checkpoint

    return read_checkpoint(path).get("meta", {}).get("lineage")


def refuse_privileged_episodes(dataset, what: str) -> None:
    """NotRandomOnly when any episode of ``dataset`` was driven by a policy that reads the simulator."""
    for ref in dataset.episodes:
        if ref.meta.get("policy") in READS_THE_SIMULATOR:
            raise NotRandomOnly(f"{what} is random-only, and {ref.path} was driven by {ref.meta['policy']!r}, which "
                                f"reads the simulator")


def refuse_privileged_model(path: Path | str, what: str, log=print, lineage: dict[str, Any] | None = None) -> None:
    """NotRandomOnly when the checkpoint at ``path`` (whose ``lineage``, where already read) learned
    from a policy that reads the simulator; a checkpoint without a lineage is taken as declared,
    with a warning."""
    lineage = model_lineage(path) if lineage is None else lineage
    if lineage is None:
        log(f"warning: {path} predates lineages: {what} takes it as random-only, as declared")
        return
    privileged = sorted(READS_THE_SIMULATOR & set(totals(lineage)["by_policy"]))
    if privileged:
        raise NotRandomOnly(f"{what} is random-only, and {path} learned from episodes driven by {privileged[0]!r}, "
                            f"which reads the simulator")


def training_lineage(dataset, parents: Iterable[Path | str], random_only: bool = False, what: str = "this training",
                     log=print) -> dict[str, Any]:
    """What a model trained on ``dataset`` on top of the checkpoints ``parents`` learns from, its
    :func:`totals` under "totals"; with ``random_only``, NotRandomOnly (one line) first where any of
    them drove by or learned from the simulator's state."""
    parents = {Path(p): model_lineage(p) for p in parents}  # each checkpoint read once
    refuse_test_tracks((ref.meta.get("seed") for ref in dataset.episodes), "learning from")
    if random_only:
        refuse_privileged_episodes(dataset, what)
        for parent, known in parents.items():
            refuse_privileged_model(parent, what, log, known)
    lineage = merged(dataset_lineage(dataset), parents.values())
    return lineage | {"totals": totals(lineage)}
