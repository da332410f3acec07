"""benchmarks/headline_table.py: each row says which world model its record drove."""

import hashlib
import importlib.util
import json
from pathlib import Path

SCRIPT = Path(__file__).parents[1] / "benchmarks" / "headline_table.py"
_spec = importlib.util.spec_from_file_location("headline_table", SCRIPT)
headline_table = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(headline_table)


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
