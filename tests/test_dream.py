import numpy as np
import pytest
import torch

from worldplan.evaluation.dream import dream, keyboard_dream, scripted_actions
from worldplan.evaluation.video import write_video
from worldplan.models.mdrnn import MDRNN
from worldplan.models.vae import ConvVAE
from worldplan.models.world_model import WorldModel


@pytest.fixture
def model():
    torch.manual_seed(0)
    return WorldModel(ConvVAE(32).eval(), MDRNN(32, 16, 3).eval())


FRAME = np.random.default_rng(0).integers(0, 256, (64, 64, 3), dtype=np.uint8)


def test_scripted_dream_is_seeded_and_decodes_frames(model, tmp_path):
    actions = scripted_actions("slalom", 15)
    frames, rewards = dream(model, FRAME, actions, 1.0, torch.Generator().manual_seed(3))
    again, _ = dream(model, FRAME, actions, 1.0, torch.Generator().manual_seed(3))
    assert frames.shape == (15, 64, 64, 3) and frames.dtype == np.uint8 and rewards.shape == (15,)
    assert np.array_equal(frames, again)
    path = write_video(list(frames), tmp_path / "d.gif")
    assert path.stat().st_size > 0
    with pytest.raises(ValueError, match=".gif or .mp4"):
        write_video(list(frames), tmp_path / "d.avi")


def test_action_scripts_and_files(tmp_path):
    assert np.allclose(scripted_actions("left", 4)[:, 0], -0.6)
    brake = scripted_actions("brake", 10)
    assert (brake[:5, 1] > 0).all() and (brake[5:, 2] > 0).all()
    path = tmp_path / "a.json"
    path.write_text("[[0.1, 0.2, 0.0], [0.0, 0.0, 1.0]]")
    assert scripted_actions(str(path), 5).shape == (2, 3)
    with pytest.raises(FileNotFoundError, match="neither"):
        scripted_actions("zigzag", 3)


def test_keyboard_dream_follows_the_keys(model):
    import pygame

    pygame.init()
    pygame.display.set_mode((8, 8))
    pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_UP))
    pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_LEFT))
    frames, rewards, actions = keyboard_dream(model, FRAME, 1.0, torch.Generator().manual_seed(0), max_steps=3,
                                              fps=1000)
    assert frames.shape == (3, 64, 64, 3)
    assert np.allclose(actions, [[-1.0, 0.5, 0.0]] * 3)
