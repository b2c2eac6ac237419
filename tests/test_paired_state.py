"""grare-sim bench --protocol paired-state: restore, shared executions, equality with the episodes
protocol's first cycle, the scene-episode bootstrap, records and the refusal to pool protocols."""

import json
from dataclasses import replace

import numpy as np
import pytest

import grare_sim  # noqa: F401  (sets MUJOCO_GL before mujoco loads)
from grare_sim.errors import ConfigError
from grare_sim.loop.records import AttemptRecord
from grare_sim.metrics.paired import cluster_bootstrap, summarize_paired
from grare_sim.bench import run as bench
from grare_sim.loop.episode import PAIRED
from grare_sim.bench.paired import BranchingLoop, _apply, _changes, restore, run_paired_episode, save
from grare_sim.bench.config import BenchConfig
from grare_sim.bench.run import EpisodeTask, run_bench
from grare_sim.rundir import load_records
from grare_sim.bench.worker import _WORKER_CACHE, _components, _detector_key, _order_key, run_episode, scene_seed
from grare_sim.bench.report import format_tables, summarize_run

CFG = BenchConfig(suite="smoke", orders=("detector", "random", "grare"), scenes=(1,), max_cycles=2,
                  max_candidates=100, protocol=PAIRED)
PAIRED_ONLY = ("protocol", "followed", "execution", "executions")  # what a decision adds to an AttemptRecord


def _strip(att: dict) -> dict:
    """An attempt without wall-clock timings and the paired-state protocol's own fields."""
    return {k: v for k, v in att.items() if k not in ("timings", "episode_key", "run") + PAIRED_ONLY}


def _physics(data) -> dict:
    """Every array of an MjData, its clock, warnings and contacts, as bytes: equal means bit for bit."""
    out = {a: getattr(data, a).tobytes() for a in dir(data)
           if not a.startswith("_") and isinstance(getattr(data, a, None), np.ndarray)}
    out["time"] = np.float64(data.time).tobytes()
    out["warnings"] = [(w.number, w.lastinfo) for w in data.warning]
    n = data.ncon
    out["contacts"] = [getattr(data.contact, f)[:n].tobytes() for f in ("dist", "pos", "frame", "geom1", "geom2")]
    return out


@pytest.fixture(scope="module")
def cell():
    """A loop on smoke scene 1 at its first observation, and the detector order's scores."""
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import recipe

    _components(CFG)
    sseed = scene_seed(CFG.seed, 1, 0)
    loop = BranchingLoop(build_scene(recipe("smoke", 1, sseed)), _WORKER_CACHE[_detector_key(CFG)], seed=sseed,
                         max_cycles=2)
    obs = loop.observe()
    scores = _WORKER_CACHE[_order_key(CFG, "detector")].score(obs.frame, obs.candidates)
    yield loop, obs, save(loop), np.asarray(scores, float)
    loop.close()


def test_restore_is_bit_for_bit_between_executions(cell):
    loop, obs, start, scores = cell
    ref = _physics(start.data)
    loop.new_state()
    a, end_a = loop.decide("detector", start, obs, scores, 0.0)
    assert a.executed_slot >= 0 and len(loop.executions) == 1
    assert _physics(loop.data) != ref  # the grasp moved the cell
    restore(loop, start)
    assert _physics(loop.data) == ref
    assert (loop.executor.sim_time, loop.executor.steps, loop.episode.cycle) == (start.sim_time, start.steps, 0)
    loop.new_state()  # forget the first execution: the same grasp runs in physics again from the restored state
    b, end_b = loop.decide("detector", start, obs, scores, 0.0)
    assert _strip(a.to_dict()) == _strip(b.to_dict())
    assert _physics(end_a.data) == _physics(end_b.data)
    assert (end_a.sim_time, end_a.steps) == (end_b.sim_time, end_b.steps)


