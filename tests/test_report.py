"""Report arithmetic on hand-made episodes (no physics)."""

import numpy as np

from grare_sim.bench.report import format_tables, paired_stats, summarize_run, units_to_decide


def _ep(order, scene, outcomes, cleared=True):
    atts = [{"cycle": i + 1, "outcome": o, "executed_slot": 0, "rank_detector": 0, "rank_order": 0,
             "timings": {"detect": 0.1, "order": 0.0}} for i, o in enumerate(outcomes)]
    return {"key": f"{order}/s{scene}/e0", "order": order, "scene": scene, "episode": 0, "scene_seed": scene,
            "difficulty": "easy", "attempts": atts, "objects_total": 2, "objects_placed": 2 if cleared else 1,
            "objects_left": 0 if cleared else 1, "pushed_out": []}


def test_units_to_decide_follows_the_normal_approximation():
    d = [1.0, 3.0] * 10  # mean 2, sd ~1.03
    assert units_to_decide(d) == int(np.ceil((1.96 * np.std(d, ddof=1) / 2.0) ** 2))
    assert units_to_decide([0.0, 0.0]) is None and units_to_decide([5.0]) is None


def test_paired_stats_pair_by_scene_episode_and_count_exclusions():
    eps = [_ep("detector", 1, ["empty_grasp", "success", "success"]), _ep("grare", 1, ["success", "success"]),
           _ep("detector", 2, ["success", "success"]), _ep("grare", 2, ["success", "success"]),
           _ep("detector", 3, ["success"])]  # scene 3 has no grare episode: excluded
    p = paired_stats(["detector", "grare"], eps, errors=[], seed=0)
    assert p["units"] == 2 and p["excluded"] == 1
    gsr = p["grare"]["GSR"]  # scene 1: 100 - 66.7, scene 2: 0
    assert np.isclose(gsr["mean"], (100 - 200 / 3) / 2) and gsr["n"] == 2
    assert p["grare"]["MCF"]["mean"] == -0.5
    s = summarize_run({"detector": "antipodal", "suite": "x", "seed": 0, "orders": ["detector", "grare"],
                       "episodes_per_scene": 1, "planner": "rrtstar"}, eps)
    text = format_tables(s)
    assert "1 excluded" in text and "GSR" in text


def test_tables_name_the_masks_and_the_segmentation_share_of_latency():
    eps = [_ep("detector", 1, ["success"]), _ep("grare", 1, ["empty_grasp", "success"])]
    for a, seg in zip(eps[1]["attempts"], (0.02, 0.04)):
        a["timings"].update(order=seg + 0.01, segment=seg)
    cfg = {"detector": "antipodal", "suite": "x", "seed": 0, "orders": ["detector", "grare"],
           "episodes_per_scene": 1, "planner": "rrtstar"}
    old = format_tables(summarize_run(cfg, eps))
    assert "GraRe masks truth" in old  # a run recorded before --masks existed used the truth
    s = summarize_run(dict(cfg, masks="own"), eps)
    text = format_tables(s)
    assert "GraRe masks own" in text and "includes its object segmentation" in text
    seg = s["orders"]["grare"]["latency"]["segment"]
    assert seg["n"] == 2 and np.isclose(seg["mean"], 0.03) and "segment" not in s["orders"]["detector"]["latency"]
    assert np.isclose(s["orders"]["grare"]["LAT"], 0.1 + 0.04)  # detect + order, the segmentation inside
    line = next(x for x in text.splitlines() if x.strip().startswith("grare") and "segment" in x)
    assert line.index("order") < line.index("segment 0.03") < line.index("ik")


def test_report_refuses_to_pool_runs_of_different_masks(tmp_path):
    import contextlib
    import io

    from grare_sim.bench.config import BenchConfig
    from grare_sim.cli import main
    from grare_sim.rundir import RunDir

    for name, masks in (("a", "own"), ("b", "truth")):
        RunDir(tmp_path / name).check_or_write_config(BenchConfig(suite="smoke", masks=masks).to_dict())
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["report", str(tmp_path / "a"), str(tmp_path / "b")]) == 2
    msg = err.getvalue().strip()
    assert "\n" not in msg and "masks own" in msg and "masks truth" in msg, msg
