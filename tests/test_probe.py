"""grare_sim.probe: grasps executed in physics from a restored state, the sample, the tables."""

import json

import numpy as np
import pytest

from grare_sim.errors import ConfigError
from grare_sim.probe import (LABEL_CLASSES, GraspProbe, frame_sample, label_class, label_score, read_results,
                             run_probe, summarise, weighted_auc)

R_DOWN = np.stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], axis=1)  # approach -z, close +y


@pytest.fixture(scope="module")
def smoke_probe():
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import recipe

    scene = build_scene(recipe("smoke", 1, 0))
    probe = GraspProbe(scene)
    yield scene, probe
    probe.close()


def _top_grasp(scene, probe, i):
    """A top-down grasp across object i's narrower horizontal side, 2 cm below its top."""
    mesh = scene.geometry(probe.data, objects=[i]).object_meshes[i]
    lo, hi = mesh.bounds
    c = (lo + hi) / 2
    R = R_DOWN if hi[1] - lo[1] <= hi[0] - lo[0] else R_DOWN[:, [0, 2, 1]] * [1, 1, -1]
    across = min(hi[1] - lo[1], hi[0] - lo[0])
    return R, np.array([c[0], c[1], hi[2] - 0.02]), min(0.085, across + 0.01)


def test_the_same_grasp_probed_twice_gives_the_same_outcome_bit_for_bit(smoke_probe):
    scene, probe = smoke_probe
    start = probe.state()
    a = _top_grasp(scene, probe, 1)  # the Duplo brick: held
    b = _top_grasp(scene, probe, 0)  # a blob: slips on the lift
    first = probe.run(*a)
    end_first = probe.state()
    assert first["outcome"] == "success" and first["object"] == 1
    assert probe.run(*b)["outcome"] == "slip_lift"  # another grasp in between changes nothing
    second = probe.run(*a)
    assert second == first
    assert np.array_equal(probe.state(), end_first)
    # however long the executor has run before (its clock's rounding)
    probe.loop.executor.sim_time = 1234.5678
    assert probe.run(*a) == first and np.array_equal(probe.state(), end_first)
    probe.restore()
    assert np.array_equal(probe.state(), start)
    assert first["sim_s"] > 2.0  # the lift and the 2 s hold ran in physics


def test_a_grasp_of_thin_air_is_empty_and_one_through_the_floor_collides(smoke_probe):
    scene, probe = smoke_probe
    R, tcp, _ = _top_grasp(scene, probe, 0)
    mesh = scene.geometry(probe.data, objects=[0]).object_meshes[0]
    air = probe.run(R, tcp + [0.0, 0.0, 0.25 + mesh.bounds[1][2] - tcp[2]], 0.05)  # 25 cm above it
    assert air["outcome"] in ("empty_grasp", "unreachable") and not air["success"]
    from grare_sim.sim import cell as cellmod

    floor = cellmod.GRASP_BIN[4]
    deep = probe.run(R, np.array([tcp[0] + 0.1, tcp[1], floor - 0.03]), 0.05)  # 3 cm under the floor
    assert deep["outcome"] in ("collision_approach", "collision_pregrasp", "unreachable")
    assert not deep["success"]


def test_frame_sample_takes_the_census_and_every_stratum():
    strata = ["a"] * 50 + ["b"] * 5 + ["c"] * 1 + ["d"] * 10
    census = {0, 1, 2, 55}
    w1 = frame_sample(strata, census, 12, np.random.default_rng(3))
    w2 = frame_sample(strata, census, 12, np.random.default_rng(3))
    assert w1 == w2
    assert all(w1[r] == 1.0 for r in census)
    drawn = {r: w for r, w in w1.items() if r not in census}
    assert len(drawn) == 12
    # every stratum of the rest is represented; weights add up to its size
    for key in "abd":
        rows = [r for r in drawn if strata[r] == key]
        assert rows
        rest = sum(1 for r, k in enumerate(strata) if k == key and r not in census)
        assert sum(drawn[r] for r in rows) == pytest.approx(rest)
    assert "c" not in {strata[r] for r in drawn}  # its one row is in the census
    assert len(frame_sample(strata, set(), 1000, np.random.default_rng(0))) == len(strata)


def test_label_classes_and_their_roc_scores():
    assert label_class(0.2, False, False) == "0.2"
    assert label_class(np.inf, False, False) == "no finite mu"
    assert label_class(0.2, True, False) == "collision"
    assert label_class(np.inf, False, True) == "empty"
    scores = [label_score(c) for c in LABEL_CLASSES]
    assert scores[:7] == sorted(scores[:7], reverse=True) and scores[7] == scores[8] < scores[6]


def test_weighted_auc():
    assert weighted_auc([3, 2, 1, 0], [1, 1, 0, 0], [1, 1, 1, 1]) == 1.0
    assert weighted_auc([0, 1, 2, 3], [1, 1, 0, 0], [1, 1, 1, 1]) == 0.0
    assert weighted_auc([1, 1], [1, 0], [1, 1]) == 0.5
    # a weight counts as that many copies
    s, y, w = [3, 2, 2, 1], [1, 0, 1, 0], [2, 1, 3, 1]
    rep = np.repeat(np.arange(4), w)
    assert weighted_auc(s, y, w) == pytest.approx(weighted_auc(np.take(s, rep), np.take(y, rep), np.ones(len(rep))))
    assert np.isnan(weighted_auc([1, 2], [1, 1], [1, 1]))


