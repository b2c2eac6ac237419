"""Analytic ground truth (labeler) and ranking metrics (GraspNet AP, DS@K, oracle)."""

from grare_sim.labels.labeler import MU_LEVELS, label_grasps, sample_mesh_surface
from grare_sim.labels.metrics import (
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

__all__ = [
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
