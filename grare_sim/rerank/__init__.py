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

Modules by concern: ``config`` (GraReConfig), ``inputs`` (the stored per-frame inputs), ``features`` (the feature
maths), ``batching``, ``model``, ``loss`` (the objective), ``fusion``, ``recipes`` (training schedules),
``train``, ``checkpoint`` (files and model cards), ``predict``, ``dataset``,
``commands`` (the CLI's dataset / train commands). Point-cloud operations live
in :mod:`grare_sim.geometry`, the mask-provider interface in :mod:`grare_sim.perception.masks`.

torch is imported by the model and feature-tensor functions only;
``grare_sim.rerank.fusion`` and ``grare_sim.rerank.config`` are numpy-only.
"""

from grare_sim.rerank.config import GraReConfig
from grare_sim.rerank.fusion import fuse_scores, rerank_order, rerank_ranks, zscore

_LAZY = {
    # stored inputs, features, batching (numpy + scipy; tensors built lazily)
    "FrameInputs": "inputs", "prepare_frame": "inputs", "prepare_from_points": "inputs",
    "build_features": "features", "build_features_from_points": "features", "features_from_inputs": "features",
    "candidate_vectors": "features", "local_shells": "features", "object_patches": "features",
    "collate_features": "batching", "subset_features": "batching", "FEATURE_KEYS": "batching",
    # recipes, model (torch)
    "TrainRecipe": "recipes", "RECIPES": "recipes",
    "GraReModel": "model", "count_parameters": "model", "parameter_report": "model", "PAPER_PARAMETERS": "model",
    "grare_loss": "loss", "loss": "loss", "quality_targets": "loss", "targets_from_labels": "loss",
    "permute_targets": "loss",
}

__all__ = ["GraReConfig", "fuse_scores", "rerank_order", "rerank_ranks", "zscore", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"grare_sim.rerank.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'grare_sim.rerank' has no attribute {name!r}")
