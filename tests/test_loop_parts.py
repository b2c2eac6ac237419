"""The loop in parts: the episode's stopping rule and summary, grasp motion, and one grasp shared by the
loop and the probe."""

import inspect

import numpy as np
import pytest

from grare_sim.errors import OrderError
from grare_sim.loop.records import AttemptRecord
from grare_sim.loop.episode import Episode
from grare_sim.loop.config import DEFAULT_LOOP, LoopConfig
from grare_sim.loop.episode import MAX_CYCLES


def _cycle(ep, seen=True, executed=True, outcome="success", obj=-1, before=(), after=(), placed=()):
    c = ep.start_cycle(seen)
    rec = AttemptRecord(cycle=c, outcome=outcome, executed_slot=0 if executed else -1, object=obj)
    ep.end_cycle(rec, set(before), set(after), set(placed))
    return rec


def test_the_episode_stops_after_its_cycle_limit():
    assert Episode().max_cycles == MAX_CYCLES
    ep = Episode(max_cycles=3)
    for _ in range(3):
        assert not ep.done
        _cycle(ep)
    assert (ep.done, ep.end_reason, ep.cycle) == (True, "max cycles", 3)
    with pytest.raises(OrderError, match=r"the episode has ended \(max cycles\)"):
        ep.start_cycle(True)
    assert ep.cycle == 3


def test_the_empty_views_to_stop_come_from_the_loop_config():
    ep = Episode(config=LoopConfig(empty_observations_to_stop=3))
    for _ in range(2):
        _cycle(ep, seen=False, executed=False, outcome="bin_empty")
    assert not ep.done
    _cycle(ep, seen=False, executed=False, outcome="bin_empty")
    assert (ep.done, ep.end_reason) == (True, "bin empty")


def test_two_empty_views_in_a_row_end_the_episode_and_a_sighting_resets_the_count():
    assert DEFAULT_LOOP.empty_observations_to_stop == 2
    ep = Episode()
    _cycle(ep, seen=False, executed=False, outcome="bin_empty")
    _cycle(ep, seen=True)
    _cycle(ep, seen=False, executed=False, outcome="bin_empty")
    assert not ep.done and ep.empty_streak == 1
    _cycle(ep, seen=False, executed=False, outcome="bin_empty")
    assert (ep.done, ep.end_reason) == (True, "bin empty")


def test_objects_seen_but_nothing_executed_ends_the_episode_and_stop_wins():
    ep = Episode()
    _cycle(ep, seen=True, executed=False, outcome="ik")
    assert (ep.done, ep.end_reason) == (True, "no candidate remains")
    ep = Episode()
    ep.start_cycle(True)
    ep.stop("physics instability")
    ep.end_cycle(AttemptRecord(cycle=1, outcome="physics", executed_slot=0), set(), set(), set())
    assert ep.end_reason == "physics instability"


def test_the_summary_counts_delivered_objects_and_objects_pushed_out():
    ep = Episode()
    # cycle 1 delivers object 0 and pushes object 3 out of the tray; cycle 2 pushes 4 into the place bin
    r1 = _cycle(ep, outcome="success", obj=0, before={0, 1, 2, 3, 4}, after={1, 2, 4}, placed={0})
    r2 = _cycle(ep, outcome="slip", obj=1, before={1, 2, 4}, after={1, 2}, placed={4})
    assert (r1.pushed_out, r2.pushed_out) == ([3], [])  # 4 ended in the placement bin: not pushed out
    s = ep.summary(in_place_bin=[4], left=[1, 2])  # object 0 was later knocked out of the place bin
    assert s["objects_placed"] == 2 and s["objects_left"] == 2 and s["pushed_out"] == [3]
    assert s["cycles"] == 2 and [a["outcome"] for a in s["attempts"]] == ["success", "slip"]


def test_one_cycle_limit_for_loop_bench_and_env():
    import gymnasium as gym

    from grare_sim.bench.config import BenchConfig
    from grare_sim.loop.pick_loop import PickLoop

    assert BenchConfig().max_cycles == MAX_CYCLES
    assert inspect.signature(PickLoop).parameters["max_cycles"].default == MAX_CYCLES
    assert gym.spec("GraRePick-v0").max_episode_steps == MAX_CYCLES


