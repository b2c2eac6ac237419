"""Closed-loop metrics on hand-made attempt records."""

import pytest

from grare_sim.metrics.closed_loop import max_consecutive_failures, summarize


def att(outcome, slot=0, rd=0, ro=0, detect=0.1, order=0.05, plans=1, failed=0, retries=0):
    return {"outcome": outcome, "executed_slot": slot, "rank_detector": rd, "rank_order": ro, "plans": plans,
            "failed_plans": failed, "retries": retries,
            "timings": {"detect": detect, "order": order, "ik": 0.01, "plan": 0.1, "execute_wall": 1.0}}


def ep(attempts, total, placed, diff="easy", pushed=()):
    return {"attempts": attempts, "objects_total": total, "objects_placed": placed,
            "objects_left": total - placed - len(pushed), "pushed_out": list(pushed), "difficulty": diff}


def test_mcf_counts_only_executed_attempts():
    a = [att("slip"), att("empty_grasp"), att("no_candidate", slot=-1), att("slip"), att("success"), att("slip")]
    # runs of executed failures: slip, empty, slip (the no_candidate cycle is not an attempt) = 3
    assert max_consecutive_failures(a) == 3


def test_summary_by_hand():
    e1 = ep([att("success", rd=3, ro=0), att("slip", rd=1, ro=1), att("success", rd=0, ro=2)], 2, 2, "easy")
    e2 = ep([att("empty_grasp", rd=5, ro=0, retries=2, failed=1), att("success")], 3, 1, "hard", pushed=[2])
    s = summarize([e1, e2])
    assert s["attempts"] == 5 and s["successes"] == 3
    assert s["GSR"] == pytest.approx(60.0)
    assert s["cleared"] == 1 and s["CR"] == pytest.approx(50.0)
    assert s["MCF"] == 1
    assert s["LAT"] == pytest.approx(0.15)
    # promoted: (3->0), (5->0); same: (1->1), (0->0); demoted: (0->2)
    assert s["rank_shift"]["promoted"] == 2 and s["rank_shift"]["same"] == 2 and s["rank_shift"]["demoted"] == 1
    assert s["rank_shift"]["mean_rank_detector"] == pytest.approx(9 / 5)
    assert s["planning"] == {"plans": 5, "failed_plans": 1, "retries": 2}
    assert s["failures"] == {"slip": 1, "empty_grasp": 1}
    assert s["per_difficulty"]["easy"]["CR"] == 100.0 and s["per_difficulty"]["hard"]["CR"] == 0.0
    assert s["pushed_out"] == 1 and s["objects_left"] == 1


def test_slips_by_phase_and_objects_placed():
    lift, release = att("slip"), att("slip")
    lift["lost_at"], release["lost_at"] = "lift", "release"
    e = ep([att("success"), lift, release, att("success")], 4, 2)
    e["objects_left"] = 0  # two objects lost outside both bins
    s = summarize([e])
    assert s["slips_lost_at"] == {"lift": 1, "release": 1}
    assert s["objects_placed"] == 2 and s["objects_total"] == 4
    assert s["cleared"] == 0


def test_closing_views_of_an_empty_bin_are_not_failures_but_a_stuck_view_is():
    stop = [att("no_candidate", slot=-1), att("bin_empty", slot=-1)]
    cleared = ep([att("success"), att("no_candidate", slot=-1), att("success")] + stop, 2, 2)
    # the bin still holds an object: its no-candidate views are failures of the detector
    stuck = ep([att("success"), att("no_candidate", slot=-1), att("no_candidate", slot=-1)], 2, 1)
    s = summarize([cleared, stuck])
    assert s["empty_bin_views"] == 2
    # the mid-episode no_candidate of the cleared episode and both views of the stuck one count
    assert s["failures"] == {"no_candidate": 3}
