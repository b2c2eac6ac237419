"""``eg`` detector: EconomicGrasp on the CPU (pure torch, :mod:`grare_sim.nets.economicgrasp`).

Weights as published on EconomicGrasp's release page
(``economicgrasp_realsense.tar`` / ``economicgrasp_kinect.tar``, the
``model_state_dict`` inside loaded by name; files from before July 2024 name
the view head ``rotation``, both load). Nothing is downloaded: pass
``checkpoint=PATH`` or put the file in the weights folder under the user cache
(:func:`grare_sim.detectors.upstream_weights.weights_dir`; the missing-file error
names the exact path).

Speed: about 1.0 s of CPU per frame on one core at 20 000 points
(``benchmarks/parity_eg.py latency``). On a machine whose cores are already
busy, pass ``threads=1`` (or set ``OMP_WAIT_POLICY=PASSIVE``): a second torch
thread that cannot get a core spins and made a frame five times slower here.

Input and output go through :class:`~grare_sim.detectors.upstream.UpstreamDetector`:
20 000 camera-frame points of the workspace crop (upstream's
``--num_point``), 5 mm voxels inside the network, upstream's ``pred_decode``
array (1024 grasps), then graspnetAPI-style NMS and the 2F-85 width clip.
"""

from __future__ import annotations

import numpy as np

from . import upstream as U
from . import upstream_weights as W

WEIGHTS = W.PublishedWeights(
    detector="eg",
    files={"realsense": "economicgrasp_realsense.tar", "kinect": "economicgrasp_kinect.tar"},
    page="https://github.com/iSEE-Laboratory/EconomicGrasp/releases/tag/v1",
)


def load_checkpoint(model, path) -> None:
    """Fill ``model`` (an :class:`EconomicGrasp`) from an official checkpoint file, strictly."""
    from ..nets.economicgrasp import official_rename

    W.load_into(model, W.load_published(path), rename=official_rename, what=f"EconomicGrasp checkpoint {path}")


class EGDetector(U.PublishedNetDetector):
    """EconomicGrasp with published (or user-trained) weights (see :class:`PublishedNetDetector`)."""

    name = "eg"
    num_points = 20000  # upstream utils/arguments.py --num_point
    weights = WEIGHTS

    def build(self):
        from ..nets.economicgrasp import EconomicGrasp

        return EconomicGrasp()

    def load(self, net, path) -> None:
        load_checkpoint(net, path)

    def run(self, net, points):
        from ..nets.economicgrasp import decode

        end = net(points)
        if end is None:  # no graspable point: no grasps
            return np.zeros((0, 17), dtype=np.float32)
        return decode(end)


def make_eg(**kwargs) -> EGDetector:
    """Registry factory (``make_detector("eg", checkpoint=...)``)."""
    return EGDetector(**kwargs)
