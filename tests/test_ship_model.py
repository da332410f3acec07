"""worldplan ship: a model becomes the shipped one only on evidence, and nothing is lost."""

import contextlib
import hashlib
import io
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from worldplan import shipping
from worldplan.cli import main
from worldplan.config import load_config
from worldplan.evaluation.records import paired, save_record
from worldplan.models.checkpoint import save_model
from worldplan.models.mdrnn import MDRNN
from worldplan.models.vae import ConvVAE

RHEA = '[planner]\nname = "rhea"\nhorizon = 6\nvalue_weight = 0.1\n'


def record(name, scores, planner, vae, mdrnn, first_seed=0):
    trials = [{"trial": i, "seed": first_seed + i, "score": s, "ms_per_decision_p50": 30.0, "longest_still_steps": 0}
              for i, s in enumerate(scores)]
    return {"name": name, "config": {"planner": planner, "env": load_config().to_dict()["env"]}, "git": "x",
            "vae": str(vae), "mdrnn": str(mdrnn), "trials": trials}


@pytest.fixture
def setup(tmp_path):
    """A shipped folder (old model, card, rhea.toml) and a candidate with a value head."""
    torch.manual_seed(0)
    shipped = tmp_path / "pretrained"
    shipped.mkdir()
    save_model(shipped / "vae.pt", ConvVAE(8))
    save_model(shipped / "mdrnn.pt", MDRNN(8, 16, 2, value_hidden=4))
    (shipped / "CARD.md").write_text("# the old model\n")
    (shipped / "card.json").write_text("{}\n")
    (shipped / "rhea.toml").write_text(RHEA)
    candidate = tmp_path / "candidate"
    candidate.mkdir()
    save_model(candidate / "vae.pt", ConvVAE(8))
    save_model(candidate / "mdrnn.pt", MDRNN(8, 16, 2, value_hidden=4))
    (tmp_path / "card.md").write_text("# the new model\n\nIts training.\n")
    return tmp_path, shipped, candidate


def hashes(folder):
    return {f"{kind}_sha256": shipping.sha256(folder / f"{kind}.pt") for kind in ("vae", "mdrnn")}


def evidence(root, candidate, tracks, gain, planner=None, a_hashes=None, b_hashes=None, first_seed=0):
    """Records of both runs and their comparison, as worldplan compare --save writes them: a the
    shipped agent (its files' sha256 unless a_hashes, its rhea.toml), b the candidate (the sha256 of
    the models it drove where given, with ``planner``, by default the shipped one)."""
    shipped_planner = load_config(base_file=root / "pretrained" / "rhea.toml").to_dict()["planner"]
    planner = planner or shipped_planner
    planner = load_config(base_file=planner).to_dict()["planner"] if isinstance(planner, Path) else planner
    base = [100.0 + 37 * (i % 7) for i in range(tracks)]
    a = record("old", base, shipped_planner, "old/vae.pt", "old/mdrnn.pt", first_seed)
    b = record("new", [s + gain + 10 * (i % 3 - 1) for i, s in enumerate(base)], planner,
               candidate / "vae.pt", candidate / "mdrnn.pt", first_seed)
    a, b = a | (hashes(root / "pretrained") if a_hashes is None else a_hashes), b | (b_hashes or {})
    folder = root / "records"
    save_record(a, folder / "old.json")
    save_record(b, folder / "new.json")
    (folder / "old-vs-new.json").write_text(json.dumps(paired(a, b)))
    return folder / "old-vs-new.json"


def ship(root, candidate, proof, *extra):
    """Run worldplan ship; the refusal's message (exit 1; 2 for a file that is not there), or None when
    it shipped (exit 0)."""
    capture = io.StringIO()
    with contextlib.redirect_stderr(capture):
        code = main(["ship", "--model", str(candidate), "--evidence", str(proof), "--card", str(root / "card.md"),
                     "--retire", str(root / "retired"), "--folder", str(root / "pretrained"), *extra])
    if code == 0:
        return None
    assert code in (1, 2), capture.getvalue()
    return capture.getvalue().strip().splitlines()[-1].removeprefix("worldplan ship: ")


