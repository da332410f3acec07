"""worldplan recipe (an experiment's stages as data, resumable) and worldplan compare (the paired
comparison and the gate), through worldplan.cli.main."""

import json
from pathlib import Path

import pytest

from worldplan.cli import main
from worldplan.config import ConfigError
from worldplan.files import read_json_lines
from worldplan.recipe import parse_recipe, stage_argv

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
VALUE = RESULTS / "value"  # model1 with and without the value: +41.7 +- 29.5 over 100 tracks

TINY = """
[recipe]
name = "tiny"
description = "data, then a VAE on it, then a file a script writes"
work = "{ROOT}/work-{SEED}"

[vars]
ROOT = "."
SEED = "3"

[[stage]]
name = "collect"
run = ["collect", "--preset", "tiny", "--episodes", "2", "--workers", "1", "--seed", "{SEED}", "--set",
       "collect.max_steps=12", "--out", "{work}/data", "--no-progress"]

[[stage]]
name = "vae"
needs = ["{work}/data"]
run = ["train-vae", "--preset", "tiny", "{work}/data", "--set", "train_vae.epochs=1", "--out", "{work}/vae",
       "--no-progress"]
done = "{work}/vae/model.pt"

[[stage]]
name = "note"
script = ["-c", "import pathlib, sys; pathlib.Path(sys.argv[1]).write_text('noted')", "{work}/note.txt"]
done = "{work}/note.txt"
"""


def write_recipe(tmp_path: Path, text: str = TINY) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(text.replace('ROOT = "."', f'ROOT = "{tmp_path}"'))
    return path


def test_a_recipe_runs_its_stages_in_order_and_resumes_where_it_stopped(tmp_path, capsys):
    recipe = write_recipe(tmp_path)
    work = tmp_path / "work-3"
    assert main(["recipe", str(recipe), "--stages", "collect"]) == 0
    assert len(list((work / "data").glob("ep_*.npz"))) == 2 and not (work / "vae").exists()
    assert main(["recipe", str(recipe)]) == 0  # collect resumes (nothing to add), vae and note run
    assert (work / "vae" / "model.pt").is_file() and (work / "note.txt").read_text() == "noted"
    out = capsys.readouterr().out
    assert "[vae] worldplan train-vae --preset tiny" in out and "tiny: 3 of 3 stages finished" in out
    log = read_json_lines(work / "recipe.jsonl")
    assert [(r["stage"], r["exit"]) for r in log] == [("collect", 0), ("collect", 0), ("vae", 0), ("note", 0)]
    assert all(r["seconds"] >= 0 for r in log)
    assert main(["recipe", str(recipe)]) == 0  # finished stages are skipped by their done file
    out = capsys.readouterr().out
    assert "[vae] finished" in out and "[note] finished" in out
    assert len(read_json_lines(work / "recipe.jsonl")) == 5  # only collect (no done file) ran again
    resolved = (work / "recipe.toml").read_text()
    assert f'work = "{work}"' in resolved and "{work}" not in resolved


def test_a_work_directory_holds_one_recipe_as_resolved(tmp_path, capsys):
    recipe = write_recipe(tmp_path)
    assert main(["recipe", str(recipe), "--stages", "note"]) == 0
    other = tmp_path / "other.toml"
    other.write_text(recipe.read_text().replace("'noted'", "'other'"))
    capsys.readouterr()
    assert main(["recipe", str(other), "--stages", "note"]) == 2  # the same work directory, another stage
    assert "holds the work of another recipe (stage differs" in capsys.readouterr().err
    assert main(["recipe", str(recipe), "--var", "SEED=4", "--stages", "note"]) == 0  # another var: another work
    assert (tmp_path / "work-4" / "note.txt").is_file()


def test_a_failed_stage_stops_the_recipe_with_its_exit_code_unless_allowed(tmp_path, capsys):
    failing = TINY + """
[[stage]]
name = "fails"
script = ["-c", "import sys; sys.exit(3)"]

[[stage]]
name = "after"
script = ["-c", "import pathlib, sys; pathlib.Path(sys.argv[1]).write_text('after')", "{work}/after.txt"]
"""
    recipe = write_recipe(tmp_path, failing)
    assert main(["recipe", str(recipe), "--stages", "note", "fails", "after"]) == 3
    assert "stage 'fails' failed (exit 3)" in capsys.readouterr().err
    assert not (tmp_path / "work-3" / "after.txt").exists()
    (tmp_path / "allowed").mkdir()
    allowed = failing.replace('name = "fails"', 'name = "fails"\nallow_failure = true')
    allowed = write_recipe(tmp_path / "allowed", allowed)
    assert main(["recipe", str(allowed), "--stages", "note", "fails", "after"]) == 0
    assert (tmp_path / "allowed" / "work-3" / "after.txt").read_text() == "after"
    assert "[fails] exit 3, allowed" in capsys.readouterr().out


