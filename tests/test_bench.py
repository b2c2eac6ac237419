"""grare-sim bench: resumable results, worker-count invariance, tables, Rerun files."""

import json

import pytest

import grare_sim  # noqa: F401
from grare_sim import bench
from grare_sim.bench import BenchConfig, load_run, run_bench
from grare_sim.errors import ConfigError
from grare_sim.report import format_tables, summarize_run

CFG = BenchConfig(suite="smoke", orders=("detector", "random"), scenes=(1,), max_cycles=2, max_candidates=100)


def _strip(episodes):
    """Everything but wall-clock fields, for comparing runs."""
    out = []
    for e in sorted(episodes, key=lambda e: e["key"]):
        e = {k: v for k, v in e.items() if k not in ("wall_seconds", "rerun")}
        e["attempts"] = [{k: v for k, v in a.items() if k != "timings"} for a in e["attempts"]]
        out.append(e)
    return out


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
    from grare_sim.report import format_seed_table

    out, _ = one_worker_run
    cfg, eps = load_run(out)
    s = summarize_run(cfg, eps)
    text = format_seed_table([(cfg, s), (dict(cfg, seed=1), s)])
    assert "mean+-sd" in text and "GSR detector" in text
    assert f"{s['orders']['detector']['GSR']:.2f}+-0.00" in text


def test_plots_go_to_a_new_folder(one_worker_run, tmp_path):
    from pathlib import Path

    from grare_sim.report import write_plots

    src, _ = one_worker_run
    cfg, eps = load_run(src)
    files = write_plots(summarize_run(cfg, eps), eps, tmp_path / "pooled" / "plots")
    names = {Path(p).name for p in files}
    assert {"completion_matrix.png", "rank_scatter.png", "difficulty.png"} <= names
    assert all(Path(p).is_file() and Path(p).stat().st_size for p in files)
