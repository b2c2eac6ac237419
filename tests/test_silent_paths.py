"""Inputs that used to pass silently, end in a traceback or fail unclearly: each one now works or fails
in one project line before any work starts, and nothing recorded is lost.

Run directories are real (a two-episode smoke run); records with wrong types, output paths that
cannot be written and env arguments of wrong types are fuzzed with Hypothesis (derandomized).
"""

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import grare_sim  # noqa: F401
from grare_sim import cli
from grare_sim.errors import CheckpointError, ConfigError, GrareSimError, StorageError
from grare_sim.bench import run as bench
from grare_sim.bench.config import BenchConfig
from grare_sim.bench.run import run_bench
from grare_sim.rundir import ATTEMPTS_FILE, CONFIG_FILE, EPISODES_FILE, REJECTED_FILE, RunDir, config_hash

FUZZ = settings(deadline=None, derandomize=True, database=None, print_blob=False,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
CFG = BenchConfig(suite="smoke", orders=("detector",), max_cycles=1, max_candidates=64)


def _cli(argv) -> tuple:
    """(exit status, stdout, stderr lines) of one command, in this process."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main([str(a) for a in argv])
    return code, out.getvalue(), [x for x in err.getvalue().splitlines() if x.strip()]


def _one_line(code, lines, *words):
    assert code == 2 and len(lines) == 1 and lines[0].startswith("grare-sim: error: "), (code, lines)
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.fixture(scope="module")
def run_a(tmp_path_factory):
    """A finished two-episode run (smoke scenes 1 and 2, one cycle each)."""
    out = tmp_path_factory.mktemp("silent") / "a"
    run_bench(CFG, out, workers=1, progress=False, log=lambda m: None)
    return out


def _copy(src, dst):
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("*.png", ".lock", "summary.json"))
    return dst


# --- disk full mid-run, the resume, and the worker bound ---------------------------------------------

def test_a_write_failing_mid_run_is_one_line_and_the_resume_loses_nothing(run_a, tmp_path):
    out = _copy(run_a, tmp_path / "b")
    ep = (out / EPISODES_FILE).read_text().splitlines()
    first = json.loads(ep[0])["key"]
    (out / EPISODES_FILE).write_text(ep[0] + "\n")  # stopped after its first episode
    (out / ATTEMPTS_FILE).write_text("".join(a + "\n" for a in (out / ATTEMPTS_FILE).read_text().splitlines()
                                             if json.loads(a)["episode_key"] == first))
    kept = (out / EPISODES_FILE).read_bytes()
    limit = (out / ATTEMPTS_FILE).stat().st_size + 600  # the next episode's attempt line does not fit
    config = (out / CONFIG_FILE).read_bytes()  # a resume reads the config, never rewrites it (a larger file is fine)
    script = textwrap.dedent(f"""
        import resource, signal, sys
        from grare_sim import cli
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG), as on a full disk
        resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
        sys.exit(cli.main(["bench", "--suite", "smoke", "--orders", "detector", "--max-cycles", "1",
                           "--max-candidates", "64", "--workers", "1", "--quiet", "--out", {str(out)!r}]))
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    lines = [x for x in res.stderr.splitlines() if x.strip() and "Warning" not in x and "warn" not in x]
    assert res.returncode == 2, res.stderr[-3000:]
    assert len(lines) == 1 and lines[0].startswith("grare-sim: error: cannot write "), lines
    assert "nothing recorded before is lost" in lines[0] and "rerun the same command" in lines[0]
    assert (out / EPISODES_FILE).read_bytes() == kept and (out / CONFIG_FILE).read_bytes() == config
    log = []
    resumed = run_bench(CFG, out, workers=12, progress=False, log=log.append)
    assert any("1 worker process(es), not 12: 1 episode(s) to run" in m for m in log), log
    assert any("torn last line" in m for m in log), log
    assert bench.comparable(resumed) == bench.comparable(RunDir(run_a).read().episodes)  # same seed, same result
    assert "torn last line" in (out / REJECTED_FILE).read_text()


