"""A script under benchmarks/ as a module, for the tests that call its functions."""

import importlib.util
import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def script_path(name: str) -> Path:
    """benchmarks/<kind>/<name>.py: the one script of that name, whichever folder holds it."""
    found = sorted(BENCHMARKS.rglob(f"{name}.py"))
    if len(found) != 1:
        raise FileNotFoundError(f"{len(found)} scripts named {name}.py under {BENCHMARKS}")
    return found[0]


def load_script(name: str):
    """benchmarks/<kind>/<name>.py as a module (its functions, without running main)."""
    path = script_path(name)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # where its dataclasses look themselves up
    spec.loader.exec_module(module)
    return module
