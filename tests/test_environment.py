"""What a record ran on: the environment in every record, runs and caches that cannot mix environments."""

import contextlib
import io
import json

import pytest

from grare_sim import environment as E
from grare_sim.cli import main
from grare_sim.errors import ConfigError
from grare_sim.bench.config import BenchConfig
from grare_sim.bench.run import run_bench
from grare_sim.rundir import RunDir
from grare_sim.sim import objects
from grare_sim.sim.objects import build


def test_environment_names_the_result_packages_gl_simd_and_lock():
    env = E.environment()
    assert set(E.RESULT_PACKAGES) <= set(env["packages"]) and env["packages"]["mujoco"]
    for k in ("python", "gl", "machine", "lock"):
        assert k in env
    assert env["simd"]["numpy"].startswith(("X86", "SSE", "AVX", "ASIMD", "NEON", "VSX", "none"))
    assert env["simd"]["torch"]
    json.dumps(env)  # JSON-ready


def test_differences_name_each_field_that_moved():
    a = E.environment()
    b = json.loads(json.dumps(a))
    assert E.differences(a, b) == []
    b["packages"]["mujoco"] = "9.9.9"
    b["simd"]["numpy"] = "X86_V2"
    assert E.differences(a, b) == [f"mujoco {a['packages']['mujoco']} / 9.9.9",
                                   f"simd.numpy {a['simd']['numpy']} / X86_V2"]
    assert "mujoco" in E.differences(None, a)[0] or E.differences(None, a)


def test_lock_pins_are_read_and_compared(tmp_path):
    lock = tmp_path / "requirements.lock"
    lock.write_text("numpy==0.0.1 \\\n    --hash=sha256:00\n    # via grare-sim\nmujoco==%s \\\n"
                    % E.version("mujoco") + "Torch_X[cpu]==1.0 ; python_version >= '3'\n")
    assert E.locked_versions(lock) == {"numpy": "0.0.1", "mujoco": E.version("mujoco"), "torch-x": "1.0"}
    assert E.lock_mismatches(lock) == [f"numpy {E.version('numpy')} / 0.0.1", "torch-x missing / 1.0"]


def test_the_repository_lock_pins_what_results_depend_on():
    pins = E.locked_versions()
    for dist in E.RESULT_PACKAGES:
        assert dist in pins, dist
    assert pins["torch"].startswith("2.13.0")  # pinned by pyproject.toml
    text = E.LOCK_FILE.read_text()
    assert text.count("--hash=sha256:") >= len(pins)  # every pin carries its hashes


def test_code_digest_ignores_comments_and_docstrings(tmp_path, monkeypatch):
    pkg = tmp_path / "digestpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    monkeypatch.syspath_prepend(str(tmp_path))
    digests = []
    for src in ('"""doc"""\ndef f(x):\n    return x + 1\n', '"""other doc"""\n# note\ndef f(x):  # why\n'
                '    """f."""\n    return x + 1\n', 'def f(x):\n    return x + 2\n'):
        (pkg / "m.py").write_text(src)
        E.code_digest.cache_clear()
        digests.append((E.code_digest("digestpkg.m"), E.code_digest("digestpkg.m:f")))
    assert digests[0] == digests[1] and digests[2][0] != digests[0][0] and digests[2][1] != digests[0][1]


def test_a_stale_object_entry_is_rebuilt_not_reused(tmp_path, monkeypatch, capsys):
    """An entry built by another library version (or older build code) is rebuilt, and the rebuild is said."""
    monkeypatch.setenv("GRARE_SIM_CACHE", str(tmp_path))
    first = objects.get_object("proc/box/4")
    meta = json.loads((first.visual_path.parent / "meta.json").read_text())
    assert meta["key"] == first.cache_key
    real = E.versions
    monkeypatch.setattr(E, "versions", lambda *d: {**real(*d), "coacd": "0.0.1"})  # another coacd built it
    n = len(build.REBUILT_STALE)
    assets = objects.build_objects(["proc/box/4"], progress=True)
    assert assets[0].cache_key != first.cache_key and build.REBUILT_STALE[n:] == ["proc/box/4"]
    assert "1 built (1 replacing entries built from other inputs)" in capsys.readouterr().out
    monkeypatch.setattr(E, "versions", real)
    again = objects.get_object("proc/box/4")  # and back: rebuilt once more, never read under the wrong key
    assert again.cache_key == first.cache_key and build.REBUILT_STALE[n:] == ["proc/box/4"] * 2