def test_an_append_that_fails_says_nothing_was_lost(tmp_path):
    rd = RunDir(tmp_path)
    (tmp_path / ATTEMPTS_FILE).symlink_to("/dev/full")  # every write: ENOSPC
    with pytest.raises(StorageError, match=r"No space left on device; nothing recorded before is lost") as e:
        rd.append(ATTEMPTS_FILE, [{"episode_key": "detector/s1/e0", "cycle": 1}], "0123456789ab")
    assert "\n" not in str(e.value)


def test_disk_full_at_the_start_is_one_line_and_leaves_no_temporary_file(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / f".{CONFIG_FILE}.{os.getpid()}.tmp").symlink_to("/dev/full")
    with pytest.raises(StorageError, match="cannot write .*config.json: No space left on device; nothing was run"):
        run_bench(CFG, out, workers=1, progress=False, log=lambda m: None)
    assert sorted(p.name for p in out.iterdir()) == []  # no config, no temporary, no lock
    lock = tmp_path / "locked"
    lock.mkdir()
    (lock / ".lock").symlink_to("/dev/full")
    with pytest.raises(StorageError, match=r"cannot write .*\.lock: .*; free space and rerun the same command"):
        RunDir(lock).lock()  # /dev/full refuses the PID (ENOSPC, or EINVAL for the truncation)


# --- output paths ---------------------------------------------------------------------------------

def test_json_and_out_that_cannot_be_written_fail_before_any_episode(tmp_path):
    new = tmp_path / "new"
    base = ["bench", "--suite", "smoke", "--orders", "detector", "--max-cycles", "1", "--workers", "1", "--quiet"]
    for extra, words in ((["--json", "/nonexistent/dir/x.json"], ["--json", "does not exist"]),
                         (["--json", str(tmp_path)], ["--json", "is a folder"]),
                         (["--json", ""], ["--json is empty"])):
        _one_line(*_cli(base + ["--out", new] + extra)[::2], *words)
        assert not new.exists()
    readme = tmp_path / "file.txt"
    readme.write_text("x")
    _one_line(*_cli(base + ["--out", readme])[::2], "is a file, not a folder")
    _one_line(*_cli(base + ["--out", ""])[::2], "--out is empty")
    _one_line(*_cli(base + ["--out", "/proc/grare-sim-test/run"])[::2], "cannot write the run directory")


def test_out_on_a_read_only_filesystem_is_one_line(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)],
                                           capture_output=True).returncode:
        pytest.skip("mounting a read-only filesystem needs root")
    try:
        code, _, lines = _cli(["bench", "--suite", "smoke", "--orders", "detector", "--out", ro / "run"])
        _one_line(code, lines, "read-only")
    finally:
        subprocess.run(["umount", str(ro)], check=True)


def test_scene_png_that_cannot_be_written_fails_before_the_scene_settles(tmp_path):
    for png, words in (("/nonexistent/dir/x.png", "does not exist"), (tmp_path, "is a folder"),
                       (tmp_path / "x.xyz", "no image writer for '.xyz'"), (tmp_path / "x", "without a suffix")):
        _one_line(*_cli(["scene", "--suite", "smoke", "--png", png])[::2], "--png", words)


# --- run-directory records --------------------------------------------------------------------------

def _records(run_a):
    return ((run_a / EPISODES_FILE).read_text().splitlines(), (run_a / ATTEMPTS_FILE).read_text().splitlines())


@pytest.mark.parametrize("file,field,value,words", [
    (EPISODES_FILE, "key", [1], "field 'key' must be a string"),
    (EPISODES_FILE, "cycles", "2", "field 'cycles' must be an integer"),
    (ATTEMPTS_FILE, "cycle", "1", "field 'cycle' must be an integer of at least 1"),
    (EPISODES_FILE, "key", "detector/s1/e9", "key 'detector/s1/e9' does not match its order, scene and episode"),
])
def test_records_with_wrong_types_are_reported_not_a_traceback(run_a, tmp_path, file, field, value, words):
    out = _copy(run_a, tmp_path / "r")
    lines = (out / file).read_text().splitlines()
    rec = json.loads(lines[0])
    rec[field] = value
    lines[0] = json.dumps(rec)
    (out / file).write_text("\n".join(lines) + "\n")
    code, _, err = _cli(["report", out])
    assert code == 0 and any(f"{out / file}:1: damaged: {words}" in x for x in err), err
    code, stdout, _ = _cli(["bench", "--out", out, "--repair"])
    assert code == 0 and "repaired" in stdout
    assert not RunDir(out).read().problems and words in (out / REJECTED_FILE).read_text()


