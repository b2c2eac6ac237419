"""Analytic ground truth: the pad labeler and the official evaluator's model (metrics: :mod:`grare_sim.metrics`)."""

from grare_sim.labels.labeler import label_grasps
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


__all__ = ["LABEL_MODES", "check_label_mode", "label_grasps", "sample_mesh_surface"]
