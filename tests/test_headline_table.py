"""worldplan headline: the rows from the manifest and their records, each saying which world model it drove."""

import hashlib
import json
from pathlib import Path

import pytest

from worldplan.cli import main
from worldplan.config import ConfigError
from worldplan.evaluation import headline as headline_table
from worldplan.evaluation.headline import label_heights, load_manifest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
SHIPPED_ROW = "RHEA, tuned (NTBEA), with the learned value (w 0.1), brake capped at 0.3, int8"
VALUE_ROW = "RHEA, tuned, with the learned value (w 0.1)"
NO_VALUE_ROW = "RHEA, tuned, without the value (w 0)"
EXPERT_ROW = "drives by the track's geometry, read from the simulator (the ceiling; not a learner)"
RANDOM_ONLY_ROW = next(r.label for r in load_manifest(ROOT / "benchmarks/manifests/headline.toml").rows
                       if "weighted.toml" in r.label)
RANDOM_ONLY_PRELIMINARY_ROW = next(r.label for r in load_manifest(ROOT / "benchmarks/manifests/headline.toml").rows
                                   if "a planner no expert-trained model chose" in r.label)


def test_a_record_names_its_model_by_hash_else_by_the_folder_of_its_vae(tmp_path):
    shipped, models = tmp_path / "pretrained", tmp_path / "models"
    (models / "model1").mkdir(parents=True)
    shipped.mkdir()
    (shipped / "vae.pt").write_bytes(b"the shipped weights")
    (shipped / "card.json").write_text(json.dumps({"name": "model2"}))
    (models / "model1" / "vae.pt").write_bytes(b"the weights before")

    def model(run):
        return headline_table.model_of(run, shipped, models)

    digest = {name: hashlib.sha256(data).hexdigest() for name, data in (("shipped", b"the shipped weights"),
                                                                         ("before", b"the weights before"))}
    assert model({"vae_sha256": digest["shipped"], "vae": "anywhere/vae.pt"}) == "model2 (shipped)"
    assert model({"vae_sha256": digest["before"], "vae": "src/worldplan/pretrained/vae.pt"}) == "model1"
    assert model({"vae_sha256": "0" * 64}) == "an unknown model"
    # a model that drives the shipped VAE with its own MDRNN is named by the MDRNN
    (models / "model3").mkdir()
    (models / "model3" / "mdrnn.pt").write_bytes(b"another mdrnn")
    (shipped / "mdrnn.pt").write_bytes(b"the shipped mdrnn")
    headline_table._model_names.cache_clear()
    mdrnn = {name: hashlib.sha256(data).hexdigest() for name, data in (("model3", b"another mdrnn"),
                                                                        ("shipped", b"the shipped mdrnn"))}
    assert model({"vae_sha256": digest["shipped"], "mdrnn_sha256": mdrnn["model3"]}) == "model3"
    assert model({"vae_sha256": digest["shipped"], "mdrnn_sha256": mdrnn["shipped"]}) == "model2 (shipped)"
    assert model({"vae_sha256": digest["shipped"], "mdrnn_sha256": "1" * 64}) == "an unknown model"
    # records from before the benchmark hashed its models: by the folder their VAE path names
    assert model({"vae_sha256": None, "vae": "src/worldplan/pretrained/vae.pt"}) == "model1"
    assert model({"vae": "/home/me/worldplan/src/worldplan/pretrained/vae.pt"}) == "model1"
    assert model({"vae": "benchmarks/models/model2/vae.pt"}) == "model2"
    assert model({"vae": "runs/model3/vae/model.pt"}) == "runs/model3/vae"
    # a kept model out of the tree: its weights.json names its files' sha256
    (models / "model3" / "mdrnn.pt").unlink()
    (models / "model3" / "weights.json").write_text(json.dumps({"files": {"mdrnn.pt": {"sha256": mdrnn["model3"]}}}))
    headline_table._model_names.cache_clear()
    assert model({"vae_sha256": digest["shipped"], "mdrnn_sha256": mdrnn["model3"]}) == "model3"