def test_a_model_that_drove_better_on_100_tracks_is_shipped_and_the_old_one_retired(setup):
    root, shipped, candidate = setup
    old_bytes = (shipped / "mdrnn.pt").read_bytes()
    assert ship(root, candidate, evidence(root, candidate, 100, 50.0)) is None
    for name in ("vae.pt", "mdrnn.pt"):
        assert (shipped / name).read_bytes() == (candidate / name).read_bytes()
    assert (root / "retired" / "mdrnn.pt").read_bytes() == old_bytes
    weights = json.loads((root / "retired" / "weights.json").read_text())["files"]  # what restores them
    assert weights["mdrnn.pt"]["sha256"] == hashlib.sha256(old_bytes).hexdigest()
    assert weights["mdrnn.pt"]["bytes"] == len(old_bytes) and weights["mdrnn.pt"]["commit"] is None  # not in git
    assert (root / "retired" / "CARD.md").read_text().startswith("> Shipped until")
    assert (root / "retired" / "CARD.md").read_text().endswith("# the old model\n")
    assert (root / "retired" / "rhea.toml").read_text() == RHEA == (shipped / "rhea.toml").read_text()
    card = (shipped / "CARD.md").read_text()
    assert card.startswith("# the new model") and "## Benchmark" in card and "+50.0" in card
    facts = json.loads((shipped / "card.json").read_text())
    assert facts["benchmark"]["tracks"] == 100 and len(facts["files"]["mdrnn.pt"]["sha256"]) == 64
    assert facts["name"] == root.name  # the folder of --card, by default


@pytest.mark.parametrize("tracks, gain, planner, reason", [
    (20, 50.0, None, "pairs 20 tracks; the gate needs 100"),
    (100, 0.5, None, "not 2 standard errors above"),
    (100, 50.0, {"name": "rhea", "horizon": 9}, "did not plan with"),
])
def test_weak_or_mismatched_evidence_ships_nothing(setup, tracks, gain, planner, reason):
    root, shipped, candidate = setup
    before = {p.name: p.read_bytes() for p in shipped.iterdir()}
    refusal = ship(root, candidate, evidence(root, candidate, tracks, gain, planner))
    assert refusal.startswith("not shipped") and reason in refusal
    assert {p.name: p.read_bytes() for p in shipped.iterdir()} == before
    assert not (root / "retired").exists()


def test_a_gain_on_the_test_tracks_ships_nothing(setup):
    """The test tracks only report: the same gain that ships on tracks 0-99 is refused there."""
    root, shipped, candidate = setup
    proof = evidence(root, candidate, 100, 50.0, first_seed=9_000_000)
    refusal = ship(root, candidate, proof)
    assert "the test tracks (9,000,000-9,000,099), which only report" in refusal
    assert not (root / "retired").exists()
    old = json.loads(proof.read_text())
    del old["seeds"]  # a comparison saved before it named its tracks: the records beside it do
    proof.write_text(json.dumps(old))
    assert "which only report: ship on the gate's tracks" in ship(root, candidate, proof)


@pytest.mark.parametrize("change, reason", [
    (lambda a: a["config"].update(planner=a["config"]["planner"] | {"horizon": 9}),
     "did not plan with the shipped rhea.toml"),
    (lambda a: a["config"]["env"].update(time_limit=500), "was driven with env.time_limit = 500"),
    (lambda a: a.pop("mdrnn_sha256"), "does not record the mdrnn.pt it drove"),
])
def test_a_baseline_must_be_the_shipped_agent_on_the_benchmarks_env(setup, change, reason):
    """The shipped model's record is what the candidate beat: another planner, a shorter clock or
    files it does not name would let another model ship."""
    root, shipped, candidate = setup
    proof = evidence(root, candidate, 100, 50.0)
    baseline = json.loads((proof.parent / "old.json").read_text())
    change(baseline)
    save_record(baseline, proof.parent / "old.json")
    refusal = ship(root, candidate, proof)
    assert refusal.startswith("not shipped") and reason in refusal
    assert not (root / "retired").exists()


