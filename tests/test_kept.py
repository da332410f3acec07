"""worldplan restore-model: a kept model's weights back from git history, sha256 checked."""

import json
import subprocess
from pathlib import Path

import pytest

from worldplan.cli import main
from worldplan.kept import RestoreError, restore, sha256

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "benchmarks" / "models"


def git_history() -> bool:
    """Whether this checkout has its history (a shallow clone cannot restore weights from it)."""
    try:
        done = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--is-shallow-repository"], capture_output=True,
                              text=True, timeout=60)
    except FileNotFoundError:
        return False
    return done.returncode == 0 and done.stdout.strip() == "false"


def test_list_names_each_kept_models_files(capsys):
    assert main(["restore-model", "--list", "--models", str(MODELS)]) == 0
    assert "road8-round1/mdrnn.pt: 6.7 MB, sha256 2aec159602c7..." in capsys.readouterr().out


def test_a_name_that_is_no_kept_model_and_no_name_are_one_line_each(capsys):
    assert main(["restore-model", "nothing-here", "--models", str(MODELS)]) == 1
    err = capsys.readouterr().err
    assert "nothing-here is not a kept model (those with one: from-nothing-round0" in err and len(err.splitlines()) == 1
    assert main(["restore-model", "--models", str(MODELS)]) == 2
    assert "name a kept model (from-nothing-round0" in capsys.readouterr().err


def test_restore_brings_a_kept_model_back_from_git_history_and_refuses_other_bytes(tmp_path):
    if not git_history():
        pytest.skip("a clone without its history (git clone --depth 1): there is nothing to restore from")
    folder = tmp_path / "road8-round1"  # not the tree's folder: the test writes nothing there
    folder.mkdir()
    recorded = json.loads((MODELS / "road8-round1" / "weights.json").read_text())
    (folder / "weights.json").write_text(json.dumps(recorded))
    said = []
    [path] = restore(folder, log=said.append, clone=ROOT)
    assert sha256(path.read_bytes()) == recorded["files"]["mdrnn.pt"]["sha256"]
    assert "restored from 7a8786e" in said[-1] and "sha256 checked" in said[-1]
    restore(folder, log=said.append, clone=ROOT)
    assert said[-1].endswith("already there")
    path.unlink()
    recorded["files"]["mdrnn.pt"]["sha256"] = "0" * 64  # a record the commit does not match: refused, nothing written
    (folder / "weights.json").write_text(json.dumps(recorded))
    with pytest.raises(RestoreError, match="is not the recorded mdrnn.pt"):
        restore(folder, log=said.append, clone=ROOT)
    assert sorted(p.name for p in folder.iterdir()) == ["weights.json"]