def _grasp(frame, cand, success, weight=1.0, gn="0.2", pad="0.2", outcome=None):
    return {"kind": "grasp", "suite": "s", "frame": frame, "candidate": cand, "success": success, "weight": weight,
            "outcome": outcome or ("success" if success else "slip_lift"), "cpu_s": 0.1,
            "labels": {"graspnet": {"class": gn, "object": 0}, "pad": {"class": pad, "object": 0}}}


def test_summarise_physics_ap_calibration_and_incomplete_frames():
    ranked = {"detector": [0, 1], "grare": [1, 2], "random": [2], "oracle[graspnet]": [1], "oracle[pad]": []}
    frame = {"kind": "frame", "suite": "s", "frame": 0, "ranked": ranked, "weights": {"0": 1, "1": 1, "2": 1, "3": 4}}
    recs = [{"kind": "config", "top_k": 2}, frame,
            _grasp(0, 0, False, gn="collision"), _grasp(0, 1, True), _grasp(0, 2, True, pad="no finite mu"),
            _grasp(0, 3, False, weight=4.0, gn="no finite mu", pad="collision"),
            # a frame whose sampled grasps are not all probed is left out
            dict(frame, frame=1), _grasp(1, 0, True)]
    s = summarise(recs)["suites"]["s"]
    assert s["frames"] == 1 and s["grasps"] == 4
    # detector: ranks [fail, hold] -> precision 0/1, 1/2; grare: 1/1, 2/2; random: 1/1, then 1/2 (padded)
    assert s["physics_ap"]["detector"] == pytest.approx(25.0)
    assert s["physics_ap"]["grare"] == pytest.approx(100.0)
    assert s["physics_ap"]["random"] == pytest.approx(75.0)
    assert s["physics_ap"]["oracle[pad]"] == 0.0
    cal = s["calibration"]["graspnet"]
    assert cal["0.2"] == {"n": 2, "held": 2, "rate": 100.0}
    assert cal["no finite mu"]["n"] == 1 and cal["no finite mu"]["rate"] == 0.0
    assert s["held_rate_all"] == pytest.approx(2 / 7 * 100)
    assert s["auc"]["graspnet"] == pytest.approx(1.0) and s["auc"]["pad"] == pytest.approx(0.85)
    d = s["auc_pad_minus_graspnet"]  # one frame: every resample is that frame
    assert d["diff"] == pytest.approx(-0.15) and d["low"] == pytest.approx(-0.15) == d["high"]


def test_result_file_drops_a_torn_last_line_and_a_resume_with_other_settings_is_refused(tmp_path):
    path = tmp_path / "probe.jsonl"
    path.write_text(json.dumps({"kind": "config", "top_k": 7}) + "\n" + '{"kind": "gra')
    assert read_results(str(path)) == [{"kind": "config", "top_k": 7}]
    with pytest.raises(ConfigError, match="other settings .*top_k"):
        run_probe(["smoke"], 1, out=str(path), top_k=10)
    from grare_sim.probe.run import _drop_torn_tail

    _drop_torn_tail(str(path))  # before a resume appends: records start on a line of their own
    assert path.read_text() == json.dumps({"kind": "config", "top_k": 7}) + "\n"
    path.write_text('{"kind"\n' + json.dumps({"kind": "config"}) + "\n")
    with pytest.raises(ConfigError, match="line 1 is not JSON"):
        read_results(str(path))


def test_probe_options_are_checked_in_one_line(tmp_path):
    import argparse

    from grare_sim import probe

    p = argparse.ArgumentParser()
    probe.add_parser(p.add_subparsers())
    for argv, msg in ((["--top-k", "51"], "--top-k must be in 1-50"), (["--frames", "0"], "--frames must be"),
                      (["--per-frame", "-1"], "--per-frame must be"), (["--suite", "nope"], "nope"),
                      (["--report", "--out", str(tmp_path / "none.jsonl")], "no result file")):
        args = p.parse_args(["probe", *argv])
        with pytest.raises(ConfigError, match=msg):
            args.func(args)


def test_probe_json_writes_nan_figures_as_null(tmp_path):
    """One held grasp: no failure, so the AUC is nan; --json still writes strict JSON (null)."""
    import argparse

    from grare_sim import probe

    label = {"class": "0.2", "object": 0}
    records = [{"kind": "config", "top_k": 1},
               {"kind": "frame", "suite": "smoke", "frame": 0, "scene": 1, "view": 0, "difficulty": "easy",
                "candidates": 1, "ranked": {"detector": [0]}, "weights": {"0": 1.0}},
               {"kind": "grasp", "suite": "smoke", "frame": 0, "candidate": 0, "weight": 1.0, "outcome": "success",
                "success": True, "labels": {"graspnet": label, "pad": label}, "cpu_s": 0.1}]
    out = tmp_path / "probe.jsonl"
    out.write_text("".join(json.dumps(r) + "\n" for r in records))
    p = argparse.ArgumentParser()
    probe.add_parser(p.add_subparsers())
    args = p.parse_args(["probe", "--suite", "smoke", "--frames", "1", "--report", "--out", str(out),
                         "--json", str(tmp_path / "t.json")])
    assert args.func(args) == 0
    summ = json.loads((tmp_path / "t.json").read_text())
    assert summ["suites"]["smoke"]["auc"]["graspnet"] is None
    assert summ["suites"]["smoke"]["physics_ap"]["detector"] == 100.0
