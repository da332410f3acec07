import hashlib
import json
import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.distributions import Categorical, Independent, MixtureSameFamily, Normal

from worldplan.models.checkpoint import CheckpointError, load_model, load_world_model, save_model
from worldplan.models.gmm import gmm_log_prob, gmm_nll
from worldplan.models.mdrnn import MDRNN, mdrnn_loss, reward_loss, tile_constants
from worldplan.models.vae import ConvVAE, to_input, vae_loss


@pytest.mark.parametrize("n_z", [32, 64])
def test_vae_shapes_and_loss(n_z):
    vae = ConvVAE(n_z)
    x = torch.rand(5, 3, 64, 64)
    recon, mu, logvar = vae(x, generator=torch.Generator().manual_seed(0))
    assert recon.shape == x.shape and mu.shape == logvar.shape == (5, n_z)
    assert 0 <= recon.min() and recon.max() <= 1
    loss, mse, kl = vae_loss(recon, x, mu, logvar)
    assert loss.ndim == 0 and torch.isclose(loss, mse + kl)
    frames = torch.randint(0, 256, (300, 64, 64, 3), dtype=torch.uint8)
    mu_all, _ = vae.encode_frames(frames, batch_size=128)
    assert mu_all.shape == (300, n_z)
    assert torch.allclose(mu_all[:4], vae.encode(to_input(frames[:4]))[0], atol=1e-5)


def test_vae_kl_is_zero_for_the_prior():
    zeros = torch.zeros(3, 8)
    x = torch.rand(3, 3, 64, 64)
    _, _, kl = vae_loss(x, x, zeros, zeros)
    assert float(kl) == 0.0