def test_grasp_motion_reaches_a_grasp_over_the_tray_and_refuses_one_out_of_reach():
    from grare_sim.loop.grasp_motion import grasp_poses
    from grare_sim.planning.ik import IKSolver
    from grare_sim.robots import UR3_2F85 as S
    from grare_sim.sim.cell import cell_geometry

    ik = IKSolver()
    x0, x1, y0, y1, floor = cell_geometry().grasp_bin
    R = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]).T  # approach straight down
    tcp = np.array([(x0 + x1) / 2, (y0 + y1) / 2, floor + 0.03])
    poses = grasp_poses(ik, R, tcp, S.observe_q, S.gripper.pregrasp_offset)
    assert poses is not None
    q_pre, line, lift = poses
    assert len(line) == DEFAULT_LOOP.approach_steps and len(lift) == DEFAULT_LOOP.lift_steps
    assert np.linalg.norm(ik.fk(q_pre)[:3, 3] - (tcp - S.gripper.pregrasp_offset * R[:, 0])) < 1e-3
    assert np.linalg.norm(ik.fk(line[-1])[:3, 3] - tcp) < 1e-3
    assert ik.fk(lift[-1])[2, 3] == pytest.approx(tcp[2] + DEFAULT_LOOP.lift_height, abs=1e-3)
    # the loop's parameters shape the motion
    cfg = LoopConfig(approach_steps=3, lift_steps=2, lift_height=0.08)
    _, line3, lift2 = grasp_poses(ik, R, tcp, S.observe_q, S.gripper.pregrasp_offset, cfg)
    assert (len(line3), len(lift2)) == (3, 2) and np.allclose(line3[-1], line[-1], atol=1e-3)
    assert ik.fk(lift2[-1])[2, 3] == pytest.approx(tcp[2] + 0.08, abs=1e-3)
    assert grasp_poses(ik, R, tcp + [1.5, 0.0, 0.0], S.observe_q, S.gripper.pregrasp_offset) is None


def test_the_probe_executes_the_loops_grasp_not_its_privates():
    from grare_sim import probe

    src = inspect.getsource(probe.GraspProbe)
    assert "grasp_and_lift(" in src and "loop._" not in src


def test_the_descent_into_the_placement_bin_is_vertical_and_starts_above_its_rim():
    from types import SimpleNamespace

    from grare_sim.loop.placement import descent_line, solve_place
    from grare_sim.planning.ik import IKSolver
    from grare_sim.robots import UR3_2F85 as S
    from grare_sim.sim.cell import cell_geometry

    ik, bins = IKSolver(), cell_geometry()
    x0, x1, y0, y1, floor = bins.place_bin
    q_high = solve_place(ik, bins.place_bin, S.observe_q, S.home_q)
    T = ik.fk(q_high)
    T[2, 3] = floor + 0.08  # a release pose low in the bin
    q_release = ik.solve(T, q_high).q
    # a 4 cm cube held 3 cm below the TCP (the hand's data: the TCP at the release pose)
    hand = SimpleNamespace(site_xmat=T[:3, :3].reshape(1, 9), site_xpos=T[:3, 3].reshape(1, 3))
    cube = T[:3, 3] + np.array([[sx, sy, sz] for sx in (-0.02, 0.02) for sy in (-0.02, 0.02)
                                for sz in (-0.07, -0.03)])
    line = descent_line(ik, hand, 0, cube, q_release, bins.place_bin_wall_top)
    assert len(line) == DEFAULT_LOOP.descent_steps + 1 and np.array_equal(line[-1], q_release)
    tops = np.array([ik.fk(q)[:3, 3] for q in line])
    assert np.abs(tops[:, :2] - T[:2, 3]).max() < 1e-3  # straight down
    assert np.all(np.diff(tops[:, 2]) < 0)
    lowest_at_top = tops[0, 2] - T[2, 3] + cube[:, 2].min()
    assert lowest_at_top == pytest.approx(bins.place_bin_wall_top + DEFAULT_LOOP.pre_place_clearance, abs=1e-3)
    higher = descent_line(ik, hand, 0, cube, q_release, bins.place_bin_wall_top,
                          LoopConfig(descent_steps=2, pre_place_clearance=0.05))
    assert len(higher) == 3 and ik.fk(higher[0])[2, 3] == pytest.approx(tops[0, 2] + 0.02, abs=1e-3)
    # released high enough already: no descent
    assert len(descent_line(ik, hand, 0, cube + [0, 0, 0.2], q_release, bins.place_bin_wall_top)) == 1
