"""``gn`` detector: GraspNet-baseline (Fang et al., CVPR 2020) in pure torch on the published weights.

The network is :mod:`grare_sim.nets.graspnet` (no compiled extension); input,
output mapping, NMS, weights lookup and the strict loader are the common
adapter's (:mod:`grare_sim.detectors.upstream`). Settings as upstream's
demo.py: 20 000 camera-frame points of the workspace crop, 300 views, 12
angles, 4 depths; the decoded grasps go through graspnetAPI's NMS and score
order; widths clipped to the 2F-85's 85 mm.

Weights: ``checkpoint-rs.tar`` (RealSense, the default, which upstream
recommends for transfer) or ``checkpoint-kn.tar`` (Kinect) from
https://github.com/graspnet/graspnet-baseline (README, "pretrained
weights"), put at ``~/.cache/grare-sim/weights/gn/<file>`` or passed as
``checkpoint=PATH``. The published ``model_state_dict`` keys are our module
names, so the conversion is the identity, checked strictly.
"""

from __future__ import annotations

import os

import numpy as np

from .upstream import PublishedWeights, UpstreamDetector, load_into, load_published, resolve_checkpoint

WEIGHTS = PublishedWeights(
    "gn", {"realsense": "checkpoint-rs.tar", "kinect": "checkpoint-kn.tar"},
    "https://github.com/graspnet/graspnet-baseline (README: pretrained weights)")

_MODELS: dict = {}


def load_gn(path) -> "object":
    """GraspNet with the published weights at ``path`` in eval mode (cached per file and mtime)."""
    from ..nets.graspnet import GraspNet

    key = (os.path.realpath(path), os.path.getmtime(path))
    if key not in _MODELS:
        net = GraspNet()
        load_into(net, load_published(path), what=f"GraspNet checkpoint {path}")
        _MODELS.clear()  # one model at a time: ~4 MB, but keep memory flat across files
        _MODELS[key] = net.eval()
    return _MODELS[key]


class GNDetector(UpstreamDetector):
    """GraspNet-baseline on the observed cloud (see the module docstring).

    Args:
        seed, max_candidates, nms, min_range, max_range: see :class:`UpstreamDetector`.
        checkpoint: published checkpoint file (default: the weights folder).
        camera: which published file, ``realsense`` or ``kinect``.
        threads: torch CPU threads while predicting (None: torch's default).
    """

    name = "gn"
    num_points = 20000  # demo.py --num_point

    def __init__(self, seed: int = 0, max_candidates: int = 300, *, checkpoint: str | None = None,
                 camera: str = "realsense", threads: int | None = None, **kwargs):
        super().__init__(seed, max_candidates, **kwargs)
        self.checkpoint = str(resolve_checkpoint(WEIGHTS, checkpoint, camera))
        self.threads = threads
        self.net = load_gn(self.checkpoint)

    def predict(self, points: np.ndarray) -> np.ndarray:
        import torch

        from ..nets.graspnet import pred_decode

        prev = torch.get_num_threads()
        if self.threads:
            torch.set_num_threads(int(self.threads))
        try:
            with torch.no_grad():
                out = pred_decode(self.net(torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32))[None]))
        finally:
            torch.set_num_threads(prev)
        return out[0].double().numpy()


def make_gn(**kwargs) -> GNDetector:
    """Registry factory."""
    return GNDetector(**kwargs)
