"""Analytic ground truth (labeler) and ranking metrics (GraspNet AP, DS@K, oracle)."""

from grare_sim.labels.labeler import label_grasps
from grare_sim.labels.offline_metrics import (
    MU_LEVELS,
    ap_summary,
    average_ap,
    discounted_success_at_k,
    gap_closed,
    grasp_nms,
    graspnet_ap_frame,
    oracle_scores,
    random_scores,
    success_in_order,
    top1_transitions,
    topk_frame_success,
)
from grare_sim.labels.surface import sample_mesh_surface

#: Label modes: ``graspnet`` (the official evaluator's model, :mod:`grare_sim.labels.graspnet`) and
#: ``pad`` (the 2F-85's pads, palm and camera, :mod:`grare_sim.labels.labeler`).
LABEL_MODES = ("graspnet", "pad")


def check_label_mode(mode: str) -> str:
    """``mode`` if it is a label mode, else one ConfigError line naming the valid ones."""
    from grare_sim.errors import unknown

    if mode not in LABEL_MODES:
        raise unknown("label mode", mode, LABEL_MODES)
    return mode


__all__ = [
    "LABEL_MODES",
    "check_label_mode",
    "MU_LEVELS",
    "label_grasps",
    "sample_mesh_surface",
    "ap_summary",
    "average_ap",
    "discounted_success_at_k",
    "gap_closed",
    "grasp_nms",
    "graspnet_ap_frame",
    "oracle_scores",
    "random_scores",
    "success_in_order",
    "top1_transitions",
    "topk_frame_success",
]
