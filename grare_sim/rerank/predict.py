"""GraRe inference on one frame: features, then the model's quality per candidate."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # torch stays unimported until a model is used
    from grare_sim.rerank.config import GraReConfig
    from grare_sim.perception.masks import MaskProvider
    from grare_sim.rerank.model import GraReModel
    from grare_sim.types import GraspCandidates, RGBDFrame

__all__ = ["predict_quality"]


def predict_quality(model: GraReModel, cfg: GraReConfig, frame: RGBDFrame, cands: GraspCandidates,
                    device: str = "cpu", mask_provider: MaskProvider | None = None) -> np.ndarray:
    """(K,) float64 predicted quality g^ of ``cands`` on ``frame`` (an empty set gives an empty array).

    Args:
        model: a :class:`~grare_sim.rerank.model.GraReModel` (e.g. from ``load_checkpoint``).
        cfg: its :class:`~grare_sim.rerank.config.GraReConfig` (``model.cfg``).
        device: where the model runs; ``model.predict`` moves the features to the model's device.
        mask_provider: the MobileSAM seam (:class:`~grare_sim.perception.masks.MaskProvider`); default the
            frame's segmentation.
    """
    from grare_sim.rerank.features import build_features

    if len(cands) == 0:
        return np.zeros(0, dtype=np.float64)
    if next(model.parameters()).device.type != str(device).split(":")[0]:
        model = model.to(device)
    return model.predict(build_features(frame, cands, cfg, mask_provider))