def test_headline_builds_its_rows_from_the_committed_records(tmp_path, capsys):
    assert main(["headline", "--manifest", str(ROOT / "benchmarks/manifests/headline.toml"), "--runs", str(RESULTS),
                 "--out", str(tmp_path), "--models", str(ROOT / "benchmarks/models")]) == 0
    out = capsys.readouterr().out
    rows = json.loads((tmp_path / "headline.json").read_text())
    for label in (SHIPPED_ROW, VALUE_ROW, NO_VALUE_ROW):
        assert rows[label]["tracks"] == 100, label
    means = json.loads((RESULTS / "selection" / "proxy.json").read_text())["runs"]  # the same records' means
    assert rows[VALUE_ROW]["mean"] == pytest.approx(means["rhea-value0.1-seed0"], abs=0.01)
    assert rows[NO_VALUE_ROW]["mean"] == pytest.approx(means["rhea-value0-seed0"], abs=0.01)
    table = (tmp_path / "headline.md").read_text()
    assert table in out + "\n" and "World Models (learned controller, real rewards)" in table
    assert f"road8-round1 (shipped): {SHIPPED_ROW} | 772 +- 153 | 100 |" in table
    assert "World Models (learned controller, real rewards) [Ha and Schmidhuber" in table  # with its source
    random_only = {key: row for key, row in rows.items() if row["label"].startswith("from random data only")}
    validation = [row for key, row in random_only.items() if not key.startswith("test/")]  # issue 36's three
    assert len(validation) == 3 and all(row["tracks"] == 100 for row in random_only.values())
    assert [key for key in random_only if key.startswith("test/")] == [f"test/{RANDOM_ONLY_ROW}",  # issue 50's
                                                                        f"test/{RANDOM_ONLY_PRELIMINARY_ROW}"]
    assert rows[f"test/{RANDOM_ONLY_PRELIMINARY_ROW}"]["mean"] < rows[f"test/{RANDOM_ONLY_ROW}"]["mean"]
    assert rows[RANDOM_ONLY_ROW]["label"].startswith("from random data only (497,800 real frames: 224 episodes of "
                                                     "agent, 300 episodes of brownian): ")  # from its lineage
    assert (tmp_path / "headline.png").stat().st_size > 0 and (tmp_path / "horizon.png").stat().st_size > 0
    points = {(p["label"], p["tracks"]): p for p in json.loads((tmp_path / "frames.json").read_text())}
    shipped = points["road8-round1", "benchmark"]  # the frames curve's points: the same records
    assert (shipped["trials"], round(shipped["mean"])) == (100, 772) and shipped["se"] == pytest.approx(153 / 99 ** 0.5,
                                                                                                          abs=0.1)
    assert points["model2", "selection"]["trials"] == 20 and (tmp_path / "frames.png").stat().st_size > 0
    test = rows["test/" + SHIPPED_ROW]  # the same agent on the test tracks, beside its figure on 0-99
    assert test["tracks"] == 100 and test["run"] == "test/shipped" and rows["test/" + EXPERT_ROW]["tracks"] == 100
    tested = [r.label for r in load_manifest(ROOT / "benchmarks/manifests/headline.toml").rows if r.test]
    assert all(rows["test/" + label]["tracks"] == 100 for label in tested)  # every test figure over 100 tracks


def test_the_readme_table_is_the_one_the_records_write():
    """README.md's headline is written by `worldplan headline --readme README.md`: a changed record,
    label or row shows here until the README is written again."""
    manifest = load_manifest(ROOT / "benchmarks/manifests/headline.toml")
    found, missing = headline_table.collect_rows(manifest, RESULTS, models=ROOT / "benchmarks/models")
    readme = (ROOT / "README.md").read_text()
    block = readme[readme.index(headline_table.README_BEGIN) + len(headline_table.README_BEGIN):
                   readme.index(headline_table.README_END)]
    assert not missing and block.strip() == headline_table.readme_table(manifest, found), \
        "README.md's headline differs from its records: worldplan headline --runs benchmarks/results --readme README.md"


