import os

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from worldplan.executors import usable_cores  # noqa: E402 (does not load torch)

if os.environ.get("PYTEST_XDIST_WORKER"):  # a test process of several: its share of the cores, set before torch loads
    _share = str(max(1, usable_cores() // int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))))
    for _name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # oversubscribed OpenMP threads spin: a test ran 4x slower
        os.environ.setdefault(_name, _share)

from worldplan.config import load_config  # noqa: E402
from worldplan.env import make_env  # noqa: E402
from worldplan.files import release_run_directories  # noqa: E402


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: a test process for each core this process may run on (not every core the
    machine has, as a container limited to a few would otherwise start dozens), at most 8."""
    return min(usable_cores(), 8)


# The files that take longest (seconds each, on 2 busy cores, 2026-12-24), run first so that the test
# processes end together: each file stays in one process (--dist loadfile), and one of these drawn
# last kept a process busy for minutes after the other had finished.
HEAVY_FIRST = ("test_iterate.py", "test_training.py", "test_collector.py", "test_benchmark_scripts.py",
               "test_ship_model.py", "test_env.py", "test_run_records.py", "test_executors.py", "test_tune.py",
               "test_signals.py", "test_golden.py", "test_ppo.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file's tests in order


@pytest.fixture(autouse=True)
def _one_writer_per_test():
    """A library call holds its run directory until the command ends (the CLI releases them); a test
    is one command."""
    yield
    release_run_directories()


@pytest.fixture
def cfg():
    """The tiny preset, as every smoke test uses it."""
    return load_config("tiny")


@pytest.fixture
def env(cfg):
    env = make_env(cfg.env)
    yield env
    env.close()


@pytest.fixture(scope="session")
def tiny_checkpoints(tmp_path_factory):
    """A tiny random-weight VAE and MDRNN on disk: (vae path, mdrnn path), for agent smoke tests."""
    import torch

    from worldplan.files import sha256_file
    from worldplan.models.checkpoint import save_model
    from worldplan.models.mdrnn import MDRNN
    from worldplan.models.vae import ConvVAE

    root = tmp_path_factory.mktemp("tiny_checkpoints")
    torch.manual_seed(0)
    save_model(root / "vae.pt", ConvVAE(32))
    save_model(root / "mdrnn.pt", MDRNN(32, 16, 3), meta={"vae_sha256": sha256_file(root / "vae.pt")})
    return root / "vae.pt", root / "mdrnn.pt"
