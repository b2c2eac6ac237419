"""``random``: a seeded random order, the floor for any ranking."""

from __future__ import annotations

import numpy as np

from grare_sim.orders.base import BaseOrder


class RandomOrder(BaseOrder):
    name = "random"

    def __init__(self, seed=0):
        self.reset(seed)

    def reset(self, seed) -> None:
        """Restart from ``seed`` (an int or a sequence of ints, as ``default_rng`` takes)."""
        self.rng = np.random.default_rng(seed)

    def score(self, frame, cands, labels=None) -> np.ndarray:
        return self.rng.random(len(cands))