def test_orders_that_pick_the_same_grasp_share_one_execution(cell):
    loop, obs, start, scores = cell
    loop.new_state()
    a, _ = loop.decide("a", start, obs, scores, 0.0)
    # another order: the same first choice, every other candidate ranked otherwise
    other = np.random.default_rng(5).permutation(len(scores)).astype(float)
    other[a.executed_slot] = other.max() + 1.0
    b, end_b = loop.decide("b", start, obs, other, 0.0)
    assert b.executed_slot == a.executed_slot
    assert len(loop.executions) == 1 and loop.executions[a.executed_slot].leader == "a"
    assert b.timings["execute_wall"] == a.timings["execute_wall"]  # the execution it shares
    loop.new_state()  # what b's pick gives when it runs in physics itself
    alone, end_alone = loop.decide("b", start, obs, other, 0.0)
    assert _strip(b.to_dict()) == _strip(alone.to_dict())
    assert _physics(end_b.data) == _physics(end_alone.data)
    assert end_b.sim_time == end_alone.sim_time
    # a pick of its own runs in physics: two executions
    third = other.copy()
    third[a.executed_slot] = third.min() - 1.0
    c, _ = loop.decide("c", start, obs, third, 0.0)
    assert c.executed_slot not in (a.executed_slot, -1) and len(loop.executions) == 2


def test_a_pick_planned_otherwise_than_the_execution_it_would_share_is_refused(cell):
    loop, obs, start, scores = cell
    loop.new_state()
    a, _ = loop.decide("a", start, obs, scores, 0.0)
    path, line, lift = loop.executions[a.executed_slot].motion
    loop.executions[a.executed_slot].motion = ([p + 1e-9 for p in path], line, lift)
    with pytest.raises(RuntimeError, match="planned two ways from the same state"):
        loop.decide("b", start, obs, scores, 0.0)


def test_a_shared_execution_adds_its_counters_to_each_order_own():
    before, after = AttemptRecord(cycle=1, outcome="no_candidate", plans=2), AttemptRecord(cycle=1, outcome="x")
    after.plans, after.object, after.gap, after.lost_at = 3, 4, 0.02, "release"
    mine = AttemptRecord(cycle=1, outcome="no_candidate", plans=5)
    _apply(mine, _changes(before, after))
    assert (mine.plans, mine.object, mine.gap, mine.lost_at, mine.outcome) == (6, 4, 0.02, "release", "x")


def test_first_cycle_equals_the_episodes_protocol():
    """From the same state the paired-state outcome of an order is its episode's first cycle."""
    cfg = replace(CFG, orders=("detector", "random", "grare", "oracle"), max_cycles=1)
    paired = run_paired_episode(cfg, EpisodeTask(PAIRED, 1, 0))
    by = {e["order"]: e for e in paired["episodes"]}
    first = by["detector"]["attempts"][0]
    assert first["executions"] >= 2  # some executions ran from a restored state
    for o in cfg.orders:
        ep = run_episode(replace(cfg, protocol="episodes"), EpisodeTask(o, 1, 0))
        assert _strip(by[o]["attempts"][0]) == _strip(ep["attempts"][0]), o
        if o == first["followed"]:  # one cycle: the followed branch is that order's episode
            for k in ("objects_placed", "objects_left", "pushed_out", "end_reason", "cycles", "sim_seconds"):
                assert by[o][k] == ep[k], k


def _att(cycle, slot, ok, followed, rank=0):
    return {"cycle": cycle, "outcome": ("success" if ok else "slip") if slot >= 0 else "ik",
            "executed_slot": slot, "rank_detector": rank, "rank_order": 0, "timings": {"detect": 0.5, "order": 0.1},
            "plans": 1, "failed_plans": 0, "retries": 0, "followed": followed, "protocol": PAIRED}


def _ep(order, scene, atts):
    return {"key": f"{order}/s{scene}/e0", "order": order, "scene": scene, "episode": 0, "scene_seed": scene,
            "difficulty": "easy", "objects_total": 3, "objects_placed": 1, "objects_left": 2, "pushed_out": [],
            "executions": 2, "wall_seconds": 10.0, "attempts": atts, "protocol": PAIRED}


