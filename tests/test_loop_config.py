"""The loop's parameters as one frozen object: defaults in one place, overrides from the CLI, a TOML
file and the env, values hashed into a run's configuration, and the code behind them by version."""

import dataclasses
import json
import re
from pathlib import Path

import pytest

from grare_sim.bench.config import BenchConfig, physics_fingerprint
from grare_sim.errors import ConfigError
from grare_sim.loop.config import DEFAULT_LOOP, LoopConfig

ROOT = Path(__file__).resolve().parent.parent


def test_overrides_parse_by_the_fields_type_and_leave_the_rest():
    c = DEFAULT_LOOP.override(["max_ik_tries=20", "lift-height=0.1", "transfer_seeds=2,3"])
    assert (c.max_ik_tries, c.lift_height, c.transfer_seeds) == (20, 0.1, (2, 3))
    assert dataclasses.replace(c, max_ik_tries=40, lift_height=0.15, transfer_seeds=(0, 1)) == DEFAULT_LOOP
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.max_ik_tries = 3  # type: ignore[misc]


@pytest.mark.parametrize("items,message", [
    (["max_ik_trys=3"], r"^--loop: unknown loop parameter 'max_ik_trys'; valid choices: empty_observations_to_stop, "),
    (["max_ik_tries=many"], r"^--loop max_ik_tries='many': expected an integer$"),
    (["lift_height=high"], r"^--loop lift_height='high': expected a number$"),
    (["lift_height=-0.1"], r"^loop lift_height must be a finite number >= 0, got -0.1$"),
    (["max_plan_tries=0"], r"^loop max_plan_tries must be a positive integer, got 0$"),
    (["transfer_planner=prm"], r"^loop transfer_planner 'prm' is unknown; valid choices: rrtstar, rrtconnect$"),
    (["transfer_seeds="], r"^loop transfer_seeds must be a non-empty list of seeds"),
    (["min_place_height=0.5"], r"^loop min_place_height \(0.5\) is above place_height \(0.22\)$"),
    (["max_ik_tries"], r"^--loop 'max_ik_tries': expected KEY=VALUE"),
])
def test_a_bad_override_is_one_line_naming_the_problem(items, message):
    with pytest.raises(ConfigError, match=message) as e:
        DEFAULT_LOOP.override(items)
    assert "\n" not in str(e.value)


def test_a_toml_file_flat_or_as_a_loop_table(tmp_path):
    flat, table, bad = tmp_path / "a.toml", tmp_path / "b.toml", tmp_path / "c.toml"
    flat.write_text("max_plan_tries = 3\ntransfer_seeds = [4]\n")
    table.write_text("[loop]\nmax_plan_tries = 3\ntransfer_seeds = [4]\n")
    bad.write_text("[loop]\nmax_plan_tries = 3\nspeed = 2\n")
    assert LoopConfig.from_toml(flat) == LoopConfig.from_toml(table) == LoopConfig(max_plan_tries=3, transfer_seeds=(4,))
    with pytest.raises(ConfigError, match=r"c.toml: unknown loop parameter 'speed'; valid choices: "):
        LoopConfig.from_toml(bad)
    with pytest.raises(ConfigError, match=r"^--loop-config .*nothere.toml: no such file$"):
        LoopConfig.from_toml(tmp_path / "nothere.toml")
    (tmp_path / "d.toml").write_text("max_plan_tries = \n")
    with pytest.raises(ConfigError, match=r"^--loop-config .*d.toml: not a readable TOML file"):
        LoopConfig.from_toml(tmp_path / "d.toml")


def test_the_values_enter_the_runs_configuration_and_survive_its_json():
    base, other = BenchConfig(suite="smoke"), BenchConfig(suite="smoke", loop=LoopConfig(max_ik_tries=12))
    assert base.to_dict()["loop"] == DEFAULT_LOOP.to_dict() and other.to_dict()["loop"]["max_ik_tries"] == 12
    assert base.to_dict() != other.to_dict() and base.physics == other.physics  # values apart from code
    d = json.loads(json.dumps(other.to_dict()))
    back = BenchConfig(**{**d, "orders": tuple(d["orders"]), "scenes": tuple(d["scenes"])})
    assert back == other and isinstance(back.loop, LoopConfig)
    assert DEFAULT_LOOP.digest() != LoopConfig(max_ik_tries=12).digest()
    assert DEFAULT_LOOP.digest() == LoopConfig().digest()


