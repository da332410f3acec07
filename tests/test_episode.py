import numpy as np
import pytest

from worldplan.data.dataset import Dataset, summary
from worldplan.data.episode import Episode, EpisodeFileError, episode_bytes, load_episode, read_end, save_episode


def make_episode(length=12, seed=0):
    rng = np.random.default_rng(seed)
    return Episode(
        frames=rng.integers(0, 256, (length + 1, 64, 64, 3), dtype=np.uint8),
        actions=rng.uniform(-1, 1, (length, 3)).astype(np.float32),
        rewards=rng.normal(size=length).astype(np.float32),
        terminated=np.arange(length) == length - 1,
        truncated=np.zeros(length, bool),
        meta={"seed": seed, "policy": "brownian", "start": "default", "start_tile": 0, "score": 1.5},
    )


def test_round_trip(tmp_path):
    episode = make_episode()
    save_episode(episode, tmp_path / "ep_000000.npz")
    loaded = load_episode(tmp_path / "ep_000000.npz")
    for name, array in episode.arrays().items():
        assert np.array_equal(getattr(loaded, name), array) and getattr(loaded, name).dtype == array.dtype
    assert loaded.meta["seed"] == 0 and loaded.meta["length"] == 12
    # still a plain .npz for anyone with numpy
    assert np.load(tmp_path / "ep_000000.npz")["frames"].shape == (13, 64, 64, 3)
    assert not list(tmp_path.glob(".tmp-*"))


def test_same_episode_same_bytes():
    assert episode_bytes(make_episode(seed=1)) == episode_bytes(make_episode(seed=1))
    assert episode_bytes(make_episode(seed=1)) != episode_bytes(make_episode(seed=2))


@pytest.fixture
def saved(tmp_path):
    path = tmp_path / "ep_000000.npz"
    save_episode(make_episode(), path)
    return path


