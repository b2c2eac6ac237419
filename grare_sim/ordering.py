"""Ordering policies: one score per candidate, tried in descending score.

- ``detector``: the detector's own order (its confidence).
- ``random``: a seeded random order (a floor for any ranking).
- ``oracle``: analytic ground truth (privileged: not deployable).
- ``grare``: the GraRe re-ranker from a checkpoint (z-score fusion with lambda); its
  object masks come from the own RGB-D segmenter by default (``masks="own"``), or from
  the simulator's segmentation (``masks="truth"``, privileged: an upper bound).
"""

from __future__ import annotations

import time

import numpy as np

from grare_sim.errors import ConfigError, unknown
from grare_sim.perception import DEFAULT_MASKS
from grare_sim.types import GraspCandidates, GraspLabels, RGBDFrame

ORDERS = ("detector", "grare", "oracle", "random")


class DetectorOrder:
    name = "detector"
    privileged = False

    def reset(self, seed) -> None:
        pass

    def score(self, frame: RGBDFrame, cands: GraspCandidates, labels: GraspLabels | None = None) -> np.ndarray:
        # Descending detector rank reproduces the detector's order exactly, ties included.
        return -cands.detector_rank.astype(np.float64)


class RandomOrder:
    name = "random"
    privileged = False

    def __init__(self, seed: int = 0):
        self.reset(seed)

    def reset(self, seed) -> None:
        """Restart the random order from ``seed`` (an int or a sequence of ints, as ``default_rng`` takes)."""
        self.rng = np.random.default_rng(seed)

    def score(self, frame, cands, labels=None) -> np.ndarray:
        return self.rng.random(len(cands))


class OracleOrder:
    name = "oracle"
    privileged = True

    def reset(self, seed) -> None:
        pass

    def score(self, frame, cands, labels=None) -> np.ndarray:
        if len(cands) == 0:
            return np.zeros(0)
        if labels is None:
            raise ConfigError("the oracle order needs the privileged ground-truth labels")
        from grare_sim.labels.metrics import oracle_scores

        return oracle_scores(labels, cands.scores)


class _TimedMasks:
    """A mask provider that adds the seconds its calls take to ``seconds`` (the segmentation time)."""

    def __init__(self, inner):
        self.inner = inner
        self.seconds = 0.0

    def assign(self, frame, uv, centers_cam, cloud=None):
        t = time.perf_counter()
        try:
            return self.inner.assign(frame, uv, centers_cam, cloud=cloud)
        finally:
            self.seconds += time.perf_counter() - t

    def __call__(self, *args, **kwargs):
        t = time.perf_counter()
        try:
            return self.inner(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - t


class GraReOrder:
    """GraRe quality fused with the detector confidence (paper's score fusion).

    ``score`` includes the object segmentation (as the paper's latency includes
    MobileSAM); ``timings["segment"]`` holds the part of the last call spent in
    the mask provider.
    """

    name = "grare"
    privileged = False

    def __init__(self, checkpoint=None, lam: float = 1.0, detector: str = "antipodal", device: str = "cpu",
                 masks: str = DEFAULT_MASKS):
        from grare_sim.perception import MASK_PROVIDERS, make_mask_provider
        from grare_sim.rerank.checkpoint import default_checkpoint, load_checkpoint

        if masks not in MASK_PROVIDERS:  # before the checkpoint loads
            raise unknown("mask provider", masks, MASK_PROVIDERS)
        self.path = checkpoint or default_checkpoint(detector)
        self.model, self.cfg = load_checkpoint(self.path, device=device)
        self.lam = float(lam)
        self.device = device
        self.masks = masks  # object-mask provider: "own" (perception.segmenter) or "truth" (simulator)
        self.privileged = masks == "truth"
        self.mask_provider = make_mask_provider(masks, self.cfg)
        self.timings: dict = {}

    def reset(self, seed) -> None:
        pass  # deterministic: nothing random to restart

    def score(self, frame, cands, labels=None) -> np.ndarray:
        from grare_sim.rerank.predict import predict_quality
        from grare_sim.rerank.fusion import fuse_scores

        self.timings = {"segment": 0.0}
        if len(cands) == 0:
            return np.zeros(0)
        timed = _TimedMasks(self.mask_provider) if hasattr(self.mask_provider, "assign") else None
        quality = predict_quality(self.model, self.cfg, frame, cands, device=self.device,
                                  mask_provider=timed or self.mask_provider)
        if timed is not None:
            self.timings["segment"] = timed.seconds
        else:
            self.timings.pop("segment")
        return fuse_scores(cands.scores, quality, self.lam)


def make_order(name: str, *, seed: int = 0, detector: str = "antipodal", checkpoint=None, lam: float = 1.0,
               masks: str = DEFAULT_MASKS):
    """Build an ordering policy by name (one of :data:`ORDERS`); ``masks`` picks GraRe's mask provider
    (``own``, the default, or ``truth``)."""
    if name == "detector":
        return DetectorOrder()
    if name == "random":
        return RandomOrder(seed)
    if name == "oracle":
        return OracleOrder()
    if name == "grare":
        return GraReOrder(checkpoint, lam=lam, detector=detector, masks=masks)
    raise unknown("order", name, ORDERS)


def parse_orders(text: str) -> list[str]:
    """'detector,grare' -> ['detector', 'grare'], validated."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise ConfigError(f"no order given; valid choices: {', '.join(ORDERS)}")
    for n in names:
        if n not in ORDERS:
            raise unknown("order", n, ORDERS)
    return names
