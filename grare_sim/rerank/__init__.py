"""GraRe grasp re-ranking: config, features, model, loss and score fusion.

Typical inference::

    from grare_sim.rerank import GraReConfig, GraReModel, build_features, rerank_order
    cfg = GraReConfig()
    model = GraReModel(cfg)                       # or GraReModel.from_checkpoint_dict(torch.load(...))
    feats = build_features(frame, cands, cfg)     # default mask provider: frame.segmentation
    quality = model.predict(feats)                # (K,)
    order = rerank_order(cands.scores, quality, cfg.lam)   # row indices, tried first = first

Training (see the module docstrings): store :class:`FrameInputs` per frame
(:func:`prepare_frame`), rebuild features with :func:`features_from_inputs`,
join frames with :func:`collate_features`, targets from
:func:`targets_from_labels`, objective :func:`grare_loss`.

torch is imported by the model and feature-tensor functions only;
``grare_sim.rerank.fusion`` and ``grare_sim.rerank.config`` are numpy-only.
"""

from grare_sim.rerank.config import GraReConfig
from grare_sim.rerank.fusion import fuse_scores, rerank_order, rerank_ranks, zscore

_LAZY = {
    # features (numpy + scipy; tensors built lazily)
    "FrameInputs": "features", "MaskProvider": "features", "SegmentationMaskProvider": "features",
    "build_features": "features", "build_features_from_points": "features", "prepare_frame": "features",
    "prepare_from_points": "features", "features_from_inputs": "features", "collate_features": "features", "subset_features": "features",
    "candidate_vectors": "features", "local_shells": "features", "object_patches": "features",
    "FEATURE_KEYS": "features",
    # model (torch)
    "GraReModel": "model", "count_parameters": "model", "parameter_report": "model", "grare_loss": "model",
    "loss": "model", "quality_targets": "model", "targets_from_labels": "model", "permute_targets": "model",
    "PAPER_PARAMETERS": "model",
}

__all__ = ["GraReConfig", "fuse_scores", "rerank_order", "rerank_ranks", "zscore", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"grare_sim.rerank.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'grare_sim.rerank' has no attribute {name!r}")