def test_bootstrap_resamples_scene_episodes_on_hand_made_records():
    # scene 1: grare wins all three decisions; scene 2: it loses one, ties one, and only the detector
    # order executes in the third. Resampling the two scene-episodes (not the decisions) gives the interval
    eps = [_ep("detector", 1, [_att(c, 0, False, "detector") for c in (1, 2, 3)]),
           _ep("grare", 1, [_att(c, 1, True, "detector") for c in (1, 2, 3)]),
           _ep("detector", 2, [_att(c, 0, True, "grare") for c in (1, 2, 3)]),
           _ep("grare", 2, [_att(1, 1, False, "grare"), _att(2, 0, True, "grare"), _att(3, -1, False, "grare")])]
    cfg = {"orders": ["detector", "grare"], "seed": 3, "detector": "antipodal", "suite": "smoke",
           "episodes_per_scene": 1, "planner": "rrtstar", "protocol": PAIRED}
    s = summarize_paired(cfg, eps)
    r = s["paired"]["grare"]["success"]
    assert (r["n"], r["units"]) == (5, 2)  # scene 2's third decision: only the detector order executed
    assert r["mean"] == pytest.approx(100.0 * (3 - 1) / 5)
    # resamples: scene 1 twice (+100), scene 2 twice (-50) or one of each (+40)
    assert (r["low"], r["high"]) == (-50.0, 100.0) and not r["significant"]
    c = s["paired"]["grare"]
    assert (c["agree"], c["either"], c["only_baseline_executed"], c["only_order_executed"]) == (1, 6, 1, 0)
    fb = s["followed"]  # scene 1 followed the detector order (all failures), scene 2 grare's
    assert (fb["attempts"], fb["successes"], fb["MCF"]) == (5, 1, 3) and fb["followed"] == {"detector": 3,
                                                                                             "grare": 3}
    assert s["cost"] == {"observations": 6, "decisions": 12, "executions": 4, "wall_seconds": 20.0}
    text = format_tables(s)
    assert "no difference decided" in text and "CR is not measured" in text and "CR %" not in text


def test_cluster_bootstrap_edge_cases():
    same = cluster_bootstrap([[0.0, 0.0], [0.0]])
    assert (same["low"], same["high"], same["significant"]) == (0.0, 0.0, False)
    up = cluster_bootstrap([[100.0, 0.0], [100.0], [], [100.0, 100.0]], seed=1)
    assert up["units"] == 3 and up["n"] == 5 and up["significant"] and up["low"] > 0
    assert cluster_bootstrap([[]])["n"] == 0
    with pytest.raises(ConfigError):
        cluster_bootstrap([[1.0]], level=1.0)


def test_protocol_option_is_checked_and_named_in_the_config():
    assert BenchConfig().to_dict()["protocol"] == "episodes" and not BenchConfig().to_dict()["protocol_code"]
    assert CFG.to_dict()["protocol"] == PAIRED
    with pytest.raises(ConfigError, match="unknown protocol 'pairs'; valid choices: episodes, paired-state"):
        replace(CFG, protocol="pairs").validate()
    with pytest.raises(ConfigError, match="at least two --orders"):
        replace(CFG, orders=("detector",)).validate()
    with pytest.raises(ConfigError, match="--rerun"):
        replace(CFG, rerun=True).validate()


@pytest.fixture(scope="module")
def paired_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paired1")
    return out, run_bench(CFG, out, workers=1, progress=False)


