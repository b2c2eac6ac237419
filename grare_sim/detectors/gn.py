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

from .upstream import PublishedNetDetector, PublishedWeights

WEIGHTS = PublishedWeights(
    "gn", {"realsense": "checkpoint-rs.tar", "kinect": "checkpoint-kn.tar"},
    "https://github.com/graspnet/graspnet-baseline (README: pretrained weights)")


class GNDetector(PublishedNetDetector):
    """GraspNet-baseline on the observed cloud (see the module docstring and :class:`PublishedNetDetector`)."""

    name = "gn"
    num_points = 20000  # demo.py --num_point
    weights = WEIGHTS

    def build(self):
        from ..nets.graspnet import GraspNet

        return GraspNet()

    def run(self, net, points):
        from ..nets.graspnet import pred_decode

        return pred_decode(net(points[None]))[0].double().numpy()


def make_gn(**kwargs) -> GNDetector:
    """Registry factory."""
    return GNDetector(**kwargs)
