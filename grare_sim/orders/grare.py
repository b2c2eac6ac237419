"""``grare``: the GraRe re-ranker from a checkpoint, z-score fused with the detector confidence.

Its object masks come from the own RGB-D segmenter by default (``masks="own"``), or from the
simulator's segmentation (``masks="truth"``: privileged, an upper bound).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from grare_sim.detectors.common import DEFAULT_DETECTOR
from grare_sim.errors import CheckpointError, unknown
from grare_sim.orders.base import BaseOrder
from grare_sim.perception import DEFAULT_MASKS
from grare_sim.rerank.fusion import DEFAULT_LAM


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


def weights_fingerprint(model) -> str:
    """12 hex digits of SHA-1 over the model's parameters and buffers (names, shapes, values): the same
    for a checkpoint whose stored metadata or card changed, different for any other weights."""
    import hashlib

    h = hashlib.sha1()
    for name, t in sorted(model.state_dict().items()):
        h.update(f"{name}{tuple(t.shape)}{t.dtype}".encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:12]


class GraReOrder(BaseOrder):
    """GraRe quality fused with the detector confidence (paper's score fusion).

    ``score`` includes the object segmentation (as the paper's latency includes
    MobileSAM); ``timings["segment"]`` holds the part of the last call spent in
    the mask provider.
    """

    name = "grare"
    model_card = True  # eval --card writes the measured AP beside ``path``

    def __init__(self, checkpoint=None, lam: float = DEFAULT_LAM, detector: str = DEFAULT_DETECTOR, device: str = "cpu",
                 masks: str = DEFAULT_MASKS):
        from grare_sim.perception import MASK_PROVIDERS, make_mask_provider
        from grare_sim.rerank.checkpoint import default_checkpoint, load_checkpoint

        if masks not in MASK_PROVIDERS:  # before the checkpoint loads
            raise unknown("mask provider", masks, MASK_PROVIDERS)
        if checkpoint is not None and not str(checkpoint).strip():  # not the default: that is left out
            raise CheckpointError(f"the GraRe checkpoint path is empty; name a .pt file, or leave it out for "
                                  f"policies/grare-{detector}.pt")
        self.path = checkpoint if checkpoint is not None else default_checkpoint(detector)
        self.model, self.cfg = load_checkpoint(self.path, device=device)
        self.fingerprint = weights_fingerprint(self.model)
        self.lam = float(lam)
        self.device = device
        self.masks = masks  # object-mask provider: "own" (perception.segmenter) or "truth" (simulator)
        self.privileged = masks == "truth"
        self.mask_provider = make_mask_provider(masks, self.cfg)
        self.timings: dict = {}

    def preflight(self) -> None:
        if not Path(self.path).is_file():
            raise CheckpointError(f"GraRe checkpoint {self.path} is gone since the order was built")

    def score(self, frame, cands, labels=None) -> np.ndarray:
        from grare_sim.rerank.fusion import fuse_scores
        from grare_sim.rerank.predict import predict_quality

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