def test_evidence_of_runs_driven_in_other_precisions_ships_nothing(setup):
    root, shipped, candidate = setup
    proof = evidence(root, candidate, 100, 50.0)
    new = json.loads((proof.parent / "new.json").read_text())
    new["trials"] = [t | {"precision": "float32"} for t in new["trials"]]
    old = json.loads((proof.parent / "old.json").read_text())
    old["trials"] = [t | {"precision": "int8"} for t in old["trials"]]
    save_record(new, proof.parent / "new.json")
    save_record(old, proof.parent / "old.json")
    assert "driven differently (precision: int8 against float32)" in ship(root, candidate, proof)


def test_identical_runs_ship_nothing(setup):
    root, shipped, candidate = setup
    proof = evidence(root, candidate, 100, 0.0)
    old = json.loads((proof.parent / "old.json").read_text())
    new = json.loads((proof.parent / "new.json").read_text())
    new["trials"] = old["trials"]  # the same scores: a planner file whose change the planner never reads
    save_record(new, proof.parent / "new.json")
    proof.write_text(json.dumps(paired(old, new)))
    assert "scored the same on every track" in ship(root, candidate, proof)


def test_evidence_driven_with_other_weights_is_refused(setup):
    root, shipped, candidate = setup
    proof = evidence(root, candidate, 100, 50.0)
    other = root / "other"
    other.mkdir()
    torch.manual_seed(1)
    save_model(other / "mdrnn.pt", MDRNN(8, 16, 2, value_hidden=4))
    (other / "vae.pt").write_bytes((candidate / "vae.pt").read_bytes())
    refusal = ship(root, other, proof)
    assert "whose bytes differ from" in refusal and "mdrnn.pt" in refusal


def test_a_model_ships_with_the_planner_parameters_it_was_measured_with(setup):
    root, shipped, candidate = setup
    faster = root / "rhea-gas.toml"
    faster.write_text(RHEA + "gas_cap = 0.5\n")
    proof = evidence(root, candidate, 100, 50.0, planner=faster)
    assert "did not plan with" in ship(root, candidate, proof)  # not with the shipped rhea.toml
    assert ship(root, candidate, proof, "--rhea", str(faster)) is None
    assert (shipped / "rhea.toml").read_text() == faster.read_text()
    assert (root / "retired" / "rhea.toml").read_text() == RHEA


def test_a_folder_that_holds_a_retired_model_is_never_overwritten(setup):
    root, shipped, candidate = setup
    (root / "retired").mkdir()
    (root / "retired" / "mdrnn.pt").write_bytes(b"an older model")
    refusal = ship(root, candidate, evidence(root, candidate, 100, 50.0))
    assert "already holds mdrnn.pt" in refusal
    assert (root / "retired" / "mdrnn.pt").read_bytes() == b"an older model"


def test_a_folder_that_keeps_the_shipped_weights_already_takes_it(setup):
    root, shipped, candidate = setup
    (root / "retired").mkdir()
    for name in ("vae.pt", "mdrnn.pt"):
        (root / "retired" / name).write_bytes((shipped / name).read_bytes())
    (root / "retired" / "CARD.md").write_text("# the old model, kept\n")
    proof = evidence(root, candidate, 100, 50.0)
    assert "the shipped folder itself" in ship(root, candidate, proof, "--retire", str(shipped))
    (root / "retired" / "rhea.toml").write_text(RHEA + "horizon = 9\n")  # the planner these weights drove before
    assert "already holds other planner parameters" in ship(root, candidate, evidence(root, candidate, 100, 50.0))
    assert (root / "retired" / "rhea.toml").read_text() == RHEA + "horizon = 9\n"
    (root / "retired" / "rhea.toml").unlink()
    assert ship(root, candidate, evidence(root, candidate, 100, 50.0)) is None
    assert (root / "retired" / "CARD.md").read_text().startswith("> Shipped until")
    assert (shipped / "mdrnn.pt").read_bytes() == (candidate / "mdrnn.pt").read_bytes()