def test_paired_records_say_which_protocol_wrote_them(paired_run):
    out, eps = paired_run
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["protocol"] == PAIRED and cfg["protocol_code"]
    assert sorted(e["key"] for e in eps) == ["detector/s1/e0", "grare/s1/e0", "random/s1/e0"]
    lines = [json.loads(x) for f in ("episodes.jsonl", "attempts.jsonl") for x in (out / f).read_text().splitlines()]
    assert lines and all(x["protocol"] == PAIRED for x in lines)
    by = {e["order"]: e for e in eps}
    for i, a in enumerate(by["detector"]["attempts"]):  # one execution per distinct pick
        picks = {by[o]["attempts"][i]["executed_slot"] for o in CFG.orders} - {-1}
        assert a["executions"] == len(picks)
        assert a["followed"] in CFG.orders
    text = format_tables(summarize_run(cfg, eps))
    for needle in ("decision GSR %", "success difference", "same grasp as the detector order", "Followed branch",
                   "Failure kinds", "Latency per executed attempt", "Rank of executed grasps"):
        assert needle in text


def test_resume_writes_only_the_missing_records_of_a_scene_episode(paired_run, tmp_path, monkeypatch):
    src, eps = paired_run
    (tmp_path / "config.json").write_text((src / "config.json").read_text())
    keep = "detector/s1/e0"  # a run killed after one order's record of the scene-episode
    (tmp_path / "episodes.jsonl").write_text(next(x for x in (src / "episodes.jsonl").read_text().splitlines()
                                                  if json.loads(x)["key"] == keep) + "\n")
    (tmp_path / "attempts.jsonl").write_text("".join(x + "\n" for x in (src / "attempts.jsonl").read_text().splitlines()
                                                     if json.loads(x)["episode_key"] == keep))
    calls = []
    real = bench.run_paired_episode
    monkeypatch.setattr(bench, "run_paired_episode", lambda *a: calls.append(a[1].key) or real(*a))
    resumed = run_bench(CFG, tmp_path, workers=1, progress=False)
    assert calls == [f"{PAIRED}/s1/e0"]
    recs = load_records(tmp_path)
    assert not recs.problems and bench.comparable(resumed) == bench.comparable(eps)


def test_ray_runs_the_paired_protocol_with_the_records_of_one_worker(paired_run, tmp_path):
    pytest.importorskip("ray")
    _, eps = paired_run
    ray_eps = run_bench(CFG, tmp_path, workers=2, progress=False, backend="ray")
    assert bench.comparable(ray_eps) == bench.comparable(eps)


def test_report_refuses_to_pool_the_two_protocols(paired_run, tmp_path, capsys):
    from grare_sim.cli import main

    src, _ = paired_run
    cfg = json.loads((src / "config.json").read_text())
    other = tmp_path / "episodes-run"
    other.mkdir()
    (other / "config.json").write_text(json.dumps({k: v for k, v in cfg.items()
                                                   if k not in ("protocol", "protocol_code")}))
    assert main(["report", str(src), str(other)]) == 2
    err = capsys.readouterr().err
    assert "report pools runs of one protocol" in err and f"({PAIRED})" in err and "(episodes)" in err
    assert main(["report", str(src)]) == 0  # one protocol's run reports
    assert "success difference" in capsys.readouterr().out


def test_a_scene_episode_that_raises_is_recorded_under_every_order_and_counted(tmp_path, monkeypatch):
    def boom(cfg, task, out_dir=None):
        raise RuntimeError("the pile blew up")

    monkeypatch.setattr(bench, "run_paired_episode", boom)
    assert run_bench(CFG, tmp_path, workers=1, progress=False) == []
    recs = load_records(tmp_path)
    assert sorted(e["key"] for e in recs.errors) == ["detector/s1/e0", "grare/s1/e0", "random/s1/e0"]
    assert all(e["protocol"] == PAIRED and "the pile blew up" in e["error"] for e in recs.errors)
    text = format_tables(summarize_run(recs.config, recs.episodes, errors=recs.errors))
    assert "Errored scene-episodes (counted, not in the figures above): 1" in text
    assert "RuntimeError: the pile blew up" in text
    monkeypatch.setattr(bench, "run_paired_episode", lambda *a: pytest.fail("an errored scene-episode ran again"))
    run_bench(CFG, tmp_path, workers=1, progress=False)