def test_scene_cache_key_follows_the_objects_and_the_settling_code(tmp_path, monkeypatch):
    from dataclasses import replace

    from grare_sim.sim import scene as S
    from grare_sim.sim.suites import recipe

    monkeypatch.setenv("GRARE_SIM_CACHE", str(tmp_path))
    r = recipe("smoke", 1, 3)
    assets = [objects.get_object(o) for o in r.object_ids]
    key = S._cache_key(r, assets)
    assert S._cache_key(r, [replace(assets[0], cache_key="other")] + assets[1:]) != key  # same mass, new geometry
    monkeypatch.setattr(S, "SETTLE_CODE", ("grare_sim.sim.settle", "grare_sim.sim.scene:scene_spec"))
    assert S._cache_key(r, assets) != key


def _write_suite(path, count):
    path.write_text(f'name = "edited"\nsplit = "seen"\nsources = ["proc"]\n[[groups]]\ndifficulty = "easy"\n'
                    f'scenes = [1, 1]\ncount = [{count}, {count}]\nmode = "packed"\n')


def test_a_suite_file_edited_between_two_runs_of_one_out_is_refused(tmp_path):
    from grare_sim.sim.suites import load_suite

    suite = tmp_path / "edited.toml"
    _write_suite(suite, 2)
    cfg = BenchConfig(suite=str(suite), orders=("detector",), max_cycles=1)
    out = tmp_path / "run"
    run_bench(cfg, out, progress=False, log=lambda *a: None)
    stored = json.loads((out / "config.json").read_text())
    assert stored["suite_sha"] and stored["environment"] == E.environment()
    _write_suite(suite, 3)
    load_suite.cache_clear()  # as a new process would read it
    with pytest.raises(ConfigError, match="another version of suite") as exc:
        run_bench(cfg, out, progress=False, log=lambda *a: None)
    assert "\n" not in str(exc.value)


def test_a_run_is_not_resumed_in_another_environment(tmp_path):
    rd = RunDir(tmp_path / "run")
    cfg = BenchConfig(suite="smoke").to_dict()
    old = dict(cfg, environment=dict(E.environment(), packages={**E.environment()["packages"], "mujoco": "3.2.0"}))
    rd.check_or_write_config(old)
    with pytest.raises(ConfigError, match=r"another environment \(mujoco 3.2.0 / ") as exc:
        rd.check_or_write_config(dict(cfg, environment=E.environment()))
    assert "\n" not in str(exc.value)


def test_report_refuses_to_pool_two_environments(tmp_path):
    env = E.environment()
    other = dict(env, simd={**env["simd"], "torch": "AVX512"}, packages={**env["packages"], "numpy": "1.26.4"})
    for name, e in (("a", env), ("b", other)):
        RunDir(tmp_path / name).check_or_write_config(dict(BenchConfig(suite="smoke").to_dict(), environment=e))
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["report", str(tmp_path / "a"), str(tmp_path / "b")]) == 2
    msg = err.getvalue().strip()
    assert "\n" not in msg and "one environment" in msg and "numpy" in msg and "simd.torch" in msg, msg


def test_eval_json_and_model_card_carry_the_environment(tmp_path):
    from grare_sim.rerank.card import write_model_card

    card = write_model_card(tmp_path / "card.md", {"detector": "antipodal", "environment": {"python": "3.0"}})
    text = card.read_text()
    assert "## Environment" in text and '"python": "3.0"' in text and E.environment()["packages"]["mujoco"] in text
    out = tmp_path / "eval.json"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["eval", "--suite", "smoke", "--frames", "1", "--orders", "detector", "--quiet",
                     "--json", str(out)]) == 0
    assert json.loads(out.read_text())["environment"] == E.environment()


def test_a_redrawn_scene_comes_from_the_same_suite_file(tmp_path, monkeypatch):
    """A packed draw that no layout places is redrawn from the file it came from, not the built-in suite
    that shares its name."""
    from grare_sim.sim import scene as S
    from grare_sim.sim.suites import recipe

    suite = tmp_path / "mine.toml"
    suite.write_text('name = "smoke"\nsplit = "seen"\nsources = ["proc"]\n[[groups]]\ndifficulty = "easy"\n'
                     'scenes = [1, 1]\ncount = [2, 2]\nmode = "packed"\n')
    first = recipe(str(suite), 1, 5)
    assert first.source == str(suite) and recipe("smoke", 1, 5).source == ""
    calls = []

    def once(r, **kw):
        calls.append(r)
        if len(calls) == 1:
            raise S._NoPackedLayout()
        return r

    monkeypatch.setattr(S, "_build_scene", once)
    got = S.build_scene(first)
    assert got.draw == 1 and got.source == str(suite) and all(o.startswith("proc/") for o in got.object_ids)