def _random_mixture(batch=(4, 6), k=5, n=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    mu = torch.randn(*batch, k, n, generator=g)
    log_sigma = torch.randn(*batch, k, n, generator=g) * 0.5
    log_pi = torch.log_softmax(torch.randn(*batch, k, generator=g), -1)
    z = torch.randn(*batch, n, generator=g)
    return z, mu, log_sigma, log_pi


def test_gmm_log_prob_equals_torch_distributions():
    z, mu, log_sigma, log_pi = _random_mixture()
    reference = MixtureSameFamily(Categorical(logits=log_pi), Independent(Normal(mu, log_sigma.exp()), 1))
    assert torch.allclose(gmm_log_prob(z, mu, log_sigma, log_pi), reference.log_prob(z), atol=1e-5)
    assert math.isclose(float(gmm_nll(z, mu, log_sigma, log_pi)), float(-reference.log_prob(z).mean() / 8),
                        rel_tol=1e-5)


def test_gmm_stays_finite_for_extreme_inputs():
    z, mu, log_sigma, log_pi = _random_mixture()
    far = z + 1e4
    tiny_sigma = torch.full_like(log_sigma, -6.0)
    one_hot = torch.log_softmax(torch.tensor([100.0, -100, -100, -100, -100]).expand_as(log_pi), -1)
    value = gmm_nll(far, mu, tiny_sigma, one_hot)
    assert torch.isfinite(value)
    mu.requires_grad_(True)
    gmm_nll(far, mu, tiny_sigma, one_hot).backward()
    assert torch.isfinite(mu.grad).all()


def test_mdrnn_step_reproduces_the_sequence_module():
    torch.manual_seed(0)
    model = MDRNN(n_z=16, hidden=24, gaussians=3)
    z, a = torch.randn(3, 9, 16), torch.randn(3, 9, 3)
    seq, (h_seq, c_seq) = model(z, a)
    state = model.initial_state(3)
    for t in range(9):
        out, state = model.step(z[:, t], a[:, t], state)
        for name in ("mu", "log_sigma", "log_pi", "reward", "terminal_logit"):
            assert torch.allclose(getattr(out, name), getattr(seq, name)[:, t], atol=1e-5), name
    assert torch.allclose(state[0], h_seq, atol=1e-6) and torch.allclose(state[1], c_seq, atol=1e-6)
    # and continuing a sequence from a saved state equals one long pass
    first, mid = model(z[:, :4], a[:, :4])
    rest, _ = model(z[:, 4:], a[:, 4:], mid)
    assert torch.allclose(rest.mu, seq.mu[:, 4:], atol=1e-5)


def test_following_an_episode_is_the_agents_sync_step_by_step():
    """MDRNN.follow gives the states an agent reaches by observing one frame at a time: bit for bit
    for one episode, to float rounding for several at once (the BLAS may round rows by batch)."""
    from worldplan.planning.simulated_env import LatentState, SimulatedEnv

    torch.manual_seed(0)
    model = MDRNN(n_z=16, hidden=24, gaussians=3)
    z, a = torch.randn(2, 8, 16), torch.randn(2, 7, 3)
    h, c = model.follow(z, a)
    assert h.shape == c.shape == (2, 8, 24) and not h[:, 0].any()
    env = SimulatedEnv(model, 0.0, "float32")
    for row in range(2):
        one_h, one_c = model.follow(z[row:row + 1], a[row:row + 1])
        state = env.initial_state(z[row, :1])
        for t in range(7):
            assert torch.equal(state.h[0], one_h[0, t]) and torch.equal(state.c[0], one_c[0, t])
            state = env.observe(LatentState(z[row, t:t + 1], state.h, state.c), a[row, t:t + 1])
        assert torch.equal(state.h[0], one_h[0, 7])
        assert torch.allclose(one_h[0], h[row], atol=1e-6) and torch.allclose(one_c[0], c[row], atol=1e-6)
    _, (h_seq, _) = model(z[:, :7], a)  # the sequence module agrees to float rounding
    assert torch.allclose(h[:, 7], h_seq, atol=1e-6)


def test_open_loop_training_predictions_are_the_planners_imagination_from_the_teacher_forced_state():
    from worldplan.models.mdrnn import open_loop_targets
    from worldplan.planning.simulated_env import LatentState, SimulatedEnv

    torch.manual_seed(0)
    model = MDRNN(n_z=6, hidden=12, gaussians=3)
    z, a = torch.randn(2, 23, 6), torch.rand(2, 23, 3)
    steps, every = 5, 4
    with torch.no_grad():
        teacher, open_loop = model.forward_open_loop(z, a, steps, every)
        seq, _ = model(z, a)
    starts = list(range(0, 23 - steps + 1, every))  # 0, 4, ..., 16
    assert open_loop.mu.shape == (2, len(starts), steps, 3, 6) and teacher.mu.shape == seq.mu.shape
    assert torch.allclose(teacher.mu, seq.mu, atol=1e-5) and torch.allclose(teacher.reward, seq.reward, atol=1e-5)
    # the first open-loop step from a start is the teacher-forced prediction there
    assert torch.allclose(open_loop.mu[:, :, 0], seq.mu[:, starts], atol=1e-5)
    # and every later one is what SimulatedEnv imagines (temperature 0) from the synced state at that start
    imagination = SimulatedEnv(model)
    for b in range(2):
        state = imagination.initial_state(z[b, :1])
        for t in range(starts[2]):
            state = imagination.observe(LatentState(z[b, t:t + 1], state.h, state.c), a[b, t:t + 1])
        imagined = imagination.imagine(a[b:b + 1, starts[2]:starts[2] + steps],
                                       LatentState(z[b, starts[2]:starts[2] + 1], state.h, state.c))
        best = open_loop.log_pi[b, 2].argmax(-1)  # (steps,)
        likeliest = open_loop.mu[b, 2, torch.arange(steps), best]  # (steps, N_z)
        assert torch.allclose(likeliest, imagined.z[1:, 0], atol=1e-4)
        assert torch.allclose(open_loop.reward[b, 2], imagined.reward[:, 0], atol=1e-4)
    targets = open_loop_targets(torch.arange(23.0)[None].expand(2, -1), steps, every)
    assert targets.shape == (2, len(starts), steps) and targets[0, 2].tolist() == [8.0, 9.0, 10.0, 11.0, 12.0]


def test_mdrnn_shapes_clamp_and_loss_parts():
    model = MDRNN(n_z=8, hidden=16, gaussians=5, log_sigma_min=-2.0, log_sigma_max=1.0)
    with torch.no_grad():
        model.head.bias.fill_(50.0)
    pred, _ = model(torch.randn(2, 4, 8), torch.randn(2, 4, 3))
    assert pred.mu.shape == (2, 4, 5, 8) and pred.log_pi.shape == (2, 4, 5) and pred.reward.shape == (2, 4)
    assert pred.log_sigma.max() <= 1.0
    assert torch.allclose(pred.log_pi.exp().sum(-1), torch.ones(2, 4))
    losses = mdrnn_loss(pred, torch.randn(2, 4, 8), torch.zeros(2, 4), torch.zeros(2, 4), reward_weight=0.0)
    assert torch.isclose(losses["loss"], losses["gmm"] + losses["terminal"])


def test_a_tile_event_head_learns_the_chance_of_a_tile_and_gives_the_expected_reward(tmp_path):
    """Rewards +3.2 on a tile (a quarter of the steps, at random), else the -0.1 time penalty: the
    classifier's expected reward converges to the mean reward (about 0.25 * 3.3 - 0.1), as the MSE
    head's does; its constants come from the rewards and survive a checkpoint."""
    gen = torch.Generator().manual_seed(0)
    rewards = torch.where(torch.rand(64, 20, generator=gen) < 0.25, 3.2, -0.1)
    constants = tile_constants(rewards)
    assert constants["step_reward"] == pytest.approx(-0.1) and constants["tile_reward"] == pytest.approx(3.3)
    z, a = torch.randn(64, 20, 8, generator=gen), torch.randn(64, 20, 3, generator=gen)
    means = {}
    for head in ("expected", "tile_event"):
        torch.manual_seed(0)
        model = MDRNN(8, 16, 2, reward_head=head, **(constants if head == "tile_event" else {}))
        optimiser = torch.optim.Adam(model.parameters(), lr=0.02)
        for _ in range(150):
            pred, _ = model(z, a)
            loss = mdrnn_loss(pred, torch.randn(64, 20, 8, generator=gen), rewards, torch.zeros(64, 20),
                              gmm_weight=0.0, reward_head=head)["loss"]
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
        with torch.no_grad():
            pred, _ = model(z, a)
        means[head] = float(pred.reward.mean())
        if head == "tile_event":
            assert torch.allclose(pred.reward, torch.sigmoid(pred.reward_out) * 3.3 - 0.1)
            save_model(tmp_path / "tile.pt", model)
            loaded = load_model(tmp_path / "tile.pt")
            assert loaded.arch() == model.arch() and loaded.reward_head == "tile_event"
            assert torch.equal(loaded(z, a)[0].reward, pred.reward)
    truth = float(rewards.mean())  # 0.25 * 3.3 - 0.1 = 0.725, give or take the draw
    assert means["tile_event"] == pytest.approx(truth, abs=0.05) and means["expected"] == pytest.approx(truth, abs=0.05)
    assert "reward_head" not in MDRNN(8, 16, 2).arch()  # the checkpoints of before read as they did
    with pytest.raises(ValueError, match="reward_head"):
        MDRNN(8, 16, 2, reward_head="sign")


def test_the_reward_clip_caps_only_the_targets_above_it():
    pred = MDRNN(8, 16, 2)(torch.zeros(1, 3, 8), torch.zeros(1, 3, 3))[0]
    pred.reward = torch.zeros(1, 3)
    rewards = torch.tensor([[5.0, -0.1, 2.0]])
    assert float(reward_loss(pred, rewards, reward_clip=3.0)) == pytest.approx((9 + 0.01 + 4) / 3)
    assert float(reward_loss(pred, rewards)) == pytest.approx((25 + 0.01 + 4) / 3)


def test_checkpoint_round_trip_rebuilds_an_identical_model(tmp_path):
    torch.manual_seed(1)
    model = MDRNN(n_z=32, hidden=20, gaussians=4)
    save_model(tmp_path / "m.pt", model, config={"mdrnn": {"hidden": 20}})
    loaded = load_model(tmp_path / "m.pt")
    assert isinstance(loaded, MDRNN) and loaded.arch() == model.arch()
    for (k1, v1), (k2, v2) in zip(model.state_dict().items(), loaded.state_dict().items(), strict=True):
        assert k1 == k2 and torch.equal(v1, v2)
    vae = ConvVAE(32)
    save_model(tmp_path / "v.pt", vae)
    assert load_world_model(tmp_path / "v.pt", tmp_path / "m.pt")[1].hidden == 20


def test_mismatched_checkpoints_are_refused_clearly(tmp_path):
    save_model(tmp_path / "v64.pt", ConvVAE(64))
    save_model(tmp_path / "m32.pt", MDRNN(n_z=32, hidden=8))
    with pytest.raises(CheckpointError, match="holds a vae model, expected a mdrnn"):
        load_model(tmp_path / "v64.pt", "mdrnn")
    with pytest.raises(CheckpointError, match="n_z is 32 in the file, 64 expected"):
        load_world_model(tmp_path / "v64.pt", tmp_path / "m32.pt")
    # weights that do not fit the architecture the file claims
    data = torch.load(tmp_path / "m32.pt", weights_only=True)
    data["arch"]["hidden"] = 9
    torch.save(data, tmp_path / "lying.pt")
    with pytest.raises(CheckpointError, match="weights do not fit"):
        load_model(tmp_path / "lying.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="junk.pt: not a readable worldplan checkpoint"):
        load_model(tmp_path / "junk.pt")
    with pytest.raises(CheckpointError, match="does not exist"):
        load_model(tmp_path / "none.pt")


def test_pixel_weights_mark_the_indicator_strip_and_edges():
    from worldplan.models.vae import HUD_ROWS, pixel_weights

    x = torch.zeros(2, 3, 64, 64)
    assert pixel_weights(x) is None  # the plain objective
    x[:, 1, :, 32:] = 0.5  # one vertical edge between columns 31 and 32
    w = pixel_weights(x, hud_weight=10.0, edge_weight=2.0)
    assert w.shape == (2, 1, 64, 64)
    assert torch.equal(w[0, 0, 10, 30:34], torch.tensor([1.0, 3.0, 3.0, 1.0]))  # both sides of the edge
    assert (w[0, 0, -HUD_ROWS:, :5] == 10.0).all() and (w[0, 0, :-HUD_ROWS, :5] == 1.0).all()


def test_free_bits_floor_the_kl_term_and_weights_change_only_the_fit():
    from worldplan.models.vae import vae_loss

    x, recon = torch.rand(4, 3, 64, 64), torch.rand(4, 3, 64, 64)
    mu, logvar = torch.zeros(4, 16, requires_grad=True), torch.zeros(4, 16)
    loss, mse, kl = vae_loss(recon, x, mu, logvar, kl_tolerance=0.5)
    assert kl == 0 and torch.isclose(loss, mse + 0.5 * 16)  # floored at 0.5 nats a dimension
    loss.backward()
    assert (mu.grad == 0).all()  # below the floor the prior does not pull on z
    mixed = torch.zeros(4, 16)
    mixed[0] = 3.0  # one image far above the floor, three at 0: each is floored on its own
    _, _, kl_mixed = vae_loss(recon, x, mixed, logvar)
    floored, _, _ = vae_loss(recon, x, mixed, logvar, kl_tolerance=0.5)
    assert torch.isclose(floored, mse + (4.5 * 16 + 3 * 0.5 * 16) / 4)
    assert torch.isclose(kl_mixed, torch.tensor(4.5 * 16 / 4))
    weights = torch.full((4, 1, 64, 64), 2.0)
    weighted, mse_w, _ = vae_loss(recon, x, mu.detach(), logvar, weights=weights)
    assert torch.isclose(mse_w, mse) and torch.isclose(weighted, 2 * mse)  # mse stays comparable


ROOT = Path(__file__).resolve().parents[1]
KEPT_MODELS = sorted(p.parent for p in (ROOT / "benchmarks" / "models").glob("*/weights.json"))


def _weights(folder: Path) -> dict[str, dict]:
    return json.loads((folder / "weights.json").read_text())["files"]


@pytest.mark.parametrize("folder", KEPT_MODELS, ids=lambda p: p.name)
def test_every_kept_model_records_its_weights_and_the_vae_it_learned_with(folder):
    """A retired or candidate model keeps its card and, instead of its weights, their sha256,
    size and a commit that holds them; its MDRNN's VAE (its own, or the one its card names) is
    the partner the committed partners list gives it. Restored weights are those bytes and plan."""
    files = _weights(folder)
    assert "mdrnn.pt" in files and (folder / "CARD.md").is_file()
    for name, entry in files.items():
        assert re.fullmatch(r"[0-9a-f]{64}", entry["sha256"]) and entry["bytes"] > 0, name
        assert re.fullmatch(r"[0-9a-f]{40}", entry["commit"]) and entry["path"].endswith(f"/{name}"), name
    named = re.search(r"`benchmarks/models/([\w-]+)/vae\.pt`", (folder / "CARD.md").read_text())
    vae_folder = folder if "vae.pt" in files else folder.parent / named[1]
    partners = json.loads((ROOT / "src" / "worldplan" / "models" / "partners.json").read_text())
    assert partners[files["mdrnn.pt"]["sha256"]] == _weights(vae_folder)["vae.pt"]["sha256"]
    if (folder / "mdrnn.pt").is_file() and (vae_folder / "vae.pt").is_file():  # worldplan restore-model brought them
        assert hashlib.sha256((folder / "mdrnn.pt").read_bytes()).hexdigest() == files["mdrnn.pt"]["sha256"]
        vae, mdrnn = load_world_model(vae_folder / "vae.pt", folder / "mdrnn.pt")
        assert mdrnn.value_head is not None
        z = vae.encode_frame(np.zeros((64, 64, 3), np.uint8))
        assert z.shape == (1, vae.n_z) and torch.isfinite(z).all()


def test_the_tree_carries_only_the_shipped_weights():
    """Only src/worldplan/pretrained/ holds weights in git; every other model is a weights.json."""
    try:
        done = subprocess.run(["git", "-C", str(ROOT), "ls-files", "*.pt", "*.pth", "*.ckpt", "*.safetensors"],
                              capture_output=True, text=True, timeout=60)
    except FileNotFoundError:
        pytest.skip("no git here")
    if done.returncode != 0:
        pytest.skip("not a git checkout")
    assert sorted(done.stdout.split()) == ["src/worldplan/pretrained/mdrnn.pt", "src/worldplan/pretrained/vae.pt"]
    assert len(KEPT_MODELS) >= 6


# the last commit that added a candidate's weights (weighted-round3, 2026-12-24); since then only a
# shipped model's weights may enter history (a candidate is rebuilt by its recipe instead)
LAST_CANDIDATE_WEIGHTS = "d08b2a9e60060c7a99e98c85f2c269b8be835f0d"


def test_no_weights_but_the_shipped_ones_enter_history_any_more():
    """Each kept candidate's weights once added 7-25 MB to every clone for good."""
    def git(*words: str) -> subprocess.CompletedProcess:
        return subprocess.run(["git", "-C", str(ROOT), *words], capture_output=True, text=True, timeout=120)

    try:
        known = git("cat-file", "-e", f"{LAST_CANDIDATE_WEIGHTS}^{{commit}}")
    except FileNotFoundError:
        pytest.skip("no git here")
    if known.returncode != 0:
        pytest.skip(f"this clone lacks commit {LAST_CANDIDATE_WEIGHTS[:7]} (a shallow clone, or not a git checkout): "
                    "the history it checks is not here")
    added = git("log", "--diff-filter=AM", "--name-only", "--format=", f"{LAST_CANDIDATE_WEIGHTS}..HEAD", "--",
                "*.pt", "*.pth", "*.ckpt", "*.safetensors", ":(exclude)src/worldplan/pretrained/*")
    assert added.returncode == 0, added.stderr
    assert sorted(set(added.stdout.split())) == []


def _striped_frame() -> torch.Tensor:
    """(1, 3, 64, 64): grass, a road of the game's three new-tile grays, a flat (visited) strip, a
    white kerb pixel and the black HUD strip."""
    frame = torch.zeros(64, 64, 3, dtype=torch.uint8)
    frame[:56] = torch.tensor([102, 204, 102], dtype=torch.uint8)  # grass
    for row in range(0, 40):
        frame[row, 20:40] = (100, 102, 105)[(row // 4) % 3]  # new tiles, four rows each
    frame[40:56, 20:40] = 100  # touched tiles
    frame[10, 20] = 255  # kerb
    return to_input(frame[None])


def test_road_stretch_changes_the_road_grays_only():
    from worldplan.models.vae import stretch_road

    x = _striped_frame()
    assert stretch_road(x, 1.0) is x
    y = stretch_road(x, 8.0)
    levels = (y * 255).round()
    assert levels[0, 0, 4, 25] == 116 and levels[0, 0, 8, 25] == 140 and levels[0, 0, 0, 25] == 100
    assert torch.equal(levels[0, :, 40:56, 20:40], torch.full((3, 16, 20), 100.0))  # flat road stays flat
    off_road = torch.ones(64, 64, dtype=torch.bool)
    off_road[:40, 20:40] = False
    off_road[10, 20] = True
    assert torch.equal(y[..., off_road], x[..., off_road])  # grass, kerb, HUD, touched road
    assert not torch.equal(y, x)


def test_a_road_gain_vae_encodes_and_reconstructs_the_stretched_frame_and_keeps_its_gain(tmp_path):
    from worldplan.models.vae import stretch_road

    torch.manual_seed(0)
    vae = ConvVAE(8, road_gain=8.0).eval()
    raw = ConvVAE(8).eval()
    raw.load_state_dict(vae.state_dict())
    x = _striped_frame()
    assert torch.equal(vae.target(x), stretch_road(x, 8.0)) and torch.equal(raw.target(x), x)
    assert torch.allclose(vae.encode(x)[0], raw.encode(stretch_road(x, 8.0))[0])
    assert torch.equal(vae.encode(vae.target(x), seen=True)[0], vae.encode(x)[0])  # stretched once in training
    save_model(tmp_path / "v.pt", vae)
    loaded = load_model(tmp_path / "v.pt", "vae")
    assert loaded.road_gain == 8.0 and loaded.arch() == {"n_z": 8, "road_gain": 8.0}
    assert ConvVAE(8).arch() == {"n_z": 8}  # checkpoints of raw frames are as before
    with pytest.raises(ValueError, match="road_gain"):
        ConvVAE(8, road_gain=0.5)


def test_the_game_draws_new_road_striped_and_touched_road_flat():
    """The premise of ``road_gain``: in real frames the road ahead holds the three grays and the
    road the car has just driven is one flat gray."""
    from worldplan.config import EnvConfig
    from worldplan.env import make_env
    from worldplan.models.vae import ROAD_FLAT, ROAD_LEVELS

    env = make_env(EnvConfig())
    env.reset(seed=3)
    for _ in range(40):
        frame, *_ = env.step(np.array([0.0, 0.3, 0.0]))
    gray = (frame.max(-1).astype(int) - frame.min(-1)) <= 1
    level = frame.mean(-1)
    road = gray & (level >= ROAD_LEVELS[0] * 255) & (level <= ROAD_LEVELS[1] * 255)
    ahead, behind = frame[:36][road[:36]], frame[48:56][road[48:56]]
    assert set(np.unique(ahead[:, 0])) >= {100, 102, 105}
    assert len(behind) > 20 and np.mean(behind[:, 0] == round(ROAD_FLAT * 255)) > 0.8
    assert not {102, 105} & set(np.unique(behind[:, 0]))
    env.close()


# ---- one world model, one directory: model.json


def test_a_model_directory_is_its_manifest_and_refuses_changed_parts(tiny_checkpoints, tmp_path):
    import shutil

    from worldplan.models.world_model import MANIFEST, model_files, write_manifest

    vae, mdrnn = tiny_checkpoints
    parent, child = tmp_path / "parent", tmp_path / "child"
    parent.mkdir()
    child.mkdir()
    shutil.copy(vae, parent / "vae.pt")
    shutil.copy(mdrnn, child / "mdrnn.pt")
    (child / "rhea.toml").write_text("[planner]\nhorizon = 4\n")
    manifest = write_manifest(child, parent / "vae.pt", child / "mdrnn.pt", name="kid")
    assert manifest["parts"]["vae"]["file"] == "../parent/vae.pt"  # a VAE kept from the parent
    assert manifest["heads"] == ["next_latent", "reward", "terminal"] and manifest["planners"] == {"rhea": "rhea.toml"}
    assert manifest["arch"]["mdrnn"]["n_z"] == manifest["arch"]["vae"]["n_z"] == 32
    files = model_files(child)
    assert (files.name, files.planner_file("rhea"), files.planner_file("rmhc")) == ("kid", child / "rhea.toml", None)
    world = files.load()
    assert (world.n_z, world.hidden) == (32, 16)

    (parent / "vae.pt").write_bytes((parent / "vae.pt").read_bytes() + b"x")  # the part is changed under the manifest
    with pytest.raises(CheckpointError, match="its sha256 is not the one .*model.json names for the vae"):
        model_files(child).read()
    (parent / "vae.pt").unlink()
    with pytest.raises(CheckpointError, match="names the vae ../parent/vae.pt, which is not there"):
        model_files(child)
    (child / MANIFEST).write_text("{\"format\": \"other\"}")
    with pytest.raises(CheckpointError, match="not a worldplan model manifest"):
        model_files(child)
    with pytest.raises(CheckpointError, match="holds no model.json and not both"):
        model_files(parent)
    shutil.copy(vae, parent / "vae.pt")
    shutil.copy(mdrnn, parent / "mdrnn.pt")
    assert model_files(parent).load().n_z == 32  # a directory from before manifests: vae.pt and mdrnn.pt


def test_the_shipped_manifest_names_the_shipped_files():
    from worldplan import pretrained
    from worldplan.models.world_model import model_files, read_manifest

    files = model_files(pretrained.FOLDER)
    assert (files.vae, files.mdrnn) == (pretrained.VAE, pretrained.MDRNN)
    files.read()  # every part's sha256 is the manifest's
    card = json.loads((pretrained.FOLDER / "card.json").read_text())
    manifest = read_manifest(pretrained.FOLDER)
    assert manifest["name"] == card["name"]
    assert {p: manifest["parts"][p]["sha256"] for p in ("vae", "mdrnn")} == \
        {p: card["files"][f"{p}.pt"]["sha256"] for p in ("vae", "mdrnn")}


def test_every_kept_models_manifest_matches_its_weights_record():
    """benchmarks/models/<name>/model.json names the sha256 that weights.json restores (or, for a part
    kept in another model's directory, that directory's)."""
    from worldplan.models.world_model import read_manifest

    models = Path(__file__).resolve().parents[1] / "benchmarks" / "models"
    for folder in sorted(models.iterdir()):
        manifest = read_manifest(folder)
        assert manifest is not None, folder
        for part, entry in manifest["parts"].items():
            home = (folder / entry["file"]).parent
            recorded = json.loads((home / "weights.json").read_text())["files"][Path(entry["file"]).name]
            assert recorded["sha256"] == entry["sha256"], (folder.name, part)
