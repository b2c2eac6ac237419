"""grare-sim bench: resumable results, worker-count invariance, tables, Rerun files."""

import json

import pytest

import grare_sim  # noqa: F401
from grare_sim.bench import run as bench
from grare_sim.bench.config import BenchConfig
from grare_sim.bench.run import run_bench
from grare_sim.rundir import load_records, load_run
from grare_sim.errors import ConfigError
from grare_sim.bench.report import format_tables, summarize_run

CFG = BenchConfig(suite="smoke", orders=("detector", "random"), scenes=(1,), max_cycles=2, max_candidates=100)


def _strip(episodes):
    """Everything but wall-clock fields, for comparing runs."""
    return bench.comparable(episodes)


@pytest.fixture(scope="module")
def one_worker_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench1")
    return out, run_bench(CFG, out, workers=1, progress=False)


def test_one_and_two_workers_give_identical_results(one_worker_run, tmp_path):
    _, eps1 = one_worker_run
    eps2 = run_bench(CFG, tmp_path, workers=2, progress=False)
    assert len(eps1) == 2
    assert _strip(eps1) == _strip(eps2)


def test_resume_after_a_kill_reruns_only_the_lost_episode(one_worker_run, tmp_path, monkeypatch):
    src, eps = one_worker_run
    # a run killed while writing: the first episode finished, the second's line is torn
    (tmp_path / "config.json").write_text((src / "config.json").read_text())
    lines = (src / "episodes.jsonl").read_text().splitlines()
    first = json.loads(lines[0])
    (tmp_path / "episodes.jsonl").write_text(lines[0] + "\n" + lines[1][: len(lines[1]) // 2])
    att = [a for a in (src / "attempts.jsonl").read_text().splitlines() if json.loads(a)["episode_key"] == first["key"]]
    (tmp_path / "attempts.jsonl").write_text("\n".join(att) + "\n")
    calls = []
    real = bench.run_episode

    def counting(cfg, task, out_dir=None):
        calls.append(task.key)
        return real(cfg, task, out_dir)

    monkeypatch.setattr(bench, "run_episode", counting)
    resumed = run_bench(CFG, tmp_path, workers=1, progress=False)
    assert calls == [k for k in sorted(e["key"] for e in eps) if k != first["key"]]
    assert _strip(resumed) == _strip(eps)
    _, loaded = load_run(tmp_path)
    assert _strip(loaded) == _strip(eps)


def test_mismatched_config_for_an_existing_run_is_one_line(one_worker_run):
    out, _ = one_worker_run
    other = BenchConfig(**{**CFG.to_dict(), "seed": 1, "orders": CFG.orders, "scenes": CFG.scenes})
    with pytest.raises(ConfigError, match="another configuration \\(seed: 0 there, 1 now\\)"):
        run_bench(other, out, workers=1, progress=False)


def test_table_printer_on_recorded_data(one_worker_run):
    out, _ = one_worker_run
    cfg, eps = load_run(out)
    text = format_tables(summarize_run(cfg, eps))
    for needle in ("GSR %", "CR %", "MCF", "LAT s", "detector / random", "Planning trace", "Failure kinds",
                   "Latency per executed attempt", "scene  1 (easy"):
        assert needle in text


def test_rerun_recording_of_a_small_episode(tmp_path):
    from rerun.chunk import RrdReader

    cfg = BenchConfig(**{**CFG.to_dict(), "orders": ("detector",), "scenes": (1,), "max_cycles": 1,
                         "rerun": True})
    eps = run_bench(cfg, tmp_path, workers=1, progress=False)
    path = eps[0]["rerun"]
    paths = {str(c.entity_path) for c in RrdReader(path).stream().to_chunks()}
    for entity in ("/world/camera/rgb", "/world/camera/depth", "/world/camera/segmentation", "/world/cloud",
                   "/world/candidates/detector", "/world/objects/obj0", "/log/attempt", "/metrics/success"):
        assert entity in paths, (entity, sorted(paths))


def test_seed_table_pools_runs(one_worker_run):
    from grare_sim.bench.report import format_seed_table

    out, _ = one_worker_run
    cfg, eps = load_run(out)
    s = summarize_run(cfg, eps)
    text = format_seed_table([(cfg, s), (dict(cfg, seed=1), s)])
    assert "mean+-sd" in text and "GSR detector" in text
    assert f"{s['orders']['detector']['GSR']:.2f}+-0.00" in text


def test_plots_go_to_a_new_folder(one_worker_run, tmp_path):
    from pathlib import Path

    from grare_sim.bench.report import write_plots

    src, _ = one_worker_run
    cfg, eps = load_run(src)
    files = write_plots(summarize_run(cfg, eps), eps, tmp_path / "pooled" / "plots")
    names = {Path(p).name for p in files}
    assert {"completion_matrix.png", "rank_scatter.png", "difficulty.png"} <= names
    assert all(Path(p).is_file() and Path(p).stat().st_size for p in files)


def _copy_run(src, dst):
    import shutil

    for name in ("config.json", "attempts.jsonl", "episodes.jsonl"):
        shutil.copy(src / name, dst / name)


def test_damaged_middle_line_is_repaired_on_resume_and_records_equal_an_uninterrupted_run(one_worker_run, tmp_path,
                                                                                         capsys):
    src, eps = one_worker_run
    _copy_run(src, tmp_path)
    lines = (tmp_path / "attempts.jsonl").read_text().splitlines()
    lines[0] = lines[0][:-7]  # the first episode's first attempt loses its end
    (tmp_path / "attempts.jsonl").write_text("\n".join(lines) + "\n")
    key = json.loads((src / "attempts.jsonl").read_text().splitlines()[0])["episode_key"]
    calls = []
    real = bench.run_episode
    bench.run_episode = lambda cfg, task, out_dir=None: calls.append(task.key) or real(cfg, task, out_dir)
    try:
        resumed = run_bench(CFG, tmp_path, workers=1, progress=False, log=print)
    finally:
        bench.run_episode = real
    out = capsys.readouterr().out
    assert f"attempts.jsonl:1: damaged" in out and "repaired" in out
    assert calls == [key]
    assert _strip(resumed) == _strip(eps)
    recs = load_records(tmp_path)
    assert not recs.problems and not recs.in_flight


def test_kill_9_at_a_random_point_then_resume_equals_an_uninterrupted_run(one_worker_run, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    import numpy as np

    src, eps = one_worker_run
    script = (f"from grare_sim.bench.run import BenchConfig, run_bench\n"
              f"cfg = BenchConfig(**{{**{CFG.to_dict()!r}, 'orders': {CFG.orders!r}, 'scenes': {CFG.scenes!r}}})\n"
              f"run_bench(cfg, {str(tmp_path)!r}, workers=1, progress=False)\n")
    proc = subprocess.Popen([sys.executable, "-c", script])
    delay = float(np.random.default_rng(17).uniform(3.0, 15.0))  # a fixed "random" point: reproducible
    time.sleep(delay)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    resumed = run_bench(CFG, tmp_path, workers=1, progress=False, log=lambda m: None)
    assert _strip(resumed) == _strip(eps)
    assert not load_records(tmp_path).problems


def test_deleted_config_is_refused_and_nothing_is_relabelled(one_worker_run, tmp_path):
    src, _ = one_worker_run
    _copy_run(src, tmp_path)
    (tmp_path / "config.json").unlink()
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    other = BenchConfig(**{**CFG.to_dict(), "seed": 7, "orders": CFG.orders, "scenes": CFG.scenes})
    with pytest.raises(ConfigError, match="holds records but no config.json"):
        run_bench(other, tmp_path, workers=1, progress=False)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_an_errored_episode_is_counted_and_excluded_from_pairing(one_worker_run, tmp_path, monkeypatch):
    from grare_sim.bench.report import format_tables, summarize_run

    src, eps = one_worker_run
    real = bench.run_episode

    def failing(cfg, task, out_dir=None):
        if task.order == "random":
            raise RuntimeError("injected failure")
        return real(cfg, task, out_dir)

    monkeypatch.setattr(bench, "run_episode", failing)
    run_bench(CFG, tmp_path, workers=1, progress=False)
    recs = load_records(tmp_path)
    assert [e["key"] for e in recs.errors] == ["random/s1/e0"] and len(recs.episodes) == 1
    s = summarize_run(recs.config, recs.episodes, errors=recs.errors)
    assert s["errors"] == {"detector": 0, "random": 1}
    assert s["paired"]["units"] == 0 and s["paired"]["excluded"] == 1
    text = format_tables(s)
    assert "Errored episodes" in text and "random 1" in text and "1 excluded" in text
    # an error is a recorded outcome: resuming does not run it again
    monkeypatch.setattr(bench, "run_episode", lambda *a, **k: pytest.fail("re-ran a finished episode"))
    run_bench(CFG, tmp_path, workers=1, progress=False)


def test_paired_statistics_in_the_table(one_worker_run):
    from grare_sim.bench.report import format_tables, summarize_run

    out, _ = one_worker_run
    recs = load_records(out)
    s = summarize_run(recs.config, recs.episodes)
    p = s["paired"]
    assert p["units"] == 1 and p["excluded"] == 0
    assert set(p["random"]) == {"GSR", "CR", "MCF"} and p["random"]["GSR"]["resamples"] == 10_000
    text = format_tables(s)
    assert "Paired against the detector order" in text
    if not p["random"]["GSR"]["significant"]:
        assert "no significant difference" in text


def test_ray_tasks_give_the_records_of_one_local_worker(one_worker_run, tmp_path):
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'grare-sim[ray]')")
    _, eps1 = one_worker_run
    eps = run_bench(CFG, tmp_path, workers=2, progress=False, backend="ray")
    assert _strip(eps) == _strip(eps1)


def test_backend_options_are_checked(tmp_path):
    with pytest.raises(ConfigError, match="unknown backend 'slurm'; valid choices: local, ray"):
        run_bench(CFG, tmp_path / "a", progress=False, backend="slurm")
    with pytest.raises(ConfigError, match="--address names a Ray cluster"):
        run_bench(CFG, tmp_path / "b", progress=False, address="auto")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_resuming_a_run_with_other_grare_weights_is_refused(tmp_path, monkeypatch):
    import torch

    from grare_sim.rerank.checkpoint import _read, atomic_torch_save, save_checkpoint
    from grare_sim.rerank.config import GraReConfig
    from grare_sim.rerank.model import GraReModel

    small = dict(feature_dim=32, candidate_hidden=32, point_mlp=(16, 16), local_hidden=32, fusion_hidden=32,
                 object_dim=16, object_point_mlp=(8, 16), dropout=0.0)

    def save(seed):
        torch.manual_seed(seed)
        return save_checkpoint(tmp_path / "grare.pt", GraReModel(GraReConfig(**small)).eval(),
                               meta={"variant": "full", "dataset": {"detector": "antipodal"}})

    ckpt = save(0)
    monkeypatch.setattr(bench, "_run_locked", lambda *a, **k: [])  # the configuration is what is checked
    cfg = BenchConfig(**{**CFG.to_dict(), "orders": ("detector", "grare"), "scenes": CFG.scenes,
                         "checkpoint": str(ckpt)})
    out = tmp_path / "run"
    run_bench(cfg, out, workers=1, progress=False)
    recorded = json.loads((out / "config.json").read_text())["weights"]
    assert set(recorded) == {"grare"} and len(recorded["grare"]) == 12
    ck = _read(ckpt)  # new metadata, the same weights: the same run
    ck["meta"]["command"] = "moved"
    atomic_torch_save(ck, ckpt)
    run_bench(cfg, out, workers=1, progress=False)
    save(1)  # retrained at the same path: another run
    with pytest.raises(ConfigError, match=r"another configuration \(weights: .*use a new --out") as err:
        run_bench(cfg, out, workers=1, progress=False)
    assert "\n" not in str(err.value)


def test_each_scene_is_built_once_before_its_episodes(tmp_path, monkeypatch):
    calls = []
    real_prepare, real_episode = bench.prepare_scene, bench.run_episode
    monkeypatch.setattr(bench, "prepare_scene",
                        lambda cfg, s, e: calls.append(("prepare", s, e)) or real_prepare(cfg, s, e))
    monkeypatch.setattr(bench, "run_episode",
                        lambda cfg, task, out_dir=None: calls.append(("episode", task.key)) or
                        real_episode(cfg, task, out_dir))
    run_bench(CFG, tmp_path, workers=1, progress=False)
    assert calls == [("prepare", 1, 0), ("episode", "detector/s1/e0"), ("episode", "random/s1/e0")]
    from grare_sim.bench.worker import prepare_scene

    assert prepare_scene(CFG, 1, 0) is False  # built and cached: nothing left to build


def test_a_failing_scene_build_is_left_to_its_episodes_to_record(one_worker_run, tmp_path, monkeypatch):
    def broken(cfg, s, e):
        raise RuntimeError("injected build failure")

    monkeypatch.setattr(bench, "prepare_scene", broken)
    eps = run_bench(CFG, tmp_path, workers=1, progress=False)
    assert _strip(eps) == _strip(one_worker_run[1])


def test_worker_processes_run_one_blas_thread_unless_the_user_set_a_number(monkeypatch):
    import multiprocessing as mp
    import os

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    with bench._one_blas_thread():
        with mp.get_context("spawn").Pool(1) as pool:
            seen = pool.apply(os.getenv, ("OPENBLAS_NUM_THREADS",))
    assert seen == "1" and "OPENBLAS_NUM_THREADS" not in os.environ  # the driver's own setting is back
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    with bench._one_blas_thread():
        assert os.environ["OPENBLAS_NUM_THREADS"] == "2"
