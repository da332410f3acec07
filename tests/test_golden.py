"""The agent's behaviour, pinned: the first 50 actions of the shipped agent on track 5001 in float32,
and of a tiny random-weight model in every precision this CPU plans in, against committed references
(tests/golden_actions.json). A change in planning/, env/ or models/ that moves one action fails here;
if the move is meant, say so in the commit and write the references again on each kind of CPU:

    python tests/test_golden.py --write       # this CPU's references; commit tests/golden_actions.json

Float rounding differs between CPU kinds (AVX2 against AVX-512 kernels) and between precisions (int8
with 7-bit activations without VNNI, 8-bit with it), and one rounding can flip a tournament, so each
reference is kept per precision and per kind of CPU; a kind or precision with no reference yet skips
and says how to write one. Planning runs in one thread, as the benchmark's workers do.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from worldplan import pretrained
from worldplan.config import load_config
from worldplan.env import make_env
from worldplan.evaluation.episode import run_episode
from worldplan.models.mdrnn import MDRNN
from worldplan.models.vae import ConvVAE
from worldplan.models.world_model import WorldModel, model_files
from worldplan.planning.agent import load_agent, seeded_agent
from worldplan.planning.precision import cpu_info, int8_reduce_range, supported
from worldplan.planning.simulated_env import SimulatedEnv

REFERENCES = Path(__file__).with_name("golden_actions.json")
STEPS = 50
TRACK = 5001
TOLERANCE = 1e-4  # largest difference allowed in any action component (steer, gas, brake)


def cpu_kind() -> str:
    """The family of kernels this CPU runs: what float rounding depends on."""
    flags = cpu_info()[1]
    return "avx512" if "avx512f" in flags else "avx2" if "avx2" in flags else "other"


def precision_names() -> list[str]:
    """The precisions this CPU plans in, int8 named by its activations' bits."""
    names = ["float32"]
    if supported("int8"):
        names.append("int8-7bit" if int8_reduce_range() else "int8-8bit")
    if supported("bfloat16"):
        names.append("bfloat16")
    return names


def _drive(agent, cfg) -> list[list[float]]:
    """The agent's first STEPS actions on TRACK, planned in one thread."""
    actions: list[list[float]] = []
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    env = make_env(cfg.env)
    try:
        run_episode(env, agent, TRACK, STEPS, on_step=lambda t, frame, action: actions.append(action.tolist()))
    finally:
        env.close()
        torch.set_num_threads(threads)
    return actions


def shipped_actions() -> list[list[float]]:
    cfg = load_config(base_file=pretrained.tuned_planner("rhea"), overrides=["planner.precision='float32'"])
    return _drive(load_agent(model_files(pretrained.FOLDER), cfg.planner), cfg)


def tiny_actions(precision: str) -> list[list[float]]:
    """A tiny model of fixed random weights planned by the tiny preset's RHEA in ``precision``."""
    cfg = load_config("tiny", overrides=[f"planner.precision='{precision.split('-')[0]}'", "planner.name='rhea'"])
    torch.manual_seed(0)
    vae, mdrnn = ConvVAE(32).eval(), MDRNN(32, 16, 3).eval()
    return _drive(seeded_agent(WorldModel(vae, mdrnn), SimulatedEnv(mdrnn, cfg.planner.temperature,
                                                                    cfg.planner.precision), cfg.planner), cfg)


def _reference(key: str) -> list[list[float]]:
    kind = cpu_kind()
    refs = json.loads(REFERENCES.read_text()) if REFERENCES.is_file() else {}
    if key not in refs.get(kind, {}):
        pytest.skip(f"no reference for {key} on a {kind} CPU yet: `python tests/test_golden.py --write` on one, "
                    f"then commit {REFERENCES.name}")
    return refs[kind][key]


def _assert_same(actions, reference, what):
    got, want = np.array(actions), np.array(reference)
    assert got.shape == want.shape == (STEPS, 3), (got.shape, want.shape)
    moved = np.flatnonzero(np.abs(got - want).max(axis=1) > TOLERANCE)
    assert not len(moved), (f"{what}: action {moved[0]} moved from {want[moved[0]].tolist()} to "
                            f"{got[moved[0]].tolist()} ({len(moved)} of {STEPS} moved); if meant, say so and "
                            f"run python tests/test_golden.py --write")


@pytest.mark.skipif(not pretrained.available(), reason="no shipped model")
def test_the_shipped_agent_drives_its_first_50_actions_as_recorded():
    _assert_same(shipped_actions(), _reference("shipped-float32"), f"the shipped agent on track {TRACK}, float32")


@pytest.mark.parametrize("precision", ["float32", "int8-7bit", "int8-8bit", "bfloat16"])
def test_a_tiny_model_plans_its_first_50_actions_as_recorded(precision):
    if precision not in precision_names():
        pytest.skip(f"this CPU does not plan in {precision}")
    _assert_same(tiny_actions(precision), _reference(f"tiny-{precision}"), f"the tiny model, {precision}")


def test_the_references_are_50_actions_in_range():
    refs = json.loads(REFERENCES.read_text())
    assert refs, "no references"
    for kind, table in refs.items():
        for key, actions in table.items():
            a = np.array(actions)
            assert a.shape == (STEPS, 3), (kind, key)
            assert (np.abs(a[:, 0]) <= 1).all() and (a[:, 1:] >= 0).all() and (a[:, 1:] <= 1).all(), (kind, key)


def write() -> None:
    """Record this CPU kind's references (the others' are kept)."""
    refs = json.loads(REFERENCES.read_text()) if REFERENCES.is_file() else {}
    table = {"shipped-float32": shipped_actions()} | {f"tiny-{p}": tiny_actions(p) for p in precision_names()}
    refs[cpu_kind()] = {key: [[round(x, 6) for x in a] for a in actions] for key, actions in table.items()}
    REFERENCES.write_text(json.dumps(refs, indent=1) + "\n")
    print(f"wrote {', '.join(table)} for a {cpu_kind()} CPU into {REFERENCES}")


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/test_golden.py --write")
    write()
