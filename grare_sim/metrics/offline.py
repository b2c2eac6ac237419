"""Ranking metrics of the paper and the official GraspNet evaluator (pure numpy).

Conventions:

* A ranking is given as scores, higher = tried earlier; ties are broken by
  the candidate's row index (stable sort), which the evaluator leaves
  arbitrary.
* Percentages are returned in percent (0-100), as the paper reports them.
* Paper success (DS@K, frame success, transitions): collision-free, nonempty,
  force closure at mu <= 0.4 (:meth:`GraspLabels.success`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from grare_sim.errors import ConfigError
from grare_sim.grasps import MU_LEVELS, NMS_ROT_DEG, NMS_TRANS, descending_order, grasp_nms
from grare_sim.types import GraspCandidates, GraspLabels

#: Evaluator settings: 10 grasps per object, top 50 per frame (NMS: :mod:`grare_sim.grasps`).
MAX_PER_OBJECT = 10
TOP_K = 50


def _groups(cands, labels, idx, object_points):
    """Object group of each candidate in ``idx``.

    labels.object_id is used; -1 rows go to the object owning the nearest
    point of ``object_points`` when given, else stay a group of their own.
    """
    grp = np.asarray(labels.object_id)[idx].astype(np.int64)
    miss = grp < 0
    if object_points is not None and miss.any():
        from scipy.spatial import cKDTree

        pts, ids = object_points
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        if len(pts):
            _, near = cKDTree(pts).query(cands.translations[idx[miss]])
            grp[miss] = np.asarray(ids, dtype=np.int64)[near]
    return grp


def _rank_within_group(grp: np.ndarray) -> np.ndarray:
    """(n,) 0-based position of each entry among the earlier entries of its group."""
    order = np.argsort(grp, kind="stable")
    g = grp[order]
    start = np.r_[0, np.flatnonzero(g[1:] != g[:-1]) + 1]
    run = np.cumsum(np.r_[True, g[1:] != g[:-1]]) - 1
    out = np.empty(len(grp), dtype=np.int64)
    out[order] = np.arange(len(grp)) - start[run]
    return out


def graspnet_ap_frame(
    cands: GraspCandidates,
    order_scores: np.ndarray,
    labels: GraspLabels,
    *,
    object_points: tuple[np.ndarray, np.ndarray] | None = None,
    top_k: int = TOP_K,
    max_per_object: int = MAX_PER_OBJECT,
    trans_thresh: float = NMS_TRANS,
    rot_thresh_deg: float = NMS_ROT_DEG,
    mu_levels: Sequence[float] = MU_LEVELS,
) -> dict:
    """The evaluator's per-frame precision for one ordering of the candidates.

    Steps: NMS by ``order_scores``; group by object (see below); each object
    keeps its ``max_per_object`` best; keep grasps scoring >= the
    ``top_k``-th highest survivor (ties can keep more); rank by score;
    precision@k = #(top min(k, n) with 0 < graspnet_score <= mu) / k.

    Grouping uses ``labels.object_id``. Where it is -1 (empty grasps) the
    candidate goes to the object owning the nearest point of
    ``object_points`` (as the evaluator assigns every grasp), else all -1
    rows form one group of their own (capped at ``max_per_object`` too).

    Args:
        cands: K candidates (camera frame).
        order_scores: (K,) ordering under test, higher = earlier.
        labels: ground truth of the K rows.
        object_points: optional ((N, 3) points in the candidates' frame [m],
            (N,) object id per point).
        top_k, max_per_object, trans_thresh, rot_thresh_deg: evaluator
            settings (defaults 50, 10, 0.03 m, 30 deg).
        mu_levels: friction thresholds.

    Returns:
        dict with ``precision`` ((len(mu_levels), top_k) array in [0, 1]),
        ``ranked`` ((n,) evaluated candidate rows in rank order) and ``AP``
        (mean precision, percent).
    """
    scores = np.asarray(order_scores, dtype=np.float64)
    prec = np.zeros((len(mu_levels), top_k))
    kept = grasp_nms(cands, scores, trans_thresh, rot_thresh_deg)
    if len(kept) == 0:
        return {"precision": prec, "ranked": kept, "AP": 0.0}
    grp = _groups(cands, labels, kept, object_points)
    # kept is in descending score order, so the first max_per_object of each group are its best.
    cand = kept[_rank_within_group(grp) < max_per_object]
    cut = scores[cand][min(top_k, len(cand)) - 1]
    ranked = cand[scores[cand] >= cut]  # still in descending score order
    gs = labels.graspnet_score()[ranked][:top_k]
    k = np.arange(1, top_k + 1)
    for m, mu in enumerate(mu_levels):
        good = (gs > 0) & (gs <= mu + 1e-9)
        hits = np.cumsum(good)
        hits = np.concatenate([hits, np.full(top_k - len(hits), hits[-1] if len(hits) else 0)])
        prec[m] = hits / k
    return {"precision": prec, "ranked": ranked, "AP": float(prec.mean() * 100.0)}


def ap_summary(precisions: Sequence[np.ndarray], mu_levels: Sequence[float] = MU_LEVELS) -> dict:
    """AP and AP@mu over frames, in percent.

    Args:
        precisions: per-frame (len(mu_levels), 50) arrays from
            :func:`graspnet_ap_frame`.

    Returns:
        {'AP': flat mean over frames, mu and k; 'AP@0.2': ..., 'AP@1.2': ...}.
    """
    if len(precisions) == 0:
        raise ConfigError("ap_summary needs at least one frame; got an empty list")
    p = np.stack([np.asarray(x, dtype=np.float64) for x in precisions])
    out = {"AP": float(p.mean() * 100.0)}
    for m, mu in enumerate(mu_levels):
        out[f"AP@{mu:.1f}"] = float(p[:, m].mean() * 100.0)
    return out


def average_ap(per_split: Mapping) -> dict:
    """"Average AP": the mean over splits of each AP entry.

    Args:
        per_split: split name -> :func:`ap_summary` dict, or -> list of
            per-frame precision arrays (summarised first).

    Returns:
        dict with the same keys as ap_summary, averaged over splits (percent).
    """
    if len(per_split) == 0:
        raise ConfigError("average_ap needs at least one split; got none")
    sums = [v if isinstance(v, Mapping) else ap_summary(v) for v in per_split.values()]
    return {key: float(np.mean([s[key] for s in sums])) for key in sums[0]}


# --------------------------------------------------------------------------
# Paper ranking analysis
# --------------------------------------------------------------------------
def success_in_order(labels: GraspLabels, scores: np.ndarray, mu_max: float = 0.4) -> np.ndarray:
    """(K,) bool paper success of the candidates in descending-score order."""
    return labels.success(mu_max)[descending_order(scores)]


def discounted_success_at_k(success_sorted: np.ndarray, k: int, *, missing_as_failure: bool = False) -> float:
    """Discounted Success@K of one frame, in percent.

    DS@K = sum_{r<=K} w_r s_r / sum_{r<=K} w_r * 100 with w_r = 1 / log2(r + 1)
    (r = 1-based rank, DCG weights). A frame with n < K candidates is scored
    over its n candidates; with ``missing_as_failure`` the absent ranks count
    as failures instead (denominator over all K ranks).

    Args:
        success_sorted: (n,) bool success in ranked order.
        k: cut-off K >= 1.

    Returns:
        DS@K in [0, 100]; 0 for a frame without candidates.
    """
    s = np.asarray(success_sorted, dtype=np.float64)
    n = min(int(k), len(s))
    if n == 0:
        return 0.0
    w = 1.0 / np.log2(np.arange(1, int(k) + 1) + 1.0)
    denom = w.sum() if missing_as_failure else w[:n].sum()
    return float(np.dot(w[:n], s[:n]) / denom * 100.0)


def topk_frame_success(success_sorted_frames: Sequence[np.ndarray], k: int) -> float:
    """Percent of frames with at least one success among their first K.

    Args:
        success_sorted_frames: per frame, (n_f,) bool success in ranked order.
        k: cut-off K >= 1.
    """
    if len(success_sorted_frames) == 0:
        return 0.0
    hit = [bool(np.any(np.asarray(s, dtype=bool)[: int(k)])) for s in success_sorted_frames]
    return float(np.mean(hit) * 100.0)


def top1_transitions(success_a_top1: np.ndarray, success_b_top1: np.ndarray) -> dict:
    """Top-1 outcome changes from ordering A (detector) to ordering B (re-ranked).

    Args:
        success_a_top1, success_b_top1: (F,) bool success of each frame's top
            candidate under A and B.

    Returns:
        {'failure_to_success', 'success_to_failure', 'net'} in percent of frames.
    """
    a = np.asarray(success_a_top1, dtype=bool)
    b = np.asarray(success_b_top1, dtype=bool)
    if a.shape != b.shape:
        raise ConfigError(f"top1_transitions needs equal shapes; got {a.shape} and {b.shape}")
    if a.size == 0:
        return {"failure_to_success": 0.0, "success_to_failure": 0.0, "net": 0.0}
    f2s = float(np.mean(~a & b) * 100.0)
    s2f = float(np.mean(a & ~b) * 100.0)
    return {"failure_to_success": f2s, "success_to_failure": s2f, "net": f2s - s2f}


def gap_closed(ap_r: float, ap_d: float, ap_oracle: float) -> float:
    """Percent of the detector-to-oracle AP gap closed by a re-ranker.

    (AP_r - AP_d) / (AP_oracle - AP_d) * 100; nan when the gap is zero.
    """
    gap = ap_oracle - ap_d
    if gap == 0:
        return float("nan")
    return float((ap_r - ap_d) / gap * 100.0)
