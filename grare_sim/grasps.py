"""Grasp-level rules shared by detectors, labels and metrics: the evaluator's friction levels and grasp NMS.

Pure numpy, below every package that handles candidates.
"""

from __future__ import annotations

import math

import numpy as np

from grare_sim.types import GraspCandidates

#: Friction coefficients the evaluator scans; also the thresholds of AP@mu.
MU_LEVELS = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)
#: Evaluator settings: NMS 3 cm / 30 deg.
NMS_TRANS = 0.03
NMS_ROT_DEG = 30.0


def descending_order(scores: np.ndarray) -> np.ndarray:
    """Indices by descending score, ties by index."""
    return np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")


#: Tie bands of the NMS thresholds: a pair this close to a threshold is at it, whatever the last bit says
#: (float64 errors of the distance and the angle are ~1e-17 m and ~1e-15 rad).
NMS_TIE_M = 1e-12
NMS_TIE_RAD = 1e-9


def grasp_nms(
    cands: GraspCandidates,
    scores: np.ndarray,
    trans_thresh: float = NMS_TRANS,
    rot_thresh_deg: float = NMS_ROT_DEG,
) -> np.ndarray:
    """Greedy grasp NMS of the evaluator.

    A grasp is dropped when its translation is within ``trans_thresh`` AND its
    rotation within ``rot_thresh_deg`` of an already kept, higher-scored grasp
    (angle = acos((tr(R_i R_j^T) - 1) / 2), computed as graspnms's C++ does).
    Width, depth and object id play no part. Ties in score keep row order
    (the C++ std::sort leaves them unspecified).

    Args:
        cands: K candidates.
        scores: (K,) ordering under test, higher = earlier.
        trans_thresh: translation threshold [m].
        rot_thresh_deg: rotation threshold [deg].

    Returns:
        (M,) int indices of the kept candidates, in descending score order.
    """
    order = descending_order(scores)
    t = cands.translations[order]
    r = cands.rotations[order].reshape(-1, 3, 3)
    # graspnms's C++ (graspnms.cpp iou()): sqrt of the summed squares, trace of R_i R_j^T summed row by
    # row, clamped to [-1, 3], acos(0.5 (trace - 1)), both compared strictly. A pair within NMS_TIE_* of a
    # threshold counts as at it (kept): there the C++ decides by the last bit of libm's acos, which
    # differs between CPUs (glibc picks an FMA or a plain kernel at run time)
    rot_thresh = rot_thresh_deg / 180.0 * math.pi
    suppressed = np.zeros(len(order), dtype=bool)
    keep = []
    for i in range(len(order)):
        if suppressed[i]:
            continue
        keep.append(i)
        d = t[i] - t[i + 1 :]
        dist = np.sqrt((d[:, 0] ** 2 + d[:, 1] ** 2) + d[:, 2] ** 2)
        near = np.flatnonzero((dist < trans_thresh - NMS_TIE_M) & ~suppressed[i + 1 :])
        if len(near) == 0:
            continue
        rows = r[i + 1 :][near] * r[i][None]
        diag = (rows[:, :, 0] + rows[:, :, 1]) + rows[:, :, 2]
        trace = np.clip((diag[:, 0] + diag[:, 1]) + diag[:, 2], -1.0, 3.0)
        ang = np.array([math.acos(0.5 * (x - 1.0)) for x in trace.tolist()])  # libm's acos, as the C++
        suppressed[i + 1 + near[ang < rot_thresh - NMS_TIE_RAD]] = True
    return order[np.asarray(keep, dtype=np.int64)]
