"""Resolving a :class:`~worldplan.config.schema.Config`: presets, TOML files (with ``include``) and
dotted overrides, each value checked against the schema, then the keys checked together (the
planner's budget among them)."""

from __future__ import annotations

import codecs
import copy
import dataclasses
import difflib
import errno
import math
import sys
import tomllib
import typing
from importlib import resources
from pathlib import Path
from typing import Any

from worldplan.config.schema import Config, ConfigError
from worldplan.planning.budget import ModelSizes, check_planner_budget

# ----------------------------------------------------------------------------------------------
# Validation


def _sections() -> dict[str, type]:
    return {f.name: typing.get_type_hints(Config)[f.name] for f in dataclasses.fields(Config)}


def _suggest(name: str, options: list[str]) -> str:
    close = difflib.get_close_matches(name, options, n=1)
    return f" (did you mean {close[0]}?)" if close else ""


def _check_value(key: str, f: dataclasses.Field, kind: Any, value: Any) -> Any:
    """Return ``value`` converted to the field's type, or raise ConfigError naming ``key``."""
    meta = f.metadata
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key}: expected a finite number, got {value!r}")
    elif kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
    elif kind is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table like {{a = 0.5, b = 0.5}}, got {value!r}")
        out = {}
        for k, v in value.items():
            if meta["keys"] and k not in meta["keys"]:
                raise ConfigError(f"{key}.{k}: unknown name; choose from {', '.join(meta['keys'])}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"{key}.{k}: expected a finite non-negative number, got {v!r}")
            if meta["high"] is not None and v > meta["high"]:
                raise ConfigError(f"{key}.{k}: {v!r} is above the maximum {meta['high']:g}")
            out[k] = float(v)
        if meta["proportions"] and (not out or sum(out.values()) <= 0):
            raise ConfigError(f"{key}: proportions must not all be zero")
        return out
    else:  # pragma: no cover - a programming error, not a user error
        raise TypeError(f"{key}: unsupported config type {kind}")
    if meta["choices"] is not None and value not in meta["choices"]:
        options = ", ".join(str(c) for c in meta["choices"])
        raise ConfigError(f"{key}: {value!r} is not one of {options}")
    if meta["low"] is not None and value < meta["low"]:
        raise ConfigError(f"{key}: {value!r} is below the minimum {meta['low']}")
    if meta["high"] is not None and value > meta["high"]:
        raise ConfigError(f"{key}: {value!r} is above the maximum {meta['high']}")
    return value


# keys that are gone -> the key that replaced them: an older file's empty value reads as nothing, a set one is
# refused in one line that names its successor
RETIRED = {"collect.agent_vae": "collect.agent_model", "collect.agent_mdrnn": "collect.agent_model"}


def _apply(cfg: Config, key: str, value: Any) -> None:
    if key in RETIRED:
        if value in ("", None):
            return
        raise ConfigError(f"{key} is gone: give {RETIRED[key]}, the agent's model directory (model.json; a trainer's "
                          f"run directory is one), instead of its VAE and MDRNN files")
    section, _, name = key.partition(".")
    sections = _sections()
    if section not in sections:
        raise ConfigError(f"unknown section {section!r} in {key!r}{_suggest(section, list(sections))}")
    cls = sections[section]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if name not in fields:
        full = [f"{section}.{n}" for n in fields]
        raise ConfigError(f"unknown key {key!r}{_suggest(key, full)}")
    kind = typing.get_type_hints(cls)[name]
    setattr(getattr(cfg, section), name, _check_value(key, fields[name], kind, value))


def apply_table(cfg: Config, table: dict[str, Any], source: str) -> None:
    """Overlay a nested ``{section: {key: value}}`` table (a preset or a config file) onto ``cfg``."""
    for section, values in table.items():
        if not isinstance(values, dict):
            raise ConfigError(f"{source}: {section!r} must be a table [{section}]")
        for name, value in values.items():
            try:
                _apply(cfg, f"{section}.{name}", value)
            except ConfigError as err:
                raise ConfigError(f"{source}: {err}") from None


def parse_override(text: str) -> tuple[str, Any]:
    """``'collect.max_steps=200'`` -> ``('collect.max_steps', 200)``; values use TOML syntax and
    a bare word is taken as a string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or "." not in key:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def preset_names() -> list[str]:
    return sorted(p.name.removesuffix(".toml") for p in resources.files("worldplan.presets").iterdir()
                  if p.name.endswith(".toml"))


def _read_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: not valid TOML ({err})") from None


def read_config_text(path: Path, included_by: Path | None = None) -> str:
    """The text of a config file, or a one-line ConfigError in the right words: it does not exist,
    is a directory, is a symlink loop or a broken symlink, cannot be read, or is not UTF-8 text."""
    path = Path(path)
    try:
        data = path.read_bytes()
        if data.startswith(codecs.BOM_UTF8):  # as some editors save UTF-8; TOML has no place for it
            print(f"warning: config file {str(path)!r} begins with a UTF-8 byte-order mark; read without it",
                  file=sys.stderr)
            data = data[len(codecs.BOM_UTF8):]
        return data.decode("utf-8")
    except IsADirectoryError:
        reason = "is a directory, not a file"
    except FileNotFoundError:
        reason = "is a broken symlink" if path.is_symlink() else "does not exist"
    except PermissionError:
        reason = "cannot be read (permission denied)"
    except UnicodeDecodeError as err:
        reason = f"is not UTF-8 text (byte {err.start} is 0x{data[err.start]:02x}); TOML files are UTF-8"
    except OSError as err:
        reason = "is a symlink loop" if err.errno == errno.ELOOP else f"cannot be read ({err.strerror or err})"
    where = f" (included by {str(included_by)!r})" if included_by else ""
    raise ConfigError(f"config file {str(path)!r} {reason}{where}")


def _apply_config_file(cfg: Config, path: Path, including: tuple[Path, ...]) -> None:
    """Overlay a config file onto ``cfg``: first the files its top-level ``include = [...]`` names
    (paths relative to it, in order; e.g. the planner parameters a recipe plans with), then its own
    tables."""
    text = read_config_text(path, including[-1] if including else None)
    if path.resolve() in {p.resolve() for p in including}:
        raise ConfigError(f"{path}: includes itself ({' -> '.join(map(str, (*including, path)))})")
    table = _read_toml(text, str(path))
    includes = table.pop("include", [])
    if not (isinstance(includes, list) and all(isinstance(i, str) for i in includes)):
        raise ConfigError(f"{path}: include must be a list of file names, e.g. include = [\"rhea.toml\"]")
    for name in includes:
        _apply_config_file(cfg, path.parent / name, (*including, path))
    apply_table(cfg, table, str(path))


def load_config(preset: str | None = None, config_file: str | Path | None = None,
                overrides: list[str] | tuple[str, ...] = (), base_file: str | Path | None = None,
                cross_field: bool = True) -> Config:
    """Resolve a Config from defaults, a named preset, a TOML file and ``key=value`` overrides.
    ``base_file`` (e.g. the tuned planner parameters of the shipped model) goes between the
    defaults and the preset. A config file may ``include`` others (:func:`_apply_config_file`).
    ``cross_field = False`` checks each key and value alone (a recipe's stage whose config file an
    earlier stage writes), not how they go together."""
    cfg = Config()
    if base_file is not None:
        apply_table(cfg, _read_toml(read_config_text(Path(base_file)), str(base_file)), str(base_file))
    if preset is not None:
        if preset not in preset_names():
            raise ConfigError(f"unknown preset {preset!r}; choose from {', '.join(preset_names())}")
        text = resources.files("worldplan.presets").joinpath(f"{preset}.toml").read_text()
        apply_table(cfg, _read_toml(text, f"preset {preset}"), f"preset {preset}")
    if config_file is not None:
        _apply_config_file(cfg, Path(config_file), ())
    for text in overrides:
        key, value = parse_override(text)
        _apply(cfg, key, value)
    if cross_field:
        _check_cross_field(cfg)
    return cfg


def with_overrides(cfg: Config, overrides: list[str] | tuple[str, ...]) -> Config:
    """A copy of ``cfg`` with ``section.key=value`` overrides applied (as ``--set`` applies them) and
    the keys checked together; ``cfg`` itself is left as it was."""
    changed = copy.deepcopy(cfg)
    for text in overrides:
        _apply(changed, *parse_override(text))
    _check_cross_field(changed)
    return changed


def _check_cross_field(cfg: Config) -> None:
    check_planner_budget(cfg.planner, ModelSizes.configured(cfg))
    if cfg.planner.imagined_latent == "mean" and cfg.planner.temperature > 0:
        raise ConfigError(f"planner.imagined_latent = 'mean' imagines the mixture's mean at temperature 0, but "
                          f"planner.temperature is {cfg.planner.temperature} (sampling draws a component)")
    c = cfg.collect
    uses_agent = c.policy == "agent" or (c.policy == "mixed" and c.mix.get("agent", 0) > 0)
    if uses_agent and not c.agent_model:
        raise ConfigError("collect.agent_model must name a model directory for the 'agent' policy")


def config_from_toml(text: str, source: str) -> Config:
    """Rebuild a Config written by :meth:`Config.to_toml` (e.g. a dataset's ``config.toml``)."""
    cfg = Config()
    apply_table(cfg, _read_toml(text, source), source)
    return cfg


def describe(cls: type) -> list[tuple[str, str, Any, str]]:
    """``(name, type, default, doc)`` rows of one config section, for ``worldplan config``."""
    rows = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        rows.append((f.name, hints[f.name].__name__, default, f.metadata.get("doc", "")))
    return rows


def first_difference(old: Config, new: Config, sections: tuple[str, ...],
                     ignore: tuple[str, ...] = ()) -> tuple[str, Any, Any] | None:
    """The first dotted key of ``sections`` (not in ``ignore``) whose value differs between two
    configs, with its old and new values; None where they agree."""
    old_values, new_values = old.to_dict(), new.to_dict()
    for section in sections:
        for key, value in new_values[section].items():
            if f"{section}.{key}" not in ignore and old_values[section][key] != value:
                return f"{section}.{key}", old_values[section][key], value
    return None
