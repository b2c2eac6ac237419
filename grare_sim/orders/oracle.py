"""``oracle``: analytic ground truth; privileged (not deployable), the upper bound of the gap closed."""

from __future__ import annotations

import numpy as np

from grare_sim.errors import ConfigError
from grare_sim.orders.base import BaseOrder


class OracleOrder(BaseOrder):
    name = "oracle"
    privileged = True
    upper_bound = True

    def score(self, frame, cands, labels=None) -> np.ndarray:
        if len(cands) == 0:
            return np.zeros(0)
        if labels is None:
            raise ConfigError("the oracle order needs the privileged ground-truth labels")
        from grare_sim.labels.offline_metrics import oracle_scores

        return oracle_scores(labels, cands.scores)
