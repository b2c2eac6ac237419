"""Fuzzing the command line and suite files (Hypothesis): every input either passes validation or
fails with one of the project's one-line errors, never a traceback, never a changed run directory.

The work behind a validated command (episodes, frames, scenes) is replaced by a sentinel: what is
tested here is everything that happens before it.
"""

import contextlib
import io
import json
import math

import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

import grare_sim  # noqa: F401
from grare_sim import cli
from grare_sim.errors import GrareSimError
from grare_sim.rundir import ATTEMPTS_FILE, CONFIG_FILE, EPISODES_FILE
from grare_sim.sim.suites import load_suite


class Reached(Exception):
    """Validation passed and the real work would start here."""


def _reached(*args, **kwargs):
    raise Reached


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from grare_sim.bench.config import BenchConfig
    from grare_sim.rundir import RunDir, config_hash

    out = tmp_path_factory.mktemp("fuzzrun")
    cfg = BenchConfig(suite="smoke", orders=("detector", "random")).to_dict()
    rd = RunDir(out)
    rd.check_or_write_config(cfg)
    rd.append(EPISODES_FILE, [{"key": "detector/s1/e0", "order": "detector", "scene": 1, "episode": 0,
                               "error": "RuntimeError: recorded"}], config_hash(cfg))
    return out


def _snapshot(path):
    return {n: (path / n).read_bytes() for n in (CONFIG_FILE, ATTEMPTS_FILE, EPISODES_FILE) if (path / n).exists()}


junk = st.sampled_from(["", "a", "-1", "0", "1", "2", "3", "1,2", "1,,2", "0,1", "1,1", "x,y", "nan", "inf",
                        "-inf", "1e9", "0.5", "1.5", "99999999999", "detector", "grare", "oracle", "random",
                        "detector,grare", "detector,bogus", "antipodal", "cgn", "eg", "paper10", "smoke",
                        "test-seen,test-novel", "nosuch", "rrtstar", "rrtconnect", "prm", " ", "\u00e9", "--",
                        "/dev/null", "/nonexistent/x.pt", "0,0.5,1", "abc", "truth", "own", "pad", "graspnet",
                        "local", "ray", "auto", "bogus"])
nums = st.one_of(st.integers(-5, 5), st.integers(-2**40, 2**40), st.sampled_from(["nan", "inf", "1.5", "x"]))
OPTIONS = {
    "bench": ["--detector", "--suite", "--orders", "--seed", "--episodes-per-scene", "--scenes", "--workers",
              "--planner", "--checkpoint", "--lam", "--max-candidates", "--max-cycles", "--backend", "--address",
              "--masks"],
    "eval": ["--detector", "--suite", "--orders", "--seed", "--frames", "--checkpoint", "--lam", "--lams",
             "--max-candidates", "--masks", "--labels"],
    "scene": ["--suite", "--seed", "--index"],
}


@st.composite
def argvs(draw):
    cmd = draw(st.sampled_from(sorted(OPTIONS) + ["report", "view"]))
    if cmd in ("report", "view"):
        return [cmd, draw(st.sampled_from(["RUN", "/nonexistent", "README.md", ""]))] + \
            (["--scene", str(draw(nums))] if cmd == "view" and draw(st.booleans()) else [])
    argv = [cmd]
    for opt in draw(st.lists(st.sampled_from(OPTIONS[cmd]), max_size=4, unique=True)):
        argv += [opt, str(draw(st.one_of(junk, nums.map(str))))]
    if cmd == "bench":
        argv += ["--out", "RUN"] if draw(st.booleans()) else ["--out", "NEW"]
    return argv


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(argv=argvs())
@example(argv=["bench", "--workers", "3", "--out", "RUN"])  # fewer workers than asked, then a mismatched run
def test_cli_inputs_pass_validation_or_fail_in_one_line(argv, run_dir, tmp_path_factory, monkeypatch):
    import grare_sim.bench.run as bench
    import grare_sim.evaluate as evaluate
    import grare_sim.bench.report as report
    import grare_sim.sim.scene as scene
    import grare_sim.viz.viewer as viewer

    import grare_sim.bench.ray_backend as ray_backend

    monkeypatch.setattr(bench, "_run_locked", _reached)
    monkeypatch.setattr(ray_backend, "RayPool", _reached)  # starting Ray is work, not validation
    monkeypatch.setattr(evaluate, "evaluate_suite", _reached)
    monkeypatch.setattr(scene, "build_scene", _reached)
    monkeypatch.setattr(report, "write_plots", lambda *a, **k: [])
    monkeypatch.setattr(viewer, "view", _reached)
    new = tmp_path_factory.mktemp("new") / "run"
    argv = [str(run_dir) if a == "RUN" else str(new) if a == "NEW" else a for a in argv]
    before = _snapshot(run_dir)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = cli.main(argv)
        except Reached:
            code = None
        except SystemExit as exc:  # argparse: usage line + one error line, exit status 2
            assert exc.code == 2, argv
            code = "usage"
    lines = [x for x in err.getvalue().splitlines() if x.strip()]
    event(f"{argv[0]}: {code}")
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("grare-sim: error: "), (argv, lines)
    elif code == "usage":
        assert "error:" in lines[-1], (argv, lines)
    assert _snapshot(run_dir) == before, argv
    if code == 2 and "--out" in argv and str(new) in argv:
        assert not new.exists(), f"a failed command created its run directory: {argv}"