def test_the_physics_fingerprint_holds_code_versions_not_source_bytes(monkeypatch):
    import grare_sim.loop.config as lc

    fp = physics_fingerprint()
    monkeypatch.setattr(lc, "LOOP_VERSION", lc.LOOP_VERSION + 1)
    assert physics_fingerprint() != fp
    monkeypatch.undo()
    assert physics_fingerprint() == fp == BenchConfig().physics


def test_the_bench_cli_builds_the_loop_from_a_file_and_items(tmp_path, capsys):
    from grare_sim.cli import main

    f = tmp_path / "loop.toml"
    f.write_text("max_plan_tries = 2\nlift_height = 0.12\n")
    assert main(["bench", "--suite", "smoke", "--loop-config", str(f), "--loop", "max_plan_tries=9",
                 "--loop", "nope=1", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown loop parameter 'nope'" in err[0]
    assert not (tmp_path / "run").exists()


def test_the_env_takes_a_loop_config_or_a_dict():
    from grare_sim.gym_env.pick_env import GraRePickEnv

    env = GraRePickEnv(suite="smoke", loop_config={"max_ik_tries": 5})
    assert env.loop_config == LoopConfig(max_ik_tries=5)
    with pytest.raises(ConfigError, match=r"unknown loop parameter 'ik'"):
        GraRePickEnv(suite="smoke", loop_config={"ik": 5})
    with pytest.raises(ConfigError, match=r"^loop_config must be a LoopConfig, a dict"):
        GraRePickEnv(suite="smoke", loop_config=5)


def test_no_loop_module_keeps_a_parameter_of_its_own():
    names = {f.name.upper() for f in dataclasses.fields(LoopConfig)}
    for mod in sorted((ROOT / "grare_sim" / "loop").glob("*.py")) + [ROOT / "grare_sim" / "planning" / "motion.py"]:
        consts = set(re.findall(r"^([A-Z_]+) *=", mod.read_text(), re.M))
        assert not consts & names, f"{mod.name} defines {sorted(consts & names)} beside LoopConfig"


def test_the_docs_table_lists_every_parameter_with_its_default():
    text = (ROOT / "docs" / "cell.md").read_text()
    rows = dict(re.findall(r"^\| `(\w+)` \| `([^`]*)` \|", text.split("## The loop's parameters")[1], re.M))
    assert set(rows) == {f.name for f in dataclasses.fields(LoopConfig)}
    for name, shown in rows.items():
        assert shown == str(getattr(DEFAULT_LOOP, name)), name


def test_a_new_golden_reference_with_a_moved_loop_at_the_same_version_is_refused(tmp_path, monkeypatch):
    from grare_sim import doctor
    from grare_sim.environment import environment

    ref = doctor.read_reference()
    assert ref["versions"] == doctor.code_versions()  # the stored reference names the code it measured
    moved = json.loads(json.dumps(ref["layers"]))
    moved["loop"]["grare"]["end"] = "moved"
    same_env = dict(ref, environment=environment())
    with pytest.raises(ConfigError, match=r"^the loop layer moved \(grare.end.*LOOP_VERSION = \d+: bump it"):
        doctor.check_versions(same_env, moved, environment())
    import grare_sim.loop.config as lc

    monkeypatch.setattr(lc, "LOOP_VERSION", lc.LOOP_VERSION + 1)
    doctor.check_versions(same_env, moved, environment())  # bumped: a new reference may be written
    monkeypatch.undo()
    doctor.check_versions(ref, moved, dict(environment(), python="0.0"))  # another environment moves layers itself
    doctor.check_versions(same_env, ref["layers"], environment())  # nothing moved


def test_the_tables_header_names_what_a_run_changed_from_the_defaults():
    from grare_sim.metrics.tables import run_settings

    assert run_settings(BenchConfig(suite="smoke").to_dict()) == ""
    cfg = BenchConfig(suite="smoke", max_cycles=5, loop=LoopConfig(max_ik_tries=12, transfer_seeds=(3,))).to_dict()
    assert run_settings(json.loads(json.dumps(cfg))) == ", max cycles 5, loop max_ik_tries=12 transfer_seeds=[3]"