def test_a_key_outside_the_config_and_a_line_without_a_run_hash_are_foreign(run_a, tmp_path):
    out = _copy(run_a, tmp_path / "f")
    h = config_hash(RunDir(out).read_config())
    ep, at = _records(run_a)
    outside = dict(json.loads(ep[0]), key="detector/s1/e9", episode=9)
    no_hash = {k: v for k, v in json.loads(ep[1]).items() if k != "run"}
    with open(out / EPISODES_FILE, "a") as fh:
        fh.write(json.dumps(dict(outside, run=h)) + "\n" + json.dumps(no_hash) + "\n")
    recs = RunDir(out).read()
    reasons = [p.reason for p in recs.problems]
    assert len(recs.episodes) == 2, "a foreign line was adopted"
    assert any("not in this run's configuration (episode 9 beyond the run's 1 per scene)" in r for r in reasons)
    assert any(r.startswith("foreign: no run hash") for r in reasons), reasons


def test_report_lists_each_skipped_record_with_file_and_line(run_a, tmp_path):
    out = _copy(run_a, tmp_path / "s")
    with open(out / EPISODES_FILE, "a") as fh:
        fh.write("#garbage\n")
    code, stdout, err = _cli(["report", out])
    assert code == 0 and f"grare-sim: {out / EPISODES_FILE}:3: damaged: not valid JSON" in err
    assert "Records skipped when reading the run directory: 1 damaged" in stdout


def test_report_refuses_one_run_named_twice_or_copied(run_a, tmp_path):
    _one_line(*_cli(["report", run_a, run_a])[::2], "twice")
    copy = _copy(run_a, tmp_path / "copy")
    _one_line(*_cli(["report", run_a, copy])[::2], "one run twice", "same configuration")


