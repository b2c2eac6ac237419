"""``eg`` detector: EconomicGrasp on the CPU (pure torch, :mod:`grare_sim.nets.economicgrasp`).

Weights as published on EconomicGrasp's release page
(``economicgrasp_realsense.tar`` / ``economicgrasp_kinect.tar``, the
``model_state_dict`` inside loaded by name; files from before July 2024 name
the view head ``rotation``, both load). Nothing is downloaded: pass
``checkpoint=PATH`` or put the file in the weights folder under the user cache
(:func:`grare_sim.detectors.upstream.weights_dir`; the missing-file error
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

from ..errors import ConfigError
from . import upstream as U

WEIGHTS = U.PublishedWeights(
    detector="eg",
    files={"realsense": "economicgrasp_realsense.tar", "kinect": "economicgrasp_kinect.tar"},
    page="https://github.com/iSEE-Laboratory/EconomicGrasp/releases/tag/v1",
)


def load_checkpoint(model, path) -> None:
    """Fill ``model`` (an :class:`EconomicGrasp`) from an official checkpoint file, strictly."""
    from ..nets.economicgrasp import official_rename

    U.load_into(model, U.load_published(path), rename=official_rename, what=f"EconomicGrasp checkpoint {path}")


class EGDetector(U.UpstreamDetector):
    """EconomicGrasp with published (or user-trained) weights.

    Args:
        checkpoint: the weights file; default ``<cache>/weights/<variant file>``.
        variant: ``realsense`` or ``kinect`` (which published file is looked up).
        threads: torch CPU threads for the forward pass (None: torch's default).
        seed, max_candidates, nms, min_range, max_range: see ``UpstreamDetector``.
    """

    name = "eg"
    num_points = 20000  # upstream utils/arguments.py --num_point

    def __init__(self, checkpoint=None, variant: str = "realsense", threads: int | None = None, **kwargs):
        super().__init__(**kwargs)
        import torch

        from ..nets.economicgrasp import EconomicGrasp

        if threads is not None and (not isinstance(threads, int) or threads < 1):
            raise ConfigError(f"threads must be a positive integer, got {threads!r}")
        self.threads = threads
        self.checkpoint = U.resolve_checkpoint(WEIGHTS, checkpoint, variant)
        self.model = EconomicGrasp().eval()
        load_checkpoint(self.model, self.checkpoint)
        self._torch = torch

    def predict(self, points: np.ndarray) -> np.ndarray:
        from ..nets.economicgrasp import decode

        torch = self._torch
        prev = torch.get_num_threads()
        if self.threads is not None:
            torch.set_num_threads(self.threads)
        try:
            with torch.no_grad():
                end = self.model(torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32)))
        finally:
            torch.set_num_threads(prev)
        if end is None:  # no graspable point: no grasps
            return np.zeros((0, 17), dtype=np.float32)
        return decode(end)


def make_eg(**kwargs) -> EGDetector:
    """Registry factory (``make_detector("eg", checkpoint=...)``)."""
    return EGDetector(**kwargs)