def test_every_stage_is_checked_before_the_first_runs(tmp_path, capsys):
    """A bad --set in the last stage is found before the first stage has run for an hour."""
    bad = TINY.replace('"train_vae.epochs=1"', '"train_vae.epoch=1"')
    recipe = write_recipe(tmp_path, bad)
    assert main(["recipe", str(recipe)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "stage 'vae'" in err[0] and "unknown key 'train_vae.epoch'" in err[0]
    assert not (tmp_path / "work-3").exists()  # nothing ran, not even the collection
    flag = write_recipe(tmp_path, TINY.replace('"--workers", "1"', '"--wrokers", "1"'))
    assert main(["recipe", str(flag)]) == 2
    assert "stage 'collect'" in capsys.readouterr().err and not (tmp_path / "work-3").exists()


def test_a_stage_whose_last_run_failed_is_run_again_though_its_done_file_exists(tmp_path, capsys):
    flaky = TINY + """
[[stage]]
name = "flaky"
script = ["-c", "import pathlib, sys; p = pathlib.Path(sys.argv[1]); first = not p.exists(); p.write_text('x'); \
sys.exit(4 if first else 0)", "{work}/flaky.txt"]
done = "{work}/flaky.txt"
"""
    recipe = write_recipe(tmp_path, flaky)
    assert main(["recipe", str(recipe), "--stages", "flaky"]) == 4  # wrote its done file, then failed
    assert (tmp_path / "work-3" / "flaky.txt").exists()
    capsys.readouterr()
    assert main(["recipe", str(recipe), "--stages", "flaky"]) == 0  # not finished: it runs again, and passes
    assert "the stage's last run failed: running it again" in capsys.readouterr().out
    assert main(["recipe", str(recipe), "--stages", "flaky"]) == 0
    assert "[flaky] finished" in capsys.readouterr().out


def test_a_missing_input_is_named_before_its_stage_runs(tmp_path, capsys):
    recipe = write_recipe(tmp_path)
    assert main(["recipe", str(recipe), "--stages", "vae"]) == 2
    assert f"stage 'vae' needs {tmp_path / 'work-3' / 'data'}, which does not exist" in capsys.readouterr().err


@pytest.mark.parametrize(("change", "message"), [
    (lambda t: t.replace('name = "note"', 'name = "vae"'), "two stages are named 'vae'"),
    (lambda t: t.replace("{work}/note.txt\"]", "{WORK}/note.txt\"]"), "{WORK} is not a var of this recipe"),
    (lambda t: t.replace('run = ["collect"', 'run = ["collects"'), "'collects' is not a worldplan command"),
    (lambda t: t.replace('done = "{work}/note.txt"', 'done = "{work}/note.txt"\nrun = ["config"]'),
     "give exactly one of run, script, select, compare (got run, script)"),
    (lambda t: t.replace("[[stage]]\nname = \"note\"", "[[stage]]\nnmae = \"x\"\nname = \"note\""),
     "stage 'note': unknown key 'nmae'"),
    (lambda t: t + "\n[selection]\ntrials = 0\n", "[selection].trials must be > 0"),
    (lambda t: t + "\n[gate]\nmin_se = \"two\"\n", "[gate].min_se must be float"),
    (lambda t: t.replace('SEED = "3"', "SEED = 3"), "every var is a string"),
    (lambda t: t.replace("[recipe]", "[recipes]"), "unknown key 'recipes'"),
    (lambda t: t + "\n[[stage]]\nname = \"c\"\ncompare = {a = \"x\"}\n", "stage 'c'.compare needs b, save"),
    (lambda t: t + "\n[[stage]]\nname = \"s\"\nselect = {vae = \"v\", mdrnn = \"m\", out = \"o\"}\n",
     "the keys vae and mdrnn are retired: a world model is one directory, give it as model = DIR"),
    (lambda t: t.replace('run = ["collect",', 'run = ["play", "--vae", "v.pt",'),
     "--no-progress): --vae is retired: a world model is one directory: give --model DIR"),
])
def test_a_bad_recipe_is_one_line_naming_what_is_wrong(tmp_path, capsys, change, message):
    recipe = tmp_path / "bad.toml"
    recipe.write_text(change(TINY))
    assert main(["recipe", str(recipe), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert not list(tmp_path.glob("work-*"))


def test_an_unknown_var_or_stage_is_refused(tmp_path, capsys):
    recipe = write_recipe(tmp_path)
    assert main(["recipe", str(recipe), "--var", "SEEDS=4"]) == 2
    assert "--var SEEDS: not a var of" in capsys.readouterr().err
    assert main(["recipe", str(recipe), "--stages", "train"]) == 2
    assert "--stages train: not a stage of tiny (collect, vae, note)" in capsys.readouterr().err


def test_an_optional_stage_runs_only_when_named_and_a_var_may_name_the_vars_above_it(tmp_path, capsys):
    recipe = write_recipe(tmp_path, """
[recipe]
name = "optional"
work = "{ROOT}/work"

[vars]
ROOT = "."
NAME = "a"
FILE = "{ROOT}/work/{NAME}.txt"

[[stage]]
name = "write"
script = ["-c", "import pathlib, sys; pathlib.Path(sys.argv[1]).write_text('written')", "{FILE}"]
done = "{FILE}"

[[stage]]
name = "ship"
optional = true
script = ["-c", "import pathlib, sys; pathlib.Path(sys.argv[1]).write_text('shipped')", "{ROOT}/work/shipped.txt"]
""")
    assert main(["recipe", str(recipe), "--var", "NAME=b"]) == 0
    work = tmp_path / "work"
    assert (work / "b.txt").read_text() == "written" and not (work / "shipped.txt").exists()
    out = capsys.readouterr().out
    assert "[ship] optional: runs only when named (--stages ship)" in out and "1 of 1 stages finished" in out
    assert main(["recipe", str(recipe), "--var", "NAME=b", "--stages", "ship"]) == 0
    assert (work / "shipped.txt").read_text() == "shipped"
    assert "optional = true" in (work / "recipe.toml").read_text()
    with pytest.raises(ConfigError, match=r"\{LATER\} is not a var"):
        parse_recipe("""
[recipe]
name = "x"
work = "w"
[vars]
EARLY = "{LATER}"
LATER = "1"
[[stage]]
name = "s"
script = ["-c", "pass"]
""")


def test_select_and_compare_stages_drive_the_selection_tracks_and_pair_under_the_gate(tmp_path):
    recipe = parse_recipe("""
[recipe]
name = "candidate"
work = "runs/x"
[vars]
M = "runs/x/value"
[selection]
first_seed = 9000
trials = 10
workers = 1
[gate]
min_tracks = 20
min_se = 2.5
[[stage]]
name = "select"
select = {model = "{M}", out = "{work}/select", set = ["planner.gas_cap=0.4"]}
[[stage]]
name = "compare"
compare = {a = "base.json", b = "{work}/select", save = "{work}/records", gate = true}
""")
    select, paired = recipe.stages
    assert stage_argv(select, recipe) == [
        "benchmark", "--trials", "10", "--first-seed", "9000", "--workers", "1", "--planner", "rhea", "--model",
        "runs/x/value", "--config", "src/worldplan/pretrained/rhea.toml", "--set", "planner.gas_cap=0.4", "--out",
        "runs/x/select", "--no-progress"]
    assert stage_argv(paired, recipe) == ["compare", "base.json", "runs/x/select", "--save", "runs/x/records",
                                          "--min-tracks", "20", "--min-se", "2.5"]
    with pytest.raises(ConfigError, match="select needs model, out"):
        parse_recipe('[recipe]\nname = "a"\nwork = "w"\n[[stage]]\nname = "s"\nselect = {set = []}\n')


@pytest.mark.parametrize("spec", ['{vae = "v", mdrnn = "m", out = "o"}', '{vae = "v", out = "o"}',
                                  '{model = "d", mdrnn = "m", out = "o"}'])
def test_a_select_stage_naming_the_model_as_vae_and_mdrnn_is_refused(spec):
    """A world model is one directory: a select stage's retired keys vae and mdrnn are refused in
    one line that names model = DIR, with --model or without."""
    with pytest.raises(ConfigError, match="stage 's'.select: the keys vae and mdrnn are retired: a world model is "
                                          "one directory, give it as model = DIR"):
        parse_recipe(f'[recipe]\nname = "a"\nwork = "w"\n[[stage]]\nname = "s"\nselect = {spec}\n')


def test_compare_pairs_two_records_and_the_gate_decides_the_exit_code(tmp_path, capsys):
    a, b = VALUE / "rhea-value0-seed0.json", VALUE / "rhea-value0.1-seed0.json"
    assert main(["compare", str(a), str(b), "--save", str(tmp_path / "records"), "--markdown",
                 str(tmp_path / "table.md")]) == 0
    out = capsys.readouterr().out
    assert "paired over 100 tracks: +41.7 +- 29.5" in out
    fresh = json.loads((tmp_path / "records" / "rhea-value0-seed0-vs-rhea-value0.1-seed0.json").read_text())
    committed = json.loads((VALUE / "rhea-value0-seed0-vs-rhea-value0.1-seed0.json").read_text())
    assert fresh["difference_mean"] == pytest.approx(committed["difference_mean"], abs=1e-6)
    assert (tmp_path / "table.md").read_text() == out.split("wrote ")[0].rstrip("\n") + "\n"
    assert main(["compare", str(a), str(b), "--min-tracks", "100", "--min-se", "2"]) == 1  # 41.7 < 2 x 29.5
    assert "gate: rhea-value0.1-seed0 - rhea-value0-seed0 = +41.7 +- 29.5 over 100 tracks: not 2 standard" in \
        capsys.readouterr().err
    assert main(["compare", str(a), str(b), "--min-tracks", "100", "--min-se", "1"]) == 0
    assert "gate: passed" in capsys.readouterr().out
    assert main(["compare", str(a), str(b), "--min-tracks", "101", "--min-se", "1"]) == 1
    assert "pairs 100 tracks; the gate needs 101" in capsys.readouterr().err
    assert main(["compare", str(a), str(b), "--min-se", "1"]) == 2
    assert main(["compare", str(a), str(tmp_path / "nothing")]) == 2


def test_the_shipped_recipes_parse(capsys):
    """Every recipe under benchmarks/recipes is valid, and a dry run names each of its stages."""
    recipes = sorted((Path(__file__).resolve().parents[1] / "benchmarks" / "recipes").glob("*.toml"))
    assert recipes
    for path in recipes:
        assert main(["recipe", str(path), "--dry-run"]) == 0, capsys.readouterr().err
        out = capsys.readouterr().out
        stages = parse_recipe(path.read_text(), str(path)).stages
        assert all(f"[{stage.name}] " in out for stage in stages), out
        assert f"0 of {len(stages)} stages finished" in out or "stages finished" in out


def test_the_headline_baselines_get_the_shipped_planners_compute():
    """The headline recipe's equal-compute vars are the shipped rhea.toml's: a planner shipped with
    another population, generations, horizon or action repeat fails here until the recipe follows."""
    from worldplan import pretrained
    from worldplan.config import load_config

    shipped = load_config(base_file=pretrained.tuned_planner("rhea")).planner
    recipe = parse_recipe((Path(__file__).resolve().parents[1] / "benchmarks/recipes/headline.toml").read_text())
    compute = {k: int(recipe.vars[k]) for k in ("POP", "GENS", "HORIZON", "REPEAT", "MCTS_ITERATIONS")}
    assert compute == {"POP": shipped.population, "GENS": shipped.generations, "HORIZON": shipped.horizon,
                       "REPEAT": shipped.action_repeat, "MCTS_ITERATIONS": shipped.population * shipped.generations}


def test_compare_reproduces_the_committed_comparison(tmp_path, capsys):
    """model1 with and without its value over 100 tracks: the committed A-vs-B.json regenerates from
    the two committed records, and the table written with --markdown is the one printed."""
    assert main(["compare", str(VALUE / "rhea-value0-seed0.json"), str(VALUE / "rhea-value0.1-seed0.json"),
                 "--save", str(tmp_path / "records"), "--markdown", str(tmp_path / "table.md")]) == 0
    out = capsys.readouterr().out
    name = "rhea-value0-seed0-vs-rhea-value0.1-seed0.json"
    committed, fresh = (json.loads((folder / name).read_text()) for folder in (VALUE, tmp_path / "records"))
    for key in ("a", "b", "tracks", "b_higher"):
        assert fresh[key] == committed[key], key
    for key in ("difference_mean", "difference_se", "difference_median"):
        assert fresh[key] == pytest.approx(committed[key], abs=1e-6), key
    assert "paired over 100 tracks: +41.7 +- 29.5" in out
    assert (tmp_path / "table.md").read_text() == out.split("wrote ")[0].rstrip("\n") + "\n"