# Hypothesis: any field of a real record set to a value of another type is read, reported or repaired,
# never a traceback; the tables are written from whatever is kept.
wrong = st.one_of(st.none(), st.booleans(), st.integers(-3, 10**12), st.floats(allow_nan=True),
                  st.text(max_size=4), st.lists(st.integers(-1, 3), max_size=8),
                  st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


@settings(FUZZ, max_examples=60)
@given(data=st.data())
def test_fuzz_record_fields_of_wrong_types(run_a, tmp_path_factory, data):
    from grare_sim.bench.report import format_tables, summarize_run
    from grare_sim.viz.figures import fig_gain_loop, fig_scene, pick_scene

    out = _copy(run_a, tmp_path_factory.mktemp("fz") / "r")
    file = data.draw(st.sampled_from([EPISODES_FILE, ATTEMPTS_FILE]))
    lines = (out / file).read_text().splitlines()
    i = data.draw(st.integers(0, len(lines) - 1))
    rec = json.loads(lines[i])
    nested = [(k, s) for k, v in rec.items() if isinstance(v, dict) for s in v]
    where = data.draw(st.sampled_from(sorted(rec) + [f"{k}.{s}" for k, s in nested] + ["new_field"]))
    value = data.draw(wrong)
    if "." in where:
        k, s = where.split(".", 1)
        rec[k][s] = value
    else:
        rec[where] = value
    lines[i] = json.dumps(rec)
    (out / file).write_text("\n".join(lines) + "\n")
    recs = RunDir(out).read()
    event("reported" if recs.problems else "kept")
    assert all("\n" not in str(p) for p in recs.problems)
    summary = summarize_run(recs.config, recs.episodes, errors=recs.errors, skipped=recs.skipped())
    format_tables(summary)
    import matplotlib.pyplot as plt

    for fig in (fig_gain_loop(recs.config, recs.episodes), fig_scene(recs.config, recs.episodes, 1)):
        if fig is not None:
            plt.close(fig)
    pick_scene(recs.config, recs.episodes)
    rd = RunDir(out)
    rd.lock()
    try:
        rd.repair(recs)
    finally:
        rd.unlock()
    again = RunDir(out).read()
    assert not again.problems and not again.in_flight


# Hypothesis: output paths of every kind that cannot be written fail in one line before the work.
class Reached(Exception):
    pass


def _reached(*a, **k):
    raise Reached


@settings(FUZZ, max_examples=60)
@given(kind=st.sampled_from(["empty", "blank", "file", "dir", "missing_parent", "under_file", "proc", "long",
                             "new", "existing_run"]),
       option=st.sampled_from(["--out", "--json", "--png", "--plots"]))
def test_fuzz_output_paths(run_a, tmp_path_factory, monkeypatch, kind, option):
    import grare_sim.bench.report as report
    import grare_sim.sim.suites as suites

    base = tmp_path_factory.mktemp("paths")
    (base / "file.txt").write_text("x")
    path = {"empty": "", "blank": "  ", "file": base / "file.txt", "dir": base, "missing_parent": "/nonexistent/a/b",
            "under_file": base / "file.txt" / "x", "proc": "/proc/grare-sim-test/x", "long": base / ("a" * 300),
            "new": base / "new.png", "existing_run": run_a}[kind]
    monkeypatch.setattr(bench, "_preflight", _reached)  # the work starts here (detector and orders built)
    monkeypatch.setattr(suites, "recipe", _reached)  # the scene's work
    monkeypatch.setattr(report, "write_plots", _reached)  # the report's
    argv = {"--out": ["bench", "--suite", "smoke", "--out", path],
            "--json": ["bench", "--suite", "smoke", "--out", base / "run", "--json", path],
            "--png": ["scene", "--suite", "smoke", "--png", path],
            "--plots": ["report", run_a, _copy_once(run_a, base), "--plots", path]}[option]
    try:
        code, _, lines = _cli(argv)
    except Reached:
        event(f"{option} {kind}: accepted")
        return
    event(f"{option} {kind}: {code}")
    if option == "--plots" and code == 2:
        assert "one run twice" in lines[0] or "--plots" in lines[0], lines
    assert code == 2 and len(lines) == 1 and lines[0].startswith("grare-sim: error: "), (argv, code, lines)
    assert not (base / "run").exists()


def _copy_once(run_a, base):
    """A second run to pool with the first: the same run with another seed in its config."""
    other = base / "seed1"
    if not other.exists():
        _copy(run_a, other)
        cfg = json.loads((other / CONFIG_FILE).read_text())
        cfg["seed"] = 1
        (other / CONFIG_FILE).write_text(json.dumps(cfg))
    return other


# --- checkpoints ------------------------------------------------------------------------------------

def test_checkpoint_that_is_a_folder_empty_or_non_finite_fails_before_any_episode(tmp_path):
    import torch

    from grare_sim.orders.grare import GraReOrder
    from grare_sim.paths import POLICIES
    from grare_sim.rerank.checkpoint import checkpoint_meta, load_checkpoint, save_checkpoint

    with pytest.raises(CheckpointError, match="is a folder, not a file"):
        load_checkpoint(tmp_path)
    with pytest.raises(CheckpointError, match="checkpoint path is empty"):
        GraReOrder(checkpoint="")
    model, _ = load_checkpoint(POLICIES / "grare-antipodal.pt")
    name, t = next((k, v) for k, v in model.state_dict().items() if v.is_floating_point())
    with torch.no_grad():
        t.view(-1)[0] = float("nan")
    bad = save_checkpoint(tmp_path / "nan.pt", model, checkpoint_meta(POLICIES / "grare-antipodal.pt"))
    with pytest.raises(CheckpointError, match=f"holds 1 non-finite value\\(s\\) in {name}"):
        load_checkpoint(bad)
    base = ["bench", "--suite", "smoke", "--orders", "detector,grare", "--max-cycles", "1", "--workers", "1"]
    for ckpt, words in ((bad, "non-finite"), (tmp_path, "is a folder"), ("", "--checkpoint is empty")):
        _one_line(*_cli(base + ["--checkpoint", ckpt, "--out", tmp_path / "run"])[::2], words)
        assert not (tmp_path / "run").exists()


def test_detector_kwargs_error_lists_only_the_options_it_can_set(tmp_path):
    code, _, lines = _cli(["bench", "--suite", "smoke", "--detector-kwargs", "threads=1", "--out", tmp_path / "r"])
    _one_line(code, lines, "detector 'antipodal' has no option 'threads'", "voxel_size")
    listed = lines[0].split("valid options: ")[1].split(", ")
    assert "max_candidates" not in listed and "seed" not in listed and "num_seeds" in listed
    _one_line(*_cli(["bench", "--suite", "smoke", "--detector-kwargs", "seed=1", "--out", tmp_path / "r"])[::2],
              "cannot set 'seed': use --seed")


def test_scenes_given_but_empty_is_refused(tmp_path):
    for text in (",", "", " , ", "1,,2"):
        _one_line(*_cli(["bench", "--suite", "smoke", "--scenes", text, "--out", tmp_path / "r"])[::2],
                  "--scenes takes a comma list of integers")
    assert not (tmp_path / "r").exists()


def test_view_of_a_file_that_is_not_a_recording_is_one_line(tmp_path):
    text = tmp_path / "afile"
    text.write_text("hello\n")
    _one_line(*_cli(["view", text])[::2], "is not a Rerun recording")


# --- the env ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kw,words", [
    ({"max_candidates": 3.7}, "max_candidates must be an integer in 1-1024, got 3.7"),
    ({"max_candidates": "abc"}, "got 'abc'"), ({"max_candidates": None}, "got None"),
    ({"max_candidates": float("nan")}, "got nan"), ({"max_candidates": True}, "got True"),
    ({"depth_noise": "no"}, "depth_noise must be True or False, got 'no'"),
    ({"privileged_labels": 1}, "privileged_labels must be True or False"),
    ({"scene_index": "1"}, "scene_index must be an integer in 1-2 (the scenes of suite 'smoke'), got '1'"),
    ({"scene_index": 1.7}, "got 1.7"), ({"scene_index": 3}, "got 3"),
    ({"scene_seed": -5}, "scene_seed must be an integer in 0-2147483647, got -5"), ({"scene_seed": 2**31}, "got"),
    ({"detector_kwargs": [1]}, "detector_kwargs must be a dict"), ({"robot": 3}, "robot must be"),
    ({"planner": ["rrtstar"]}, "unknown planner"), ({"suite": 5}, "unknown suite 5"),
])
def test_env_arguments_of_wrong_types_are_one_line(kw, words):
    from grare_sim.gym_env.pick_env import GraRePickEnv

    with pytest.raises(ConfigError) as e:
        GraRePickEnv(**{"suite": "smoke", **kw})
    assert words in str(e.value) and "\n" not in str(e.value)


