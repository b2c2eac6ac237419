"""``oracle``: analytic ground truth; privileged (not deployable), the upper bound of the gap closed."""

from __future__ import annotations

import numpy as np

from grare_sim.errors import ConfigError
from grare_sim.orders.base import BaseOrder
from grare_sim.types import GraspLabels


def oracle_scores(labels: GraspLabels, confidences: np.ndarray) -> np.ndarray:
    """Scores whose descending order is the paper's oracle ranking.

    Reading of the paper ("places successful grasps first and orders them by
    increasing finite mu_i, with ties resolved by detector confidence and the
    original candidate order"): every collision-free, nonempty grasp with a
    finite mu comes first, by increasing mu (so the mu <= 0.4 successes lead,
    then 0.6 ... 1.2, which is what maximises AP over all six thresholds);
    ties by descending confidence, then row index. All other grasps follow by
    descending confidence, then row index.

    Args:
        labels: ground truth of the K rows.
        confidences: (K,) detector confidences.

    Returns:
        (K,) float scores, distinct, K for the oracle's first grasp down to 1.
    """
    conf = np.asarray(confidences, dtype=np.float64)
    gs = labels.graspnet_score()
    valid = gs > 0
    tier = np.where(valid, 0, 1)
    mu_key = np.where(valid, gs, 0.0)
    idx = np.arange(len(conf))
    order = np.lexsort((idx, -conf, mu_key, tier))
    out = np.empty(len(conf))
    out[order] = np.arange(len(conf), 0, -1, dtype=np.float64)
    return out


class OracleOrder(BaseOrder):
    name = "oracle"
    privileged = True
    upper_bound = True

    def score(self, frame, cands, labels=None) -> np.ndarray:
        if len(cands) == 0:
            return np.zeros(0)
        if labels is None:
            raise ConfigError("the oracle order needs the privileged ground-truth labels")
        return oracle_scores(labels, cands.scores)