def test_a_row_without_a_record_is_an_error_and_a_partial_table_names_it(tmp_path, capsys):
    manifest = tmp_path / "rows.toml"
    manifest.write_text((ROOT / "benchmarks/manifests/headline.toml").read_text()
                        + '\n[[row]]\nlabel = "not driven yet"\nruns = ["nowhere/none"]\n')
    args = ["headline", "--manifest", str(manifest), "--runs", str(RESULTS), "--out", str(tmp_path / "out"),
            "--models", str(ROOT / "benchmarks/models")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no record under" in err[0] and "'not driven yet'" in err[0]
    assert not (tmp_path / "out").exists()  # nothing written
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n{headline_table.README_BEGIN}\nold\n{headline_table.README_END}\n")
    assert main([*args, "--partial", "--readme", str(readme)]) == 2  # a partial table is not the README's
    assert "old" in readme.read_text()
    assert main([*args, "--partial"]) == 0
    assert "left out, no record yet: not driven yet" in capsys.readouterr().err


def test_readme_markers_are_needed_and_only_the_block_between_them_changes(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("# title\nno markers\n")
    with pytest.raises(ConfigError, match="no headline markers"):
        headline_table.write_readme(readme, "| a |")
    text = f"# title\n\n{headline_table.README_BEGIN}\n| old |\n{headline_table.README_END}\n\nafter\n"
    readme.write_text(text)
    assert headline_table.write_readme(readme, "| new |")
    assert readme.read_text() == text.replace("| old |\n", "\n| new |\n\n")
    assert not headline_table.write_readme(readme, "| new |")  # the same table: the file is left as it is


def test_labels_of_points_at_nearly_the_same_score_are_written_apart():
    assert label_heights([500.0, 800.0, 200.0], gap=40.0) == [500.0, 800.0, 200.0]  # far apart: where they are
    assert label_heights([580.0, 590.0, 560.0], gap=40.0) == [550.0, 590.0, 510.0]  # the lower moved down


@pytest.mark.parametrize("change, message", [
    (lambda t: t.replace("[[row]]\nlabel", "[[row]]\ncolour = 1\nlabel", 1), "unknown key 'colour'"),
    (lambda t: t.replace('\nvalue = true', '\nvalue = "yes"', 1), "value must be true or false"),
    (lambda t: t.replace('"RHEA, tuned, with the value, horizon 5",\n', '"no such row",\n', 1),
     "'no such row' is not a row"),
    (lambda t: t + '\n[[row]]\nlabel = "DQN-free row"\nruns = ["x"]\n[[row]]\nlabel = "DQN-free row"\nruns = ["y"]\n',
     "two rows are labelled"),
    (lambda t: t.replace('source = "thesis table 5.6"\n', "", 1), "'source' is missing"),
    (lambda t: t.replace("\nreadme = true", "\nreadme = 1", 1), "readme must be true or false"),
    (lambda t: t.replace("runs = [", "runs = 3 #", 1), "runs must be a non-empty list"),
    (lambda t: t.replace('data = "expert"', 'data = "mixed"', 1), "data must be one of 'expert', 'random'"),
    (lambda t: t.replace("frames = 300822", "frames = 0", 1), "frames must be a positive whole number"),
    (lambda t: t.replace('tracks = "benchmark"', "", 1), "'tracks' is missing"),
])
def test_a_bad_manifest_is_one_line_naming_what_is_wrong(tmp_path, change, message):
    path = tmp_path / "rows.toml"
    path.write_text(change((ROOT / "benchmarks/manifests/headline.toml").read_text()))
    with pytest.raises(ConfigError, match=message):
        load_manifest(path)


def test_ppo_checkpoints_are_a_curve_whose_frames_their_records_hold(tmp_path):
    def record(name: str, frames: int, scores: list[float]) -> None:
        trials = [{"trial": i, "seed": i, "score": s, "ms_per_decision_p50": 1.0} for i, s in enumerate(scores)]
        (tmp_path / f"{name}.json").write_text(json.dumps({
            "name": name, "config": {}, "git": "abc", "ppo": f"runs/ppo/checkpoints/{name}.zip", "ppo_frames": frames,
            "ppo_sha256": hashlib.sha256(name.encode()).hexdigest(), "trials": trials}))

    record("ppo-250000", 253952, [100.0, 300.0])
    record("ppo-1000000", 1007616, [500.0, 700.0])
    manifest = tmp_path / "m.toml"
    points = "".join(f'[[point]]\nlabel = "{label}"\ndata = "ppo"\nframes = {frames}\ntracks = "benchmark"\n'
                     f'runs = ["{run}"]\n\n' for label, frames, run in (("PPO 1M", 1007616, "ppo-1000000"),
                                                                          ("PPO 0.25M", 253952, "ppo-250000")))
    manifest.write_text(f'[[row]]\nlabel = "PPO 1M"\nruns = ["ppo-1000000"]\n\n{points}')
    found = headline_table.collect_points(load_manifest(manifest), tmp_path, models=tmp_path / "none")
    assert [(p["label"], p["mean"], p["trials"]) for p in found] == [("PPO 1M", 600.0, 2), ("PPO 0.25M", 200.0, 2)]
    assert headline_table.frames_figure(found, tmp_path / "frames.png").stat().st_size > 0
    run = json.loads((tmp_path / "ppo-1000000.json").read_text())
    assert headline_table.model_of(run).startswith("PPO (1,007,616 real frames")
    manifest.write_text(manifest.read_text().replace("frames = 253952", "frames = 250000"))
    with pytest.raises(ConfigError, match="253,952|253952"):  # the point's frames are the checkpoint's own
        headline_table.collect_points(load_manifest(manifest), tmp_path, models=tmp_path / "none")


def test_a_row_may_hold_only_test_tracks_and_a_row_holds_some_tracks(tmp_path):
    def record(name: str, first: int, scores: list[float]) -> None:
        trials = [{"trial": i, "seed": first + i, "score": s, "ms_per_decision_p50": 1.0} for i, s in enumerate(scores)]
        (tmp_path / f"{name}.json").write_text(json.dumps({"name": name, "config": {}, "git": "abc", "trials": trials}))

    record("only-test", 9_000_000, [500.0, 700.0])
    manifest = tmp_path / "m.toml"
    manifest.write_text('[[row]]\nlabel = "a planner no expert-trained model chose"\ntest = ["only-test"]\n'
                        'readme = true\nmodel = "a model"\n')
    loaded = load_manifest(manifest)
    found, missing = headline_table.collect_rows(loaded, tmp_path, models=tmp_path / "none")
    assert not missing and found["test/a planner no expert-trained model chose"]["mean"] == 600.0
    line = headline_table.readme_table(loaded, found).splitlines()[2]
    assert line.startswith("| a model: a planner no expert-trained model chose | 600 +- 100 (2 tracks) | 600 |")
    assert "a model: a planner no expert-trained model chose" in headline_table.table(loaded, found)
    manifest.write_text('[[row]]\nlabel = "nothing"\n')
    with pytest.raises(ConfigError, match="give runs"):
        load_manifest(manifest)
