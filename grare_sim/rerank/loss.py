"""GraRe's training objective (paper Sec. "Training Objective"): targets from labels and the loss.

L = L_quality + w_coll L_coll + w_empty L_empty + w_obj L_obj on the outputs
of :meth:`grare_sim.rerank.model.GraReModel.forward`.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from grare_sim.rerank.config import GraReConfig

__all__ = ["quality_targets", "targets_from_labels", "permute_targets", "grare_loss", "loss"]


def quality_targets(mu, cfg: GraReConfig) -> torch.Tensor:
    """Quality target per candidate from the minimum friction coefficient mu.

    ``continuous``: g = tau - mu_bar, mu_bar = mu_worst where mu is not
    finite (or <= 0, the GraspNet evaluator's "invalid"), else mu.
    ``binary``: 1.0 where 0 < mu <= binary_tau (success at tau = 0.6), else 0.
    """
    mu = torch.as_tensor(mu, dtype=torch.float32)
    ok = torch.isfinite(mu) & (mu > 0)
    if cfg.target == "binary":
        return (ok & (mu <= cfg.binary_tau + 1e-6)).float()
    return cfg.tau - torch.where(ok, mu, torch.full_like(mu, cfg.mu_worst))


def targets_from_labels(labels, class_of_object=None) -> dict:
    """Loss targets from :class:`grare_sim.types.GraspLabels`.

    Args:
        class_of_object: optional mapping object id -> class index for the
            object head (default: the object id itself); ids it lacks and -1
            become -1 (ignored).

    Returns:
        {'mu' (K,) float32 (inf = failure), 'collision' (K,) bool,
        'empty' (K,) bool, 'object_class' (K,) int64}.
    """
    oid = np.asarray(labels.object_id, dtype=np.int64)
    if class_of_object is not None:
        cls = np.asarray([class_of_object.get(int(o), -1) if o >= 0 else -1 for o in oid], dtype=np.int64)
    else:
        cls = np.where(oid >= 0, oid, -1)
    return {
        "mu": torch.as_tensor(np.asarray(labels.mu, dtype=np.float32)),
        "collision": torch.as_tensor(np.asarray(labels.collision, dtype=bool)),
        "empty": torch.as_tensor(np.asarray(labels.empty, dtype=bool)),
        "object_class": torch.as_tensor(cls),
    }


def permute_targets(mu: np.ndarray, seed: int) -> np.ndarray:
    """"Random Labels" control (Table ablation): one fixed permutation of mu over the training set.

    Apply it once to the whole training set's mu (keeping their marginal
    distribution) when ``cfg.permute_targets``; the auxiliary labels stay
    aligned. Validation labels must stay unpermuted.
    """
    mu = np.asarray(mu)
    return mu[np.random.default_rng(seed).permutation(len(mu))]


def grare_loss(outputs: dict, targets: dict, cfg: GraReConfig) -> tuple[torch.Tensor, dict]:
    """L = L_quality + w_coll L_coll + w_empty L_empty + w_obj L_obj.

    Args:
        outputs: :meth:`GraReModel.forward` output.
        targets: {'mu' (K,), and with auxiliary losses 'collision' (K,),
            'empty' (K,), 'object_class' (K,) int64 with -1 = unknown}
            (see :func:`targets_from_labels`), or a precomputed 'quality'
            target (K,) instead of 'mu'.

    Returns:
        total loss (scalar tensor) and a dict of detached float parts
        ('quality', 'collision', 'empty', 'object', 'total').
    """
    q = outputs["quality"]
    g = targets["quality"].to(q) if "quality" in targets else quality_targets(targets["mu"], cfg).to(q)
    if cfg.target == "binary":
        l_q = F.binary_cross_entropy_with_logits(q, g)
    else:
        l_q = F.smooth_l1_loss(q, g, beta=cfg.smooth_l1_beta)
    total = l_q
    parts = {"quality": float(l_q.detach())}
    if cfg.aux_losses:
        l_c = F.binary_cross_entropy_with_logits(outputs["collision_logit"], targets["collision"].to(q))
        l_e = F.binary_cross_entropy_with_logits(outputs["empty_logit"], targets["empty"].to(q))
        cls = targets["object_class"].long().to(q.device)
        cls = torch.where(outputs["object_valid"] & (cls >= 0) & (cls < cfg.n_object_classes), cls,
                          torch.full_like(cls, -1))
        if bool((cls >= 0).any()):
            l_o = F.cross_entropy(outputs["object_logits"], cls, ignore_index=-1)
        else:
            l_o = outputs["object_logits"].sum() * 0.0
        total = total + cfg.w_coll * l_c + cfg.w_empty * l_e + cfg.w_obj * l_o
        parts.update(collision=float(l_c.detach()), empty=float(l_e.detach()), object=float(l_o.detach()))
    parts["total"] = float(total.detach())
    return total, parts


#: Short alias named in the issue: ``loss(outputs, targets, cfg)``.
loss = grare_loss
