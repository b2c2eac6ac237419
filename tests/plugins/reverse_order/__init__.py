"""A third-party ordering policy: the detector's order reversed, ties broken at random."""

import numpy as np


class ReverseOrder:
    name = "reverse"
    privileged = False

    def __init__(self, seed=0):
        self.reset(seed)

    def reset(self, seed):
        self.rng = np.random.default_rng(seed)

    def preflight(self):
        pass

    def score(self, frame, cands, labels=None):
        return -np.asarray(cands.scores, dtype=np.float64) + 1e-9 * self.rng.random(len(cands))
