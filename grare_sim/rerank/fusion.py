"""Score fusion (paper Sec. "Score Fusion"): s = (1 - lam) * z(b) + lam * z(g).

Pure numpy; no learning. The re-ranked order sorts ``s`` in descending order,
ties broken by descending detector confidence and then by the original index,
so that ``lam = 0`` reproduces the detector's confidence order exactly (paper
supplement, "Score-Fusion Weight": "At lambda=0 ... exactly reproduces the
detector order").
"""

from __future__ import annotations

import numpy as np

from grare_sim.errors import InputError

#: Paper Table model_hparams: the score-fusion weight lambda.
DEFAULT_LAM = 1.0


def zscore(x) -> np.ndarray:
    """Z-score within the set (population std). Constant or empty input -> zeros.

    Raises:
        ValueError: ``x`` holds a non-finite value.
    """
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    if x.size == 0:
        return x.copy()
    if not np.all(np.isfinite(x)):
        raise InputError("zscore needs finite values; got NaN or inf")
    if np.ptp(x) == 0.0:
        return np.zeros_like(x)
    sd = x.std()
    if sd == 0.0:  # pragma: no cover - ptp > 0 implies sd > 0 for finite x
        return np.zeros_like(x)
    return (x - x.mean()) / sd


def fuse_scores(confidence, quality, lam: float = DEFAULT_LAM) -> np.ndarray:
    """Fused ranking score s_i = (1 - lam) * b~_i + lam * g~_i.

    Args:
        confidence: (K,) detector confidences b_i.
        quality: (K,) predicted qualities g^_i (ignored when ``lam == 0``).
        lam: fusion weight in [0, 1] (paper default 1.0, Table model_hparams).

    Returns:
        (K,) float64 fused scores. A term whose weight is 0 is skipped, so
        ``lam = 0`` gives exactly z(b) and ``lam = 1`` exactly z(g).
    """
    lam = float(lam)
    if not 0.0 <= lam <= 1.0:
        raise InputError(f"lam must lie in [0, 1], got {lam}")
    b = np.asarray(confidence, dtype=np.float64).reshape(-1)
    s = np.zeros_like(b)
    if lam < 1.0:
        s = s + (1.0 - lam) * zscore(b)
    if lam > 0.0:
        g = np.asarray(quality, dtype=np.float64).reshape(-1)
        if g.shape != b.shape:
            raise InputError(f"confidence and quality must have the same length, got {b.shape} and {g.shape}")
        s = s + lam * zscore(g)
    return s


def rerank_order(confidence, quality, lam: float = DEFAULT_LAM) -> np.ndarray:
    """Row indices sorted by descending fused score (tried first = first).

    Ties in ``s`` are broken by descending confidence, then by ascending row
    index. Because z(b) is a monotone map of b, ``lam = 0`` returns exactly
    ``np.argsort(-confidence, kind="stable")``, i.e. the detector's order as
    :func:`grare_sim.types.rank_of` defines it.
    """
    b = np.asarray(confidence, dtype=np.float64).reshape(-1)
    s = fuse_scores(b, quality, lam)
    # np.lexsort sorts by the last key first.
    return np.lexsort((np.arange(len(b)), -b, -s))


def rerank_ranks(confidence, quality, lam: float = DEFAULT_LAM) -> np.ndarray:
    """(K,) rank of each row under :func:`rerank_order` (0 = tried first)."""
    order = rerank_order(confidence, quality, lam)
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    return rank
