"""``sbg`` detector: Scale-Balanced-Grasp (Ma et al., CoRL 2022) in pure torch on the published weights.

The network is :mod:`grare_sim.nets.sbg` (``GraspNet_MSCQ`` as upstream's
test.py builds it; object-balanced sampling, which needs a separate
segmentation network, is off as in test.py's default); input, output
mapping, NMS, weights lookup and the strict loader are the common adapter's
(:mod:`grare_sim.detectors.upstream`): 20 000 camera-frame points of the
workspace crop (test.py ``--num_point``), graspnetAPI's NMS and score order,
widths clipped to the 2F-85's 85 mm.

Weights: ``checkpoint-rs.tar`` (RealSense, default) or ``checkpoint-kn.tar``
(Kinect) from the Google Drive folder linked in
https://github.com/mahaoxiang822/Scale-Balanced-Grasp (README: Test), put at
``~/.cache/grare-sim/weights/sbg/<file>`` (not gn/: the names are the same)
or passed as ``checkpoint=PATH``. The published keys are our module names;
the conversion is the identity, checked strictly.
"""

from __future__ import annotations

import os

import numpy as np

from .upstream import PublishedWeights, UpstreamDetector, load_into, load_published, resolve_checkpoint

WEIGHTS = PublishedWeights(
    "sbg", {"realsense": "checkpoint-rs.tar", "kinect": "checkpoint-kn.tar"},
    "https://github.com/mahaoxiang822/Scale-Balanced-Grasp (README: Test, Google Drive folder)")

_MODELS: dict = {}


def load_sbg(path):
    """SBG with the published weights at ``path`` in eval mode (cached per file and mtime)."""
    from ..nets.sbg import SBG

    key = (os.path.realpath(path), os.path.getmtime(path))
    if key not in _MODELS:
        net = SBG()
        load_into(net, load_published(path), what=f"Scale-Balanced-Grasp checkpoint {path}")
        _MODELS.clear()
        _MODELS[key] = net.eval()
    return _MODELS[key]


class SBGDetector(UpstreamDetector):
    """Scale-Balanced-Grasp on the observed cloud (see the module docstring).

    Args:
        seed, max_candidates, nms, min_range, max_range: see :class:`UpstreamDetector`.
        checkpoint: published checkpoint file (default: the weights folder).
        camera: which published file, ``realsense`` or ``kinect``.
        threads: torch CPU threads while predicting (None: torch's default).
    """

    name = "sbg"
    num_points = 20000  # test.py --num_point

    def __init__(self, seed: int = 0, max_candidates: int = 300, *, checkpoint: str | None = None,
                 camera: str = "realsense", threads: int | None = None, **kwargs):
        super().__init__(seed, max_candidates, **kwargs)
        self.checkpoint = str(resolve_checkpoint(WEIGHTS, checkpoint, camera))
        self.threads = threads
        self.net = load_sbg(self.checkpoint)

    def predict(self, points: np.ndarray) -> np.ndarray:
        import torch

        from ..nets.sbg import pred_decode

        prev = torch.get_num_threads()
        if self.threads:
            torch.set_num_threads(int(self.threads))
        try:
            with torch.no_grad():
                out = pred_decode(self.net(torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32))[None]))
        finally:
            torch.set_num_threads(prev)
        return out[0].double().numpy()


def make_sbg(**kwargs) -> SBGDetector:
    """Registry factory."""
    return SBGDetector(**kwargs)