def test_truncated_file_is_detected(saved):
    data = saved.read_bytes()
    for cut in (len(data) // 3, len(data) - 10):
        saved.write_bytes(data[:cut])
        with pytest.raises(EpisodeFileError, match="ep_000000.npz") as err:
            load_episode(saved)
        assert "truncated" in str(err.value) or "corrupt" in str(err.value)


def test_flipped_byte_is_detected(saved):
    data = bytearray(saved.read_bytes())
    data[len(data) // 4] ^= 0xFF  # inside the compressed frames
    saved.write_bytes(bytes(data))
    with pytest.raises(EpisodeFileError, match="ep_000000.npz.*corrupt"):
        load_episode(saved)


def test_foreign_files_are_refused(tmp_path):
    text = tmp_path / "ep_000001.npz"
    text.write_text("hello")
    with pytest.raises(EpisodeFileError, match="ep_000001.npz"):
        load_episode(text)
    other = tmp_path / "ep_000002.npz"
    np.savez(other, frames=np.zeros(3))
    with pytest.raises(EpisodeFileError, match="not a worldplan episode"):
        load_episode(other)


def test_inconsistent_shapes_are_refused(tmp_path):
    episode = make_episode()
    episode.rewards = episode.rewards[:-1]
    with pytest.raises(EpisodeFileError, match="rewards"):
        save_episode(episode, tmp_path / "ep_000000.npz")
    assert not (tmp_path / "ep_000000.npz").exists()


def test_dataset_names_bad_file_or_skips_it(tmp_path):
    for i in range(3):
        save_episode(make_episode(seed=i), tmp_path / f"ep_{i:06d}.npz")
    bad = tmp_path / "ep_000001.npz"
    bad.write_bytes(bad.read_bytes()[:100])
    with pytest.raises(EpisodeFileError, match="ep_000001.npz"):
        Dataset([tmp_path])
    warnings = []
    dataset = Dataset([tmp_path], skip_bad=True, warn=warnings.append)
    assert len(dataset) == 2 and len(warnings) == 1 and "ep_000001.npz" in warnings[0]
    assert [e.meta["seed"] for e in dataset] == [0, 2]


def test_dataset_verify_catches_corruption_the_directory_check_cannot(tmp_path):
    for i in range(2):
        save_episode(make_episode(seed=i), tmp_path / f"ep_{i:06d}.npz")
    path = tmp_path / "ep_000000.npz"
    data = bytearray(path.read_bytes())
    data[len(data) // 4] ^= 0xFF
    path.write_bytes(bytes(data))
    dataset = Dataset([tmp_path], skip_bad=True, warn=lambda m: None)
    assert len(dataset) == 2  # the zip directory is intact
    bad = dataset.verify()
    assert len(bad) == 1 and bad[0].path == path and len(dataset) == 1
    with pytest.raises(EpisodeFileError, match="ep_000000.npz"):
        Dataset([tmp_path]).verify()


def test_missing_or_empty_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        Dataset([tmp_path / "nope"])
    with pytest.raises(FileNotFoundError, match="no episode files"):
        Dataset([tmp_path])


@pytest.mark.parametrize("spoil, reason", [
    (lambda e: e.actions.__setitem__((3, 1), np.nan), "NaN or infinite"),
    (lambda e: e.rewards.__setitem__(2, np.inf), "NaN or infinite"),
    (lambda e: e.terminated.__setitem__(0, True), "before its last step"),
    (lambda e: e.meta.__setitem__("frame_size", 96), "meta.json says frames of 96"),
])
def test_well_formed_files_that_are_wrong_inside_are_refused(tmp_path, spoil, reason, capsys):
    from worldplan.cli import main
    from worldplan.data.episode import episode_bytes
    from worldplan.files import write_atomic

    episode = make_episode(6)
    spoil(episode)
    data = tmp_path / "data"
    data.mkdir()
    write_atomic(data / "ep_000000.npz", episode_bytes(episode))  # as a buggy tool might write it
    with pytest.raises(EpisodeFileError, match=reason):
        load_episode(data / "ep_000000.npz")
    assert main(["inspect", str(data)]) != 0
    assert reason.split()[0] in capsys.readouterr().err
    from worldplan.data.collector import reconcile

    entries, set_aside = reconcile(data)  # what collect's resume does: set it aside, collect it again
    assert entries == {} and set_aside == ["ep_000000.npz"] and (data / "ep_000000.npz.bad").exists()


def labelled(length=12, seed=0):
    episode = make_episode(length, seed)
    episode.labels = np.random.default_rng(seed).normal(size=(length + 1, 2)).astype(np.float32)
    episode.meta["label_names"] = ["speed", "offset"]
    return episode


def test_labels_round_trip_and_format_1_files_stay_readable(tmp_path, monkeypatch):
    from worldplan.data import episode as episode_module

    save_episode(labelled(), tmp_path / "ep_000000.npz")
    loaded = load_episode(tmp_path / "ep_000000.npz")
    assert np.array_equal(loaded.labels, labelled().labels) and loaded.meta["version"] == 2
    monkeypatch.setattr(episode_module, "VERSION", 1)  # a file written before labels existed
    save_episode(make_episode(), tmp_path / "ep_000001.npz")
    monkeypatch.undo()
    old = load_episode(tmp_path / "ep_000001.npz")
    assert old.labels is None and old.meta["version"] == 1
    assert len(list(Dataset([tmp_path]))) == 2


@pytest.mark.parametrize("change, message", [
    (lambda e: e.labels.__setitem__((3, 1), np.nan), "labels hold NaN"),
    (lambda e: setattr(e, "labels", e.labels[:-1]), r"expected float32\[13, 2\]"),
    (lambda e: setattr(e, "labels", e.labels.astype(np.float64)), "expected float32"),
    (lambda e: e.meta.pop("label_names"), "label_names"),
])
def test_bad_labels_are_refused(tmp_path, change, message):
    episode = labelled()
    change(episode)
    with pytest.raises(EpisodeFileError, match=message):
        save_episode(episode, tmp_path / "ep_000000.npz")


def ending(kind, length=12):
    """An episode that ends by the time limit, a finished lap (a tile's reward last) or leaving the map (-100)."""
    episode = make_episode(length)
    episode.terminated = np.zeros(length, bool)
    episode.terminated[-1] = kind in ("lap", "playfield")
    episode.truncated[-1] = kind == "time"
    episode.rewards[-1] = {"lap": 3.4, "playfield": -100.0}.get(kind, -0.1)
    return episode


def test_how_episodes_ended_is_read_and_summarised(tmp_path):
    for i, kind in enumerate(["time", "time", "lap", "playfield", "cut"]):
        save_episode(ending(kind), tmp_path / f"ep_{i:06d}.npz")
    assert [read_end(tmp_path / f"ep_{i:06d}.npz") for i in range(5)] == [
        "time limit", "time limit", "lap finished", "left the playfield", "cut short"]
    assert "ends: time limit 2, lap finished 1, left the playfield 1, cut short 1" in summary(Dataset([tmp_path]))
    (tmp_path / "ep_000004.npz").unlink()
    assert "ends: time limit 2, lap finished 1, left the playfield 1\n" in summary(Dataset([tmp_path]))
    broken = tmp_path / "ep_000001.npz"
    broken.write_bytes(broken.read_bytes()[:300])
    with pytest.raises(EpisodeFileError, match="ep_000001"):
        read_end(broken)


@pytest.mark.parametrize("member", ["frames.npy", "rewards.npy", "labels.npy"])
def test_cheap_file_check_names_a_missing_or_broken_member(tmp_path, member):
    import zipfile

    from worldplan.data.episode import check_episode_file

    path = tmp_path / "ep_000000.npz"
    save_episode(labelled(), path)
    assert check_episode_file(path)["length"] == 12
    with zipfile.ZipFile(path) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    for spoilt, contents in [("missing", None), ("not a valid array", b"\x93NUMPY garbage")]:
        with zipfile.ZipFile(path, "w") as archive:
            for name, data in members.items():
                if name != member:
                    archive.writestr(name, data)
                elif contents is not None:
                    archive.writestr(name, contents)
        with pytest.raises(EpisodeFileError, match=f"ep_000000.*{member}.*{spoilt}"):
            check_episode_file(path)
