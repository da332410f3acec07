import os

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from worldplan.config import load_config  # noqa: E402
from worldplan.env import make_env  # noqa: E402


@pytest.fixture
def cfg():
    """The tiny preset, as every smoke test uses it."""
    return load_config("tiny")


@pytest.fixture
def env(cfg):
    env = make_env(cfg.env)
    yield env
    env.close()