def test_the_model_hashes_in_the_records_must_be_the_shipped_and_the_candidate_files(setup):
    root, shipped, candidate = setup
    other = {"mdrnn_sha256": "0" * 64}
    refusal = ship(root, candidate, evidence(root, candidate, 100, 50.0, a_hashes=hashes(shipped),
                                             b_hashes=hashes(candidate) | other))
    assert "drove a mdrnn whose bytes differ" in refusal  # the path matches, the recorded bytes do not
    refusal = ship(root, candidate, evidence(root, candidate, 100, 50.0, a_hashes=hashes(shipped) | other,
                                             b_hashes=hashes(candidate)))
    assert "did not drive the shipped mdrnn.pt" in refusal  # the baseline was some other model
    assert not (root / "retired").exists()
    assert ship(root, candidate, evidence(root, candidate, 100, 50.0, a_hashes=hashes(shipped),
                                          b_hashes=hashes(candidate))) is None


def test_a_missing_candidate_file_is_refused_not_a_traceback(setup):
    from worldplan.models.world_model import write_manifest

    root, shipped, candidate = setup
    proof = evidence(root, candidate, 100, 50.0)
    named = root / "named"  # a model directory whose manifest names the candidate's files where they lie
    named.mkdir()
    write_manifest(named, candidate / "vae.pt", candidate / "mdrnn.pt")
    (candidate / "mdrnn.pt").unlink()
    assert "holds no model.json and not both vae.pt and mdrnn.pt" in ship(root, candidate, proof)
    assert "names the mdrnn ../candidate/mdrnn.pt, which is not there" in ship(root, named, proof)
    assert not (root / "retired").exists()


def test_a_missing_card_is_refused_before_anything_moves(setup):
    root, shipped, candidate = setup
    (root / "card.md").unlink()
    assert "the recipe's card is missing" in ship(root, candidate, evidence(root, candidate, 100, 50.0))
    assert not (root / "retired").exists()


def test_a_planner_measured_on_the_shipped_weights_ships_alone_and_the_weights_stay(setup):
    root, shipped, _ = setup
    weights = {name: (shipped / name).read_bytes() for name in ("vae.pt", "mdrnn.pt")}
    capped = root / "rhea-brake.toml"
    capped.write_text(RHEA + "brake_cap = 0.3\n")
    same = evidence(root, shipped, 100, 50.0, a_hashes=hashes(shipped), b_hashes=hashes(shipped))
    assert "nothing to ship" in ship(root, shipped, same, "--rhea", str(shipped / "rhea.toml"))
    proof = evidence(root, shipped, 100, 50.0, planner=capped, a_hashes=hashes(shipped), b_hashes=hashes(shipped))
    assert "did not plan with" in ship(root, shipped, proof)  # measured with another planner than rhea.toml
    (root / "retired").mkdir()
    (root / "retired" / "rhea.toml").write_text(RHEA + "horizon = 9\n")
    assert "already holds other planner parameters" in ship(root, shipped, proof, "--rhea", str(capped))
    (root / "retired" / "rhea.toml").unlink()
    (root / "card.md").unlink()  # a planner alone needs no recipe card
    assert ship(root, shipped, proof, "--rhea", str(capped)) is None
    assert {name: (shipped / name).read_bytes() for name in ("vae.pt", "mdrnn.pt")} == weights
    assert (shipped / "rhea.toml").read_text() == capped.read_text()
    assert (root / "retired" / "rhea.toml").read_text() == RHEA
    assert sorted(p.name for p in (root / "retired").iterdir()) == ["rhea.toml"]  # the weights are not retired
    card = (shipped / "CARD.md").read_text()
    assert card.startswith("# the old model") and "## Benchmark: the planner shipped since" in card and "+50.0" in card
    facts = json.loads((shipped / "card.json").read_text())
    assert facts["planner"]["benchmark"]["tracks"] == 100 and facts["planner"]["shipped_as"] == str(capped)


def test_the_weights_record_names_the_commit_that_holds_the_very_bytes(tmp_path, monkeypatch):
    def git(*words):
        return subprocess.run(["git", "-C", str(tmp_path), *words], check=True, capture_output=True,
                              text=True).stdout.strip()

    try:
        git("init", "-q")
    except (FileNotFoundError, subprocess.CalledProcessError):
        pytest.skip("no git here")
    weights = tmp_path / "pretrained" / "mdrnn.pt"
    weights.parent.mkdir()
    weights.write_bytes(b"the shipped weights")
    assert shipping.committed_at(weights) == (None, None)  # not committed yet
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "ship")
    assert shipping.committed_at(weights) == (git("rev-parse", "HEAD"), "pretrained/mdrnn.pt")
    monkeypatch.chdir(tmp_path)  # a path relative to the working directory names the same file
    assert shipping.committed_at(Path("pretrained/mdrnn.pt")) == (git("rev-parse", "HEAD"), "pretrained/mdrnn.pt")
    weights.write_bytes(b"changed since")  # HEAD holds other bytes: no commit to name
    assert shipping.committed_at(weights) == (None, None)


