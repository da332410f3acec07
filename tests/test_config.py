import subprocess
import sys
from pathlib import Path

import pytest

from worldplan.cli import COMMANDS, main
from worldplan.config import Config, ConfigError, config_from_toml, describe, load_config, preset_names


def test_presets_exist_and_resolve():
    assert {"tiny", "thesis"} <= set(preset_names())
    assert load_config("tiny").collect.max_steps < load_config("thesis").collect.max_steps
    assert load_config("thesis").collect.episodes == 10000


@pytest.mark.parametrize("path", sorted(p for p in Path(__file__).parents[1].glob("benchmarks/**/*.toml")
                                         if not {"recipes", "manifests"} & set(p.parts)), ids=lambda p: p.name)
def test_every_benchmark_config_loads(path):
    """The configs of the benchmarks (the shipped models' training configs among them) name only
    real keys with valid values (the recipes under benchmarks/recipes and the manifests under
    benchmarks/manifests are not configs: tests/test_recipe.py and test_headline_table.py read them)."""
    load_config(config_file=path)


def test_overrides_apply_in_order_and_parse_toml_values(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text("[collect]\nmax_steps = 300\nseed = 9\n")
    cfg = load_config("tiny", path, ["collect.max_steps=200", "collect.policy=expert",
                                     "brownian.exclusive_gas_brake=true", "brownian.dt=1",
                                     "collect.mix={expert = 1, passive = 3}"])
    assert cfg.collect.max_steps == 200 and cfg.collect.seed == 9 and cfg.collect.policy == "expert"
    assert cfg.brownian.exclusive_gas_brake is True and cfg.brownian.dt == 1.0
    assert cfg.collect.mix == {"expert": 1.0, "passive": 3.0}


@pytest.mark.parametrize("override, message", [
    ("collect.max_step=3", "unknown key 'collect.max_step' (did you mean collect.max_steps?)"),
    ("colect.seed=3", "unknown section 'colect'"),
    ("collect.max_steps=abc", "collect.max_steps: expected an integer, got 'abc'"),
    ("collect.max_steps=2.5", "collect.max_steps: expected an integer"),
    ("collect.max_steps=0", "collect.max_steps: 0 is below the minimum 1"),
    ("expert.gas=1.5", "expert.gas: 1.5 is above the maximum 1.0"),
    ("collect.policy=random", "collect.policy: 'random' is not one of"),
    ("env.frame_size=32", "env.frame_size: 32 is not one of 64, 96"),
    ("brownian.exclusive_gas_brake=1", "brownian.exclusive_gas_brake: expected true or false"),
    ("collect.mix={car = 1}", "collect.mix.car: unknown name"),
    ("collect.mix={expert = 0}", "collect.mix: proportions must not all be zero"),
    ("collect.seed", "expected section.key=value"),
    ("collect.mix={expert = 1e308, brownian = 1e308}", "collect.mix.expert: 1e+308 is above the maximum 1e+06"),
    ("collect.start_mix={random = 1e308}", "collect.start_mix.random: 1e+308 is above the maximum 1e+06"),
    ("train_mdrnn.policy_weights={brownian = 1e10}", "train_mdrnn.policy_weights.brownian: 10000000000.0 is above "
                                                     "the maximum 100"),
    ("planner.value_weight=1e300", "planner.value_weight: 1e+300 is above the maximum 1000.0"),
])
def test_bad_values_are_one_line_errors_naming_the_key(override, message):
    with pytest.raises(ConfigError) as err:
        load_config("tiny", overrides=[override])
    assert message in str(err.value) and "\n" not in str(err.value)


def test_bad_files_and_presets_name_the_source(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[collect]\nmax_steps = 'many'\n")
    with pytest.raises(ConfigError, match="bad.toml: collect.max_steps: expected an integer"):
        load_config(config_file=bad)
    broken = tmp_path / "broken.toml"
    broken.write_text("[collect\n")
    with pytest.raises(ConfigError, match="broken.toml: not valid TOML"):
        load_config(config_file=broken)
    with pytest.raises(ConfigError, match="unknown preset 'huge'"):
        load_config("huge")
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(config_file=tmp_path / "none.toml")


def test_written_config_round_trips():
    cfg = load_config("tiny", overrides=["collect.seed=5"])
    assert config_from_toml(cfg.to_toml(), "x") == cfg


def test_every_field_has_a_doc():
    for section in Config().to_dict():
        for name, _kind, _default, doc in describe(type(getattr(Config(), section))):
            assert doc, f"{section}.{name} has no doc"


def test_cli_config_error_is_one_line_without_traceback():
    result = subprocess.run([sys.executable, "-m", "worldplan", "collect", "--preset", "tiny",
                             "--set", "collect.max_steps=-5"], capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stderr.strip() == ("worldplan collect: config error: collect.max_steps: -5 is below "
                                     "the minimum 1")
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("command", [c.name for c in COMMANDS])
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "--preset" in out and "--set" in out


def test_a_config_file_includes_others_first_and_its_own_tables_win(tmp_path):
    (tmp_path / "planners").mkdir()
    (tmp_path / "planners" / "mine.toml").write_text("[planner]\nhorizon = 7\npopulation = 9\n")
    (tmp_path / "collect.toml").write_text("[collect]\nseed = 3\n")
    recipe = tmp_path / "recipe.toml"
    recipe.write_text('include = ["planners/mine.toml", "collect.toml"]\n[planner]\npopulation = 4\n')
    cfg = load_config("tiny", recipe, ["planner.horizon=8"])
    assert (cfg.planner.horizon, cfg.planner.population, cfg.collect.seed) == (8, 4, 3)
    assert load_config(config_file=recipe).planner.horizon == 7  # relative to the including file


@pytest.mark.parametrize("text, message", [
    ('include = ["gone.toml"]\n', "gone.toml' does not exist (included by"),
    ('include = ["loop.toml"]\n', "includes itself ("),
    ('include = "other.toml"\n', "include must be a list of file names"),
])
def test_a_bad_include_is_a_one_line_error_naming_the_file(tmp_path, text, message):
    path = tmp_path / "loop.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(config_file=path)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_config_file_with_a_byte_order_mark_is_read_with_one_warning(tmp_path, capsys):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf[collect]\nseed = 7\n")  # as some editors save UTF-8
    assert load_config(config_file=path).collect.seed == 7
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "begins with a UTF-8 byte-order mark" in err[0]


def test_the_agents_two_files_are_one_model_directory_and_the_old_keys_say_so():
    from worldplan.config import ConfigError, load_config

    cfg = load_config(None, overrides=["collect.policy=agent", "collect.agent_model=src/worldplan/pretrained"])
    assert cfg.collect.agent_model == "src/worldplan/pretrained"
    with pytest.raises(ConfigError, match="collect.agent_model must name a model directory"):
        load_config(None, overrides=["collect.policy=agent"])
    # an older file's empty pair reads as nothing; a pair that is set is refused with its successor's name
    assert load_config(None, overrides=["collect.agent_vae=''", "collect.agent_mdrnn=''"]).collect.agent_model == ""
    with pytest.raises(ConfigError, match="collect.agent_vae is gone: give collect.agent_model"):
        load_config(None, overrides=["collect.agent_vae=src/worldplan/pretrained/vae.pt"])