@pytest.fixture(scope="module")
def env():
    from grare_sim.gym_env.pick_env import GraRePickEnv

    e = GraRePickEnv(suite="smoke", max_candidates=16)
    yield e
    e.close()


@pytest.mark.parametrize("options,words", [
    ({"scene_index": 1.7}, "scene_index must be an integer in 1-2"), ({"scene_index": "1"}, "got '1'"),
    ({"scene_seed": -5}, "scene_seed must be an integer in 0-2147483647, got -5"),
    ({"scene_seed": 1.0}, "got 1.0"), ({"scene": 1}, "unknown reset option 'scene'; valid choices"),
    ([1], "reset options must be a dict"),
])
def test_reset_options_of_wrong_types_are_one_line_before_any_scene_is_built(env, options, words):
    from grare_sim.errors import EnvStateError

    with pytest.raises(ConfigError) as e:
        env.reset(seed=0, options=options)
    assert words in str(e.value) and "\n" not in str(e.value)
    assert not env._scene_cache
    with pytest.raises(EnvStateError, match="after a reset\\(\\) that failed"):
        env.step(np.zeros(16, np.float32))


def _suite_file(path, name):
    path.write_text(f'name = "{name}"\nsplit = "seen"\nsources = ["proc"]\n[[groups]]\ndifficulty = "easy"\n'
                    f'scenes = [1, 1]\ncount = [4, 4]\nmode = "pile"\n')
    return str(path)


