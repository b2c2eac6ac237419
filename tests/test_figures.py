"""The paper's figures from stored results: a real smoke eval payload (through its JSON) and a smoke bench run
directory; each figure has a title, labelled axes and a legend, and the writers produce non-empty PNGs."""

import copy
import json

import grare_sim  # noqa: F401  (first: headless GL backend before mujoco loads)
import numpy as np
import pytest
from grare_sim.bench.config import BenchConfig
from grare_sim.bench.run import run_bench
from grare_sim.rundir import load_run
from grare_sim.viz import figures as F


def _check_labelled(fig, legends=True):
    assert fig is not None
    title = fig._suptitle.get_text() if fig._suptitle else ""
    for ax in fig.axes:
        assert ax.get_xlabel() or ax.get_shared_x_axes().get_siblings(ax) != [ax], "x axis without a label"
        assert ax.get_ylabel(), "y axis without a label"
        title = title or ax.get_title()
        if legends:
            assert ax.get_legend() is not None and ax.get_legend().get_texts(), "axes without a legend"
    assert title


@pytest.fixture(scope="module")
def eval_payload(tmp_path_factory):
    """A smoke eval with the lambda sweep, written to JSON and read back (the figures see stored results only)."""
    from grare_sim.detectors.base import make_detector
    from grare_sim.evaluate import evaluate_suite, write_json
    from grare_sim.orders import make_order

    det = make_detector("antipodal", max_candidates=120)
    orders = {n: make_order(n, seed=0, detector="antipodal") for n in ("detector", "grare", "oracle", "random")}
    for lam in (0.0, 0.5):
        orders[f"grare@{lam:g}"] = copy.copy(orders["grare"])
        orders[f"grare@{lam:g}"].lam = lam
    res = evaluate_suite("smoke", det, orders, frames=2, seed=0, progress=False)
    path = tmp_path_factory.mktemp("eval") / "eval.json"
    write_json(str(path), {"seed": 0, "suites": [res]})
    return json.loads(path.read_text())


def test_eval_json_stores_the_curves_and_per_frame_ap(eval_payload):
    s = eval_payload["suites"][0]
    assert len(s["frame_scenes"]) == s["frames"] == 2
    for row in s["orders"].values():
        assert len(row["DS@K"]) == 50 and len(row["TopK"]) == 50 and len(row["AP_frames"]) == 2
        assert row["DS@K"][0] == pytest.approx(row["DS@1"]) and row["DS@K"][49] == pytest.approx(row["DS@50"])
        assert row["TopK"][0] == pytest.approx(row["Top1"]) and row["TopK"][49] == pytest.approx(row["Top50"])
        assert np.mean(row["AP_frames"]) == pytest.approx(row["AP"])  # frames weigh equally in AP
        assert all(b >= a - 1e-9 for a, b in zip(row["TopK"], row["TopK"][1:]))  # top-K success never drops


def test_each_offline_figure_is_labelled(eval_payload):
    for make in (F.fig_ranking, F.fig_ap_mu, F.fig_gain_offline, F.fig_lambda):
        fig = make(eval_payload)
        _check_labelled(fig)
        F._plt().close(fig)


def test_ranking_figure_draws_the_stored_curves(eval_payload):
    fig = F.fig_ranking(eval_payload)
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    assert set(lines) == {"detector", "grare", "oracle", "random"}
    np.testing.assert_allclose(lines["oracle"].get_ydata(), eval_payload["suites"][0]["orders"]["oracle"]["DS@K"])
    F._plt().close(fig)


def test_gain_figure_matches_the_paired_bootstrap(eval_payload):
    from grare_sim.metrics.stats import paired_bootstrap

    suites = eval_payload["suites"]
    base, oracle = F.scene_ap(suites, "detector"), F.scene_ap(suites, "oracle")
    d = np.array([oracle[k] - base[k] for k in sorted(base)])
    res = paired_bootstrap(d, seed=0)
    fig = F.fig_gain_offline(eval_payload)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any(f"oracle: mean {res['mean']:+.1f}" in t for t in labels), labels
    F._plt().close(fig)


