"""``detector``: the detector's own order (its confidence), the paired baseline."""

from __future__ import annotations

import numpy as np

from grare_sim.orders.base import BaseOrder


class DetectorOrder(BaseOrder):
    name = "detector"

    def score(self, frame, cands, labels=None) -> np.ndarray:
        # Descending detector rank reproduces the detector's order exactly, ties included.
        return -cands.detector_rank.astype(np.float64)