def test_env_builds_the_scenes_of_its_suite_file_whatever_its_name(tmp_path):
    """A suite file is read by its path: one named like a built-in suite does not turn into it, and one with
    a name of its own resets. info["scene"] names the scene (its recipe), by design also without labels."""
    import gymnasium as gym

    from grare_sim.sim.suites import recipe

    for name in ("smoke", "mine-unique"):
        path = _suite_file(tmp_path / f"{name}.toml", name)
        env = gym.make("GraRePick-v0", suite=path, max_candidates=16)
        try:
            _, info = env.reset(seed=0)
        finally:
            env.close()
        scene = info["scene"]
        assert scene["suite"] == name and len(scene["objects"]) == 4, scene  # smoke's scenes hold 3
        assert scene["objects"] == list(recipe(path, 1, scene["seed"]).object_ids)  # public: from suite, index, seed
        assert "remaining" not in info and "privileged_labels" not in info


def test_checked_actions_leave_an_async_vector_env_usable_after_a_bad_action():
    import gymnasium as gym

    from grare_sim.errors import ActionError
    from grare_sim.gym_env.vector import CheckedActions

    envs = CheckedActions(gym.make_vec("GraRePick-v0", num_envs=2, vectorization_mode="async", suite="smoke",
                                       scene_index=1, max_candidates=16))
    try:
        envs.reset(seed=[0, 1])
        bad = np.zeros((2, 16), np.float32)
        bad[1, 3] = np.nan
        with pytest.raises(ActionError, match=r"^sub-env 1: action must be .* first nan at slot 3$"):
            envs.step(bad)
        with pytest.raises(ActionError, match=r"one row per sub-env; got shape \(16,\)"):
            envs.step(np.zeros(16, np.float32))
        _, rew, _, _, infos = envs.step(np.zeros((2, 16), np.float32))  # the workers are still there
        assert rew.shape == (2,) and list(infos["cycle"]) == [1, 1]
    finally:
        envs.close()


# Hypothesis: env arguments of any type build the env or fail in one project line; what is accepted
# is taken as given (never rounded, never read as truthy).
env_values = st.one_of(st.none(), st.booleans(), st.integers(-3, 2**32), st.floats(allow_nan=True),
                       st.text(max_size=4), st.lists(st.integers(0, 3), max_size=2),
                       st.dictionaries(st.text(max_size=3), st.integers(), max_size=1),
                       st.sampled_from([np.int64(3), np.float32(2.0), np.bool_(True), "rrtstar", "smoke", "1"]))
ENV_ARGS = ["max_candidates", "depth_noise", "privileged_labels", "scene_index", "scene_seed", "detector_kwargs",
            "planner", "robot", "render_mode", "detector"]


@settings(FUZZ, max_examples=150)
@given(kw=st.dictionaries(st.sampled_from(ENV_ARGS), env_values, min_size=1, max_size=3))
def test_fuzz_env_arguments_of_wrong_types(kw):
    from grare_sim.gym_env.pick_env import GraRePickEnv

    try:
        env = GraRePickEnv(suite="smoke", **kw)
    except GrareSimError as exc:
        event("one-line error")
        assert str(exc) and "\n" not in str(exc), kw
        return
    event("built")
    for k, v in kw.items():
        if k == "max_candidates":
            assert env.n == v and not isinstance(v, (bool, float, np.floating))
        elif k in ("depth_noise", "privileged_labels"):
            assert isinstance(v, (bool, np.bool_))
        elif k in ("scene_index", "scene_seed") and v is not None:
            assert getattr(env, k) == v and not isinstance(v, (bool, float, str, np.floating))
    env.close()


@settings(FUZZ, max_examples=100)
@given(options=st.one_of(env_values, st.dictionaries(st.sampled_from(["scene_index", "scene_seed", "other"]),
                                                    env_values, min_size=1, max_size=2)))
def test_fuzz_reset_options_of_wrong_types(env, options):
    def valid(k, v):
        ok = isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))
        return v is None or (ok and (1 <= v <= 2 if k == "scene_index" else 0 <= v < 2**31))

    if options is None or (isinstance(options, dict) and all(k != "other" and valid(k, v)
                                                              for k, v in options.items())):
        event("valid (not reset: that builds a scene)")
        return
    with pytest.raises(GrareSimError) as e:
        env.reset(seed=0, options=options)
    assert "\n" not in str(e.value)
    assert not env._scene_cache