def test_eval_figures_written(eval_payload, tmp_path):
    files = F.eval_figures(eval_payload, tmp_path / "plots")
    assert {f.name for f in files} == {"ranking_curves.png", "ap_mu.png", "gain_ap.png", "lambda_sweep.png"}
    assert all(f.stat().st_size > 10_000 for f in files)


def test_old_eval_json_without_curves_skips_those_figures(eval_payload, tmp_path):
    old = copy.deepcopy(eval_payload)
    for s in old["suites"]:
        del s["frame_scenes"]
        for row in s["orders"].values():
            del row["DS@K"], row["TopK"], row["AP_frames"]
    names = {f.name for f in F.eval_figures(old, tmp_path)}
    assert names == {"ap_mu.png", "lambda_sweep.png"}


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    cfg = BenchConfig(suite="smoke", orders=("detector", "grare"), max_cycles=1, max_candidates=120)
    run_bench(cfg, out, workers=1, progress=False)
    return out


def test_attempts_store_the_score_distribution(bench_run):
    _, episodes = load_run(bench_run)
    for e in episodes:
        for a in e["attempts"]:
            q = a["scores"]["quantiles"]
            assert len(q) == 7 and q == sorted(q)
            if a["executed_slot"] >= 0:
                assert q[0] <= a["scores"]["executed"] <= q[-1]


def test_each_loop_figure_is_labelled(bench_run):
    cfg, episodes = load_run(bench_run)
    fig = F.fig_gain_loop(cfg, episodes)
    _check_labelled(fig)
    assert fig.axes[0].get_yticklabels()[0].get_text().startswith("grare\nvs detector\n(n = 2)")
    F._plt().close(fig)
    scene = F.pick_scene(cfg, episodes)
    assert scene in (1, 2)
    fig = F.fig_scene(cfg, episodes, scene)
    _check_labelled(fig)
    assert len(fig.axes) == 4 and all("not recorded" not in ax.get_title() for ax in fig.axes)
    F._plt().close(fig)


def test_report_writes_the_loop_figures(bench_run, capsys):
    from grare_sim.cli import main

    assert main(["report", str(bench_run)]) == 0
    printed = capsys.readouterr().out
    for name in ("gain_gsr.png", "_ranks_scores.png", "completion_matrix.png"):
        assert name in printed
    files = list(bench_run.glob("scene*_ranks_scores.png")) + [bench_run / "gain_gsr.png"]
    assert len(files) == 2 and all(f.stat().st_size > 10_000 for f in files)


def test_figures_module_cli(bench_run, tmp_path, capsys):
    assert F.main([str(bench_run), "--out", str(tmp_path), "--scene", "2"]) == 0
    assert (tmp_path / "scene2_ranks_scores.png").is_file()
    assert F.main([str(tmp_path / "nothing.json")]) == 2
    assert "no such eval JSON or run directory" in capsys.readouterr().err


def test_a_pooled_report_writes_its_plots_beside_the_runs_not_into_the_current_directory(
        bench_run, tmp_path, monkeypatch, capsys):
    import shutil

    from grare_sim.cli import main

    import json

    from grare_sim.rundir import config_hash

    runs = [tmp_path / "runs" / n for n in ("s1", "s2")]
    for seed, r in enumerate(runs):
        shutil.copytree(bench_run, r, ignore=shutil.ignore_patterns("*.png", ".lock"))
        cfg = dict(json.loads((r / "config.json").read_text()), seed=seed)  # a second seed: report refuses one twice
        (r / "config.json").write_text(json.dumps(cfg))
        for name in ("attempts.jsonl", "episodes.jsonl"):
            lines = [dict(json.loads(x), run=config_hash(cfg)) for x in (r / name).read_text().splitlines()]
            (r / name).write_text("".join(json.dumps(x) + "\n" for x in lines))
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    assert main(["report", *map(str, runs)]) == 0
    assert not list(cwd.iterdir())
    pooled = tmp_path / "runs" / "pooled-s1-to-s2"
    assert (pooled / "completion_matrix.png").is_file() and str(pooled) in capsys.readouterr().out
