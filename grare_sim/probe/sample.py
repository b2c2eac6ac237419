"""Label classes and the seeded census + stratified sample of a frame's candidates."""

from __future__ import annotations

import math

import numpy as np

PROBE_ORDERS = ("detector", "grare", "random", "oracle[graspnet]", "oracle[pad]")
LABEL_CLASSES = ("0.2", "0.4", "0.6", "0.8", "1.0", "1.2", "no finite mu", "collision", "empty")


def label_class(mu: float, collision: bool, empty: bool) -> str:
    """One of LABEL_CLASSES for one candidate's label."""
    if collision:
        return "collision"
    if empty:
        return "empty"
    if not math.isfinite(mu):
        return "no finite mu"
    return f"{mu:.1f}"


def label_score(cls: str) -> float:
    """Score of a label class for the ROC: 1 / mu, 0 for no finite mu, -1 for collision or empty."""
    if cls in ("collision", "empty"):
        return -1.0
    if cls == "no finite mu":
        return 0.0
    return 1.0 / float(cls)


def frame_sample(strata: list, census: set, per_frame: int, rng) -> dict:
    """Rows to probe and their weights: the census rows (weight 1) and a stratified draw of the rest.

    Args:
        strata: (K,) stratum key of each candidate row.
        census: rows probed whatever their stratum.
        per_frame: rows drawn from the rest, allocated evenly over the non-empty strata (a stratum
            smaller than its share gives its surplus to the others).
        rng: numpy Generator (seeded per frame).

    Returns:
        row -> weight (the number of rest rows of its stratum each drawn row stands for).
    """
    rest: dict = {}
    for row, key in enumerate(strata):
        if row not in census:
            rest.setdefault(key, []).append(row)
    keys = sorted(rest)
    take = {k: 0 for k in keys}
    left = min(int(per_frame), sum(len(v) for v in rest.values()))
    while left > 0:  # even allocation, smallest strata filled first
        open_ = [k for k in keys if take[k] < len(rest[k])]
        share = max(1, left // len(open_))
        for k in sorted(open_, key=lambda k: (len(rest[k]) - take[k], k)):
            add = min(share, len(rest[k]) - take[k], left)
            take[k] += add
            left -= add
            if left == 0:
                break
    out = {int(r): 1.0 for r in census}
    for k in keys:
        if take[k]:
            rows = rng.choice(np.asarray(rest[k]), size=take[k], replace=False)
            for r in rows:
                out[int(r)] = len(rest[k]) / take[k]
    return out


def probe_frames(num_scenes: int, frames: int) -> list:
    """Which of ``grare-sim eval``'s frames (0-based frame index f: scene ``1 + f % num_scenes``) a probe of
    ``frames`` frames takes: evenly spread over the suite's scenes when fewer than its scenes (suites list
    easy, medium then hard scenes, so the first N alone would all be easy), else the first ``frames``."""
    if frames >= num_scenes:
        return list(range(int(frames)))
    return sorted({int(round(x)) for x in np.linspace(0, num_scenes - 1, int(frames))})


def _ranked(cands, scores, labels, top_k: int) -> list:
    """First ``top_k`` rows of the AP ranking (NMS, MAX_PER_OBJECT per object) of an order."""
    from grare_sim.metrics.offline import graspnet_ap_frame

    if len(cands) == 0:
        return []
    return [int(r) for r in graspnet_ap_frame(cands, scores, labels, top_k=top_k)["ranked"][:top_k]]


def _label_dict(labels, row: int) -> dict:
    mu = float(labels.mu[row])
    return {"class": label_class(mu, bool(labels.collision[row]), bool(labels.empty[row])),
            "object": int(labels.object_id[row])}
