"""A run directory's record of its work: the settings and the input files it was made with,
checked when the same command resumes it, so work made under other settings or from other files
is never mixed in."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from worldplan.config import Config, ConfigError, config_from_toml, first_difference
from worldplan.files import hold_run_directory, sha256_file, write_atomic


def _value(cfg: Config, dotted: str) -> Any:
    section, key = dotted.split(".")
    return getattr(getattr(cfg, section), key)


INPUTS = "inputs.json"  # the sha256 of the files a run's work was made from


def check_run_inputs(directory: Path, inputs: dict[str, Path]) -> None:
    """Refuse to resume work in ``directory`` made from other files: ``inputs`` names each file
    the work reads by its role (``{"vae": path, "mdrnn": path}``); their sha256 are kept in
    ``inputs.json`` (roles added later are recorded when first given). Raises ConfigError."""
    path = Path(directory) / INPUTS
    given = {role: sha256_file(file) for role, file in inputs.items() if Path(file).is_file()}  # else: the loader says
    try:
        recorded = json.loads(path.read_text()) if path.exists() else {}
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise ConfigError(f"{path} is damaged; move it away, or use another --out") from None
    for role, digest in given.items():
        if recorded.get(role, digest) != digest:
            raise ConfigError(f"{directory} holds work made from a {role} with sha256 {recorded[role][:12]}..., not "
                              f"{inputs[role]} ({digest[:12]}...); use another --out, or the same files to resume")
    if not given.items() <= recorded.items():
        write_atomic(path, (json.dumps(recorded | given, indent=2) + "\n").encode())


def check_and_write_run_config(directory: Path, cfg: Config, sections: tuple[str, ...],
                               resumable: tuple[str, ...] = (), growable: tuple[str, ...] = (),
                               inputs: dict[str, Path] | None = None) -> None:
    """Become the one writer of ``directory`` (:func:`~worldplan.files.hold_run_directory`),
    refuse to resume work there under other settings, then record them in ``config.toml``.

    ``sections`` define the work and are compared; dotted keys in ``resumable`` (workers, a
    renderer that draws the same frames) may change; keys in ``growable`` (``benchmark.trials``,
    ``collect.episodes``) may grow, asking for more of the same work, but not shrink. The file is
    written when new and rewritten only when a growable key grew, so it always describes the work
    the directory holds. ``inputs`` (role -> file) are the files the work reads, checked by
    :func:`check_run_inputs`. Raises ConfigError naming the first differing key."""
    hold_run_directory(directory)
    if inputs:
        check_run_inputs(directory, inputs)
    path = Path(directory) / "config.toml"
    if path.exists():
        try:
            text = path.read_bytes().decode("utf-8")
        except UnicodeDecodeError:
            raise ConfigError(f"{path} is not a text file; move it away, or use another --out") from None
        old = config_from_toml(text, str(path))
        differs = first_difference(old, cfg, sections, resumable + growable)
        if differs:
            key, was, now = differs
            raise ConfigError(f"{directory} holds work made with {key} = {was!r}, not {now!r}; use another --out, "
                              f"or the same settings to resume")
        for key in growable:
            if _value(cfg, key) < _value(old, key):
                raise ConfigError(f"{directory} holds work of {key} = {_value(old, key)!r}, not "
                                  f"{_value(cfg, key)!r}; ask for {_value(old, key)!r} or more to resume it, or "
                                  f"use another --out")
        if first_difference(old, cfg, sections, resumable) is None:
            return  # the same work (only how it is run may differ): the record stands as written
    write_atomic(path, cfg.to_toml().encode())
