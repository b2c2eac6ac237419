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

from .upstream import PublishedNetDetector, PublishedWeights

WEIGHTS = PublishedWeights(
    "sbg", {"realsense": "checkpoint-rs.tar", "kinect": "checkpoint-kn.tar"},
    "https://github.com/mahaoxiang822/Scale-Balanced-Grasp (README: Test, Google Drive folder)")


class SBGDetector(PublishedNetDetector):
    """Scale-Balanced-Grasp on the observed cloud (see the module docstring and :class:`PublishedNetDetector`)."""

    name = "sbg"
    num_points = 20000  # test.py --num_point
    weights = WEIGHTS

    def build(self):
        from ..nets.sbg import SBG

        return SBG()

    def run(self, net, points):
        from ..nets.sbg import pred_decode

        return pred_decode(net(points[None]))[0].double().numpy()


def make_sbg(**kwargs) -> SBGDetector:
    """Registry factory."""
    return SBGDetector(**kwargs)