@pytest.mark.parametrize("cmd", ["eval", "bench"])
def test_bogus_masks_is_a_usage_error_naming_the_choices(cmd, tmp_path):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as exc:
        cli.main([cmd, "--masks", "bogus", *(["--out", str(tmp_path / "run")] if cmd == "bench" else [])])
    assert exc.value.code == 2 and not (tmp_path / "run").exists()
    last = err.getvalue().splitlines()[-1]  # quoting of the choices varies across Python versions
    assert "argument --masks: invalid choice: 'bogus'" in last and "own" in last and "truth" in last, last


def test_bench_config_with_bogus_masks_fails_in_one_line():
    from grare_sim.bench.config import BenchConfig
    from grare_sim.errors import ConfigError

    with pytest.raises(ConfigError, match=r"^unknown mask provider 'bogus'; valid choices: own, truth$"):
        BenchConfig(suite="smoke", masks="bogus").validate()


toml_values = st.one_of(st.integers(-3, 50), st.booleans(), st.text(max_size=5), st.floats(allow_nan=True),
                        st.lists(st.one_of(st.integers(-2, 12), st.text(max_size=2)), max_size=3))
KEYS = ["name", "description", "split", "sources", "ycb_fraction", "bogus"]
GROUP_KEYS = ["difficulty", "scenes", "count", "mode", "bogus"]


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, (int, str)):
        return json.dumps(v)
    return "[" + ", ".join(_toml(x) for x in v) + "]"


@st.composite
def suite_files(draw):
    good = {"split": "seen", "sources": ["ycb", "proc"]}
    raw = {k: draw(st.one_of(st.just(good.get(k)), toml_values)) for k in
           draw(st.lists(st.sampled_from(KEYS), max_size=4, unique=True))}
    raw = {k: v for k, v in raw.items() if v is not None}
    if draw(st.booleans()):
        raw.setdefault("split", "seen")
    lines = [f"{k} = {_toml(v)}" for k, v in raw.items()]
    for _ in range(draw(st.integers(0, 2))):
        good_g = {"difficulty": "easy", "scenes": [1, 2], "count": [2, 3], "mode": "pile"}
        lines.append("[[groups]]")
        for k in draw(st.lists(st.sampled_from(GROUP_KEYS), min_size=3, max_size=5, unique=True)):
            v = draw(st.one_of(st.just(good_g.get(k, 1)), toml_values))
            lines.append(f"{k} = {_toml(v)}")
    return "\n".join(lines) + "\n"


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=suite_files())
def test_suite_files_load_or_fail_in_one_line(text, tmp_path_factory):
    from grare_sim.sim.suites import recipe

    path = tmp_path_factory.mktemp("suite") / "fuzz.toml"
    path.write_text(text)
    load_suite.cache_clear()
    try:
        suite = load_suite(str(path))
        recipe(str(path), 1, 0)  # a suite that loads gives its first scene's recipe, or one line
        assert suite.num_scenes >= 1
        event("loads")
    except GrareSimError as exc:
        event("one-line error")
        assert "\n" not in str(exc) and str(exc), text