def test_the_committed_value_evidence_is_refused_under_two_standard_errors(tmp_path, capsys):
    """model1 with and without its value, +41.7 +- 29.5 over 100 tracks (1.4 standard errors): refused,
    with the numbers, before anything is written."""
    results = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
    shipped = Path(shipping.pretrained.FOLDER)
    folder = tmp_path / "shipped"  # were the check to pass, it would ship here, not into the package
    assert main(["ship", "--model", str(shipped), "--evidence",
                 str(results / "value" / "rhea-value0-seed0-vs-rhea-value0.1-seed0.json"), "--retire",
                 str(tmp_path / "retired"), "--folder", str(folder)]) == 1
    err = capsys.readouterr().err
    assert "worldplan ship: not shipped: rhea-value0.1-seed0 - rhea-value0-seed0 = +41.7 +- 29.5" in err, err
    assert not folder.exists() and not (tmp_path / "retired").exists()


def _pair(folder):
    return tuple(shipping.sha256(folder / name) for name in ("vae.pt", "mdrnn.pt"))


KILL_POINTS = ["retired vae.pt", "retired mdrnn.pt", "retired card.json", "retired rhea.toml", "retired CARD.md",
               "retired model.json", "staged vae.pt", "staged mdrnn.pt", "staged CARD.md", "staged card.json",
               "staged model.json", "journal", "moved vae.pt", "moved mdrnn.pt", "moved CARD.md", "moved card.json",
               "moved model.json"]


def _ship_killed_at(root, candidate, proof, point):
    """The ship command in a process of its own, SIGKILLed at ``point`` (None: not killed)."""
    argv = [sys.executable, "-m", "worldplan", "ship", "--model", str(candidate), "--evidence", str(proof), "--card",
            str(root / "card.md"), "--retire", str(root / "retired"), "--folder", str(root / "pretrained")]
    env = os.environ | ({shipping.KILL_AT: point} if point else {})
    return subprocess.run(argv, env=env, capture_output=True, text=True)


@pytest.mark.parametrize("point", [pytest.param(p, marks=[] if p == "moved vae.pt" else pytest.mark.slow)
                                   for p in KILL_POINTS])
def test_a_ship_killed_at_any_step_leaves_one_whole_model_and_the_same_command_finishes_it(setup, point):
    """A kill between the two weight files used to leave the new VAE beside the old MDRNN, which
    would not load, and a ship that could not finish."""
    root, shipped, candidate = setup
    old, new = _pair(shipped), _pair(candidate)
    proof = evidence(root, candidate, 100, 50.0)
    killed = _ship_killed_at(root, candidate, proof, point)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    shipping.finish_interrupted_ship(shipped)  # what play and benchmark do before they load it
    assert _pair(shipped) in (old, new)  # one model, whole
    from worldplan.models.checkpoint import load_world_model

    load_world_model(shipped / "vae.pt", shipped / "mdrnn.pt")
    again = _ship_killed_at(root, candidate, proof, None)  # the same command, to the end
    if _pair(shipped) == old:
        assert again.returncode == 0, again.stderr
    assert _pair(shipped) == new and _pair(root / "retired") == old
    assert not (shipped / ".ship-journal.json").exists() and not (shipped / ".ship-incoming").exists()
    assert json.loads((shipped / "card.json").read_text())["files"]["mdrnn.pt"]["sha256"] == new[1]
    from worldplan.models.world_model import model_files

    assert model_files(shipped).read().mdrnn.data == (candidate / "mdrnn.pt").read_bytes()  # the manifest names it
    assert model_files(root / "retired").read().vae.data == (root / "retired" / "vae.pt").read_bytes()
