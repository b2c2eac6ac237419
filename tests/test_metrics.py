"""Small rankings whose metrics are worked out by hand (arithmetic in comments)."""

import math

import numpy as np
import pytest

from grare_sim.metrics.offline import (
    ap_summary,
    average_ap,
    discounted_success_at_k,
    gap_closed,
    graspnet_ap_frame,
    success_in_order,
    top1_transitions,
    topk_frame_success,
)
from grare_sim.grasps import grasp_nms
from grare_sim.orders.oracle import oracle_scores
from grare_sim.types import GraspCandidates, GraspLabels

INF = np.inf


def _rot_x(deg):
    a = np.deg2rad(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _cands(translations, rotations=None):
    t = np.asarray(translations, dtype=float)
    k = len(t)
    r = np.tile(np.eye(3), (k, 1, 1)) if rotations is None else np.asarray(rotations)
    return GraspCandidates(r, t, np.full(k, 0.05), np.full(k, 0.02), np.full(k, 0.02), np.zeros(k))


def _spread(k):
    """k grasp points 10 cm apart on a line (no NMS suppression)."""
    return [[0.1 * i, 0.0, 0.0] for i in range(k)]


def _labels(mu, collision=None, empty=None, object_id=None):
    mu = np.asarray(mu, dtype=float)
    k = len(mu)
    return GraspLabels(
        mu=mu,
        collision=np.zeros(k, bool) if collision is None else np.asarray(collision),
        empty=np.zeros(k, bool) if empty is None else np.asarray(empty),
        object_id=np.arange(k) if object_id is None else np.asarray(object_id),
    )


# --- NMS -------------------------------------------------------------------
def test_nms_drops_near_duplicate_keeps_rotated_and_far():
    # 0: origin, score .9 (kept first). 1: 1 cm away, same rotation -> within
    # 3 cm and 0 deg -> dropped. 2: 1 cm away, turned 90 deg -> kept.
    # 3: 5 cm away -> kept. 4: same spot as 0, turned 20 deg (< 30) -> dropped.
    # 5: same spot, turned 40 deg -> kept.
    t = [[0, 0, 0], [0.01, 0, 0], [0.01, 0, 0], [0.05, 0, 0], [0, 0, 0], [0, 0, 0]]
    r = [np.eye(3), np.eye(3), _rot_x(90), np.eye(3), _rot_x(20), _rot_x(40)]
    scores = [0.9, 0.8, 0.7, 0.6, 0.5, 0.4]
    kept = grasp_nms(_cands(t, r), np.array(scores))
    assert kept.tolist() == [0, 2, 3, 5]
    # Reversed order 5, 4, 3, 2, 1, 0: 5 kept; 4 is 20 deg from 5 -> dropped;
    # 3 (5 cm) kept; 2 (50 deg from 5) kept; 1 (40 deg from 5, 90 from 2, 4 cm
    # from 3) kept; 0 is 1 cm and 0 deg from 1 -> dropped.
    kept_rev = grasp_nms(_cands(t, r), -np.array(scores))
    assert kept_rev.tolist() == [5, 3, 2, 1]


# --- GraspNet AP -------------------------------------------------------------
def test_ap_frame_by_hand():
    # Ranked graspnet scores: [0.2, -1 (collision), 0.6, 0.4]; one object each.
    # Correct at mu (0 < s <= mu):
    #   mu=0.2: [1,0,0,0] -> hits 1,1,1,1 -> p@k = 1, 1/2, 1/3, 1/4, then 1/k
    #   mu=0.4: [1,0,0,1] -> hits 1,1,1,2 -> 1, 1/2, 1/3, 2/4, then 2/k
    #   mu>=0.6: [1,0,1,1] -> hits 1,1,2,3 -> 1, 1/2, 2/3, 3/4, then 3/k
    lab = _labels([0.2, INF, 0.6, 0.4], collision=[False, True, False, False])
    out = graspnet_ap_frame(_cands(_spread(4)), np.array([4.0, 3.0, 2.0, 1.0]), lab)
    p = out["precision"]
    assert p.shape == (6, 50)
    k = np.arange(1, 51)
    exp02 = 1.0 / k
    exp04 = np.r_[1, 1 / 2, 1 / 3, 2 / 4, 2.0 / k[4:]]
    exp06 = np.r_[1, 1 / 2, 2 / 3, 3 / 4, 3.0 / k[4:]]
    np.testing.assert_allclose(p[0], exp02)
    np.testing.assert_allclose(p[1], exp04)
    for m in range(2, 6):
        np.testing.assert_allclose(p[m], exp06)
    # AP@0.2 = H_50 / 50 = 4.4992 / 50 = 8.998 %.
    h50 = sum(1.0 / i for i in range(1, 51))
    assert ap_summary([p])["AP@0.2"] == pytest.approx(100 * h50 / 50)
    assert out["AP"] == pytest.approx(100 * (exp02.sum() + exp04.sum() + 4 * exp06.sum()) / 300)
    assert out["ranked"].tolist() == [0, 1, 2, 3]


def test_ap_frame_order_matters_and_empty_frame_is_zero():
    # Same 2 grasps: good one first -> p@1 = 1; bad first -> p@1 = 0, p@2 = 1/2.
    lab = _labels([0.2, INF], collision=[False, True])
    c = _cands(_spread(2))
    good = graspnet_ap_frame(c, np.array([1.0, 0.0]), lab)["precision"]
    bad = graspnet_ap_frame(c, np.array([0.0, 1.0]), lab)["precision"]
    assert good[0, 0] == 1.0 and bad[0, 0] == 0.0 and bad[0, 1] == 0.5
    none = graspnet_ap_frame(GraspCandidates.empty(), np.zeros(0), _labels([]))
    assert not none["precision"].any() and none["AP"] == 0.0


def test_ap_frame_nms_runs_on_the_order_under_test():
    # Two near-duplicates (1 cm, same rotation): only the first in the order
    # survives. Grasp 0 is bad, grasp 1 good: detector order keeps the bad
    # one (p@1 = 0); reversed order keeps the good one (p@1 = 1).
    lab = _labels([INF, 0.2], collision=[True, False], object_id=[0, 0])
    c = _cands([[0, 0, 0], [0.01, 0, 0]])
    a = graspnet_ap_frame(c, np.array([1.0, 0.0]), lab)
    b = graspnet_ap_frame(c, np.array([0.0, 1.0]), lab)
    assert a["ranked"].tolist() == [0] and a["precision"][0, 0] == 0.0
    assert b["ranked"].tolist() == [1] and b["precision"][0, 0] == 1.0


def test_ten_per_object_cap():
    # 12 grasps on object 5 (scores 12..1 -> rows 0..11) and one on object 9
    # (score 0.5). Object 5 keeps rows 0..9; rows 10, 11 (the only good ones
    # on object 5) are cut, so at mu = 0.2 only row 12 counts: it ranks 11th.
    mu = [INF] * 10 + [0.2, 0.2, 0.2]
    lab = _labels(mu, collision=[True] * 10 + [False] * 3, object_id=[5] * 12 + [9])
    scores = np.r_[np.arange(12, 0, -1), 0.5]
    out = graspnet_ap_frame(_cands(_spread(13)), scores, lab)
    assert out["ranked"].tolist() == list(range(10)) + [12]
    # hits at mu=0.2: 0 for k <= 10, 1 from k = 11 -> p@11 = 1/11, p@50 = 1/50.
    assert out["precision"][0, 9] == 0.0
    assert out["precision"][0, 10] == pytest.approx(1 / 11)
    assert out["precision"][0, 49] == pytest.approx(1 / 50)


def test_top50_cut_keeps_ties():
    # 6 objects x 10 grasps = 60 survivors. Scores: 48 distinct high ones,
    # then 5 tied at 0.5 (ranks 49..53), then 7 lower. The 50th score is 0.5,
    # so all scores >= 0.5 stay: 48 + 5 = 53. Precision only looks at k <= 50.
    scores = np.r_[np.linspace(2.0, 1.0, 48), np.full(5, 0.5), np.linspace(0.4, 0.1, 7)]
    obj = np.repeat(np.arange(6), 10)
    lab = _labels(np.full(60, 0.2), object_id=obj)
    out = graspnet_ap_frame(_cands(_spread(60)), scores, lab)
    assert len(out["ranked"]) == 53
    assert set(out["ranked"].tolist()) == set(range(53))
    assert out["ranked"][48:].tolist() == [48, 49, 50, 51, 52]  # ties by row
    np.testing.assert_allclose(out["precision"], 1.0)  # every grasp correct


def test_unassigned_grasps_group():
    # 11 empty grasps (object_id -1). Without object points they form one
    # group capped at 10; with points splitting them between two objects
    # (rows 0..5 near object 1, rows 6..10 near object 2) all 11 stay.
    k = 11
    lab = _labels(np.full(k, INF), empty=np.ones(k, bool), object_id=np.full(k, -1))
    c = _cands(_spread(k))
    scores = np.arange(k, 0, -1.0)
    assert len(graspnet_ap_frame(c, scores, lab)["ranked"]) == 10
    pts = np.array(_spread(k)) + [0, 0, 0.001]
    ids = np.r_[np.full(6, 1), np.full(5, 2)]
    assert len(graspnet_ap_frame(c, scores, lab, object_points=(pts, ids))["ranked"]) == 11


def test_ap_summary_and_average_ap():
    # Frame A all ones, frame B all zeros -> AP 50; AP@mu 50 for every mu.
    a, b = np.ones((6, 50)), np.zeros((6, 50))
    s = ap_summary([a, b])
    assert s["AP"] == pytest.approx(50.0)
    assert set(s) == {"AP", "AP@0.2", "AP@0.4", "AP@0.6", "AP@0.8", "AP@1.0", "AP@1.2"}
    # Row 0 only in frame C: AP@0.2 = 100, others 0, AP = 100/6.
    c = np.zeros((6, 50))
    c[0] = 1.0
    sc = ap_summary([c])
    assert sc["AP@0.2"] == pytest.approx(100.0) and sc["AP@0.4"] == 0.0
    assert sc["AP"] == pytest.approx(100 / 6)
    # Average over splits: (50 + 100/6) / 2.
    avg = average_ap({"seen": s, "novel": [c]})
    assert avg["AP"] == pytest.approx((50 + 100 / 6) / 2)
    assert avg["AP@0.2"] == pytest.approx(75.0)


# --- Paper ranking analysis --------------------------------------------------
def test_discounted_success_by_hand():
    # w_r = 1/log2(r+1): w1 = 1, w2 = 0.63093, w3 = 0.5, w4 = 0.43068, w5 = 0.38685.
    w = [1 / math.log2(r + 1) for r in range(1, 6)]
    s = np.array([False, True, True])
    # K=3: (w2 + w3) / (w1 + w2 + w3) = 1.13093 / 2.13093 = 53.07 %.
    assert discounted_success_at_k(s, 3) == pytest.approx(100 * (w[1] + w[2]) / sum(w[:3]))
    assert discounted_success_at_k(s, 3) == pytest.approx(53.072, abs=1e-3)
    assert discounted_success_at_k(s, 1) == 0.0
    # K=5 with only 3 candidates: scored over those 3 (same 53.07 %), or with
    # the 2 missing ranks as failures: 1.13093 / 2.94846 = 38.36 %.
    assert discounted_success_at_k(s, 5) == pytest.approx(discounted_success_at_k(s, 3))
    assert discounted_success_at_k(s, 5, missing_as_failure=True) == pytest.approx(
        100 * (w[1] + w[2]) / sum(w)
    )
    assert discounted_success_at_k(np.zeros(0, bool), 5) == 0.0
    assert discounted_success_at_k(np.ones(4, bool), 3) == pytest.approx(100.0)


def test_topk_frame_success_and_transitions():
    frames = [np.array([0, 1], bool), np.array([0, 0], bool), np.array([1], bool)]
    # K=1: only frame 3 -> 1/3; K=2: frames 1 and 3 -> 2/3.
    assert topk_frame_success(frames, 1) == pytest.approx(100 / 3)
    assert topk_frame_success(frames, 2) == pytest.approx(200 / 3)
    # 5 frames: a (detector) top-1 = T T F F F, b (re-ranked) = T F T T F.
    # F->S: frames 3, 4 = 2/5 = 40 %; S->F: frame 2 = 20 %; net +20.
    tr = top1_transitions([1, 1, 0, 0, 0], [1, 0, 1, 1, 0])
    assert tr == pytest.approx({"failure_to_success": 40.0, "success_to_failure": 20.0, "net": 20.0})


def test_success_in_order():
    # mu 0.4 passes (<= 0.4), 0.6 does not, collision does not.
    lab = _labels([0.6, 0.4, 0.2], collision=[False, False, True])
    assert success_in_order(lab, np.array([0.1, 0.9, 0.5])).tolist() == [True, False, False]


def test_oracle_order():
    # mu: [0.6, 0.2, inf (collision), 0.2, 0.4 but empty]; conf [.1 .5 .9 .7 .8].
    # Finite-mu, valid rows by increasing mu: 0.2 -> rows 3 (.7), 1 (.5); then
    # 0.6 -> row 0. Invalid rows by confidence: 2 (.9), 4 (.8).
    lab = _labels([0.6, 0.2, INF, 0.2, 0.4], collision=[0, 0, 1, 0, 0], empty=[0, 0, 0, 0, 1])
    conf = np.array([0.1, 0.5, 0.9, 0.7, 0.8])
    s = oracle_scores(lab, conf)
    assert np.argsort(-s).tolist() == [3, 1, 0, 2, 4]
    # Equal mu and confidence: the earlier row first.
    lab2 = _labels([0.2, 0.2])
    assert np.argsort(-oracle_scores(lab2, np.array([0.5, 0.5]))).tolist() == [0, 1]


def test_oracle_ap_upper_bounds_random_orders():
    rng = np.random.default_rng(3)
    k = 80
    mu = rng.choice([0.2, 0.4, 0.6, 0.8, 1.0, 1.2, INF], k)
    lab = _labels(mu, collision=~np.isfinite(mu), object_id=rng.integers(0, 6, k))
    c = _cands(rng.uniform(-0.3, 0.3, (k, 3)))
    conf = rng.random(k)
    ap_o = graspnet_ap_frame(c, oracle_scores(lab, conf), lab)["AP"]
    for seed in range(5):
        assert graspnet_ap_frame(c, np.random.default_rng(seed).random(k), lab)["AP"] <= ap_o + 1e-9


def test_gap_closed():
    # Paper Table oracle, RealSense GN: (49.45 - 35.85) / (72.64 - 35.85) = 36.97 %.
    assert gap_closed(49.45, 35.85, 72.64) == pytest.approx(36.967, abs=1e-3)
    assert gap_closed(40.0, 40.0, 80.0) == 0.0
    assert math.isnan(gap_closed(1.0, 2.0, 2.0))
