"""Common adapter for the GraspNet-family detectors ported from their upstream code (gn, sbg, eg).

Each ported detector is a :class:`UpstreamDetector` subclass that only turns a
sampled camera-frame cloud into upstream's grasp array; everything around the
network is shared: the input and output in :mod:`grare_sim.detectors.upstream_io`,
the weights in :mod:`grare_sim.detectors.upstream_weights`, the two base classes
here (which re-exports those modules' names for the ports):

* **Input, as upstream's demo prepares it** (graspnet-baseline ``demo.py``):
  the camera-frame cloud of the valid depth pixels inside the workspace crop
  (``frame.meta["workspace"]``, the bin interior, which stands in for the
  demo's ``workspace_mask.png``), then ``num_points`` of them drawn without
  replacement, or all of them plus draws with replacement when there are
  fewer (:func:`upstream_cloud`). The draw is seeded from the detector seed
  and the frame's depth bytes (:func:`sampling_rng`). Sparse-voxel models
  (EG) quantise with :func:`voxel_coords`.
* **Output** (:func:`candidates_from_grasp_array`): upstream's (K, 17)
  GraspGroup array (score, width, height, depth, rotation row-major,
  translation, object id; graspnetAPI's layout) to :class:`GraspCandidates`.
  The GraspNet grasp frame *is* our grasp frame (see :mod:`grare_sim.types`:
  x approach, y closing, fingertips at ``t + depth * x``, where the 2F-85 TCP
  goes), so rotation, translation and depth carry over unchanged; widths are
  clipped to the 2F-85's 85 mm stroke (GraspNet allows 0.1 m). Then
  graspnetAPI's ``GraspGroup.nms()`` as the demo applies it (3 cm, 30 deg,
  :func:`grare_sim.metrics.offline.grasp_nms`, the exact grasp_nms semantics),
  ``sort_by_score()``, the first ``max_candidates``; the detector rank is that
  order.
* **Weights as published** (:func:`resolve_checkpoint`): ``checkpoint=PATH``
  (``--detector-kwargs checkpoint=PATH``), else
  ``<cache>/weights/<detector>/<file>`` (:func:`weights_dir`,
  ``~/.cache/grare-sim/weights/gn/checkpoint-rs.tar`` unless
  ``GRARE_SIM_CACHE`` / ``XDG_CACHE_HOME`` say otherwise; one folder per
  detector because GN and SBG publish files of the same names). Nothing is
  downloaded; a missing file is one line naming the file, its page and where
  to put it.
* **State-dict conversion** (:func:`convert_state_dict`,
  :func:`load_published`): every published tensor is renamed / re-laid onto
  exactly one tensor of our module, every tensor of our module is filled,
  shapes match, else one :class:`CheckpointError` listing the first
  offenders. Never ``strict=False``.

* **Collision filter, as the demo** (:func:`collision_mask`): before NMS,
  upstream's ``ModelFreeCollisionDetector`` (collision_detector.py) on the
  whole crop cloud voxelised at 1 cm, approach distance 5 cm, threshold
  0.01 (demo.py defaults); ``collision_thresh=0`` turns it off.
"""

from __future__ import annotations

import os
from abc import ABCMeta, abstractmethod

import numpy as np

from ..errors import ConfigError, DetectorError
from ..types import GraspCandidates, RGBDFrame
from .common import DEFAULT_MAX_CANDIDATES
from .upstream_io import (COLLISION_THRESH, MAX_CANDIDATES_LIMIT, MIN_POINTS, candidates_from_grasp_array,
                          collision_mask, crop_cloud, sample_points, sampling_rng)
from .upstream_weights import (PublishedWeights, load_into,
                               load_published, resolve_checkpoint)


# --------------------------------------------------------------------------
# detector base
# --------------------------------------------------------------------------
class UpstreamDetector:
    """Base of the ported detectors: frame -> upstream input -> ``predict`` -> candidates.

    Subclasses set ``name`` and ``num_points`` (upstream's point count) and
    implement :meth:`predict`.

    Args:
        seed: base seed of the per-frame point draw.
        max_candidates: most candidates returned after NMS (1..1024).
        nms: apply graspnetAPI's NMS as the demo does.
        collision_thresh: the demo's model-free collision filter threshold
            (0.01); 0 turns the filter off.
        min_range, max_range: camera-range window of the input cloud [m].
    """

    name = "upstream"
    num_points = 20000

    def __init__(self, seed: int = 0, max_candidates: int = DEFAULT_MAX_CANDIDATES, *, nms: bool = True,
                 collision_thresh: float = COLLISION_THRESH, min_range: float = 0.1, max_range: float = 1.5):
        if not (1 <= int(max_candidates) <= MAX_CANDIDATES_LIMIT):
            raise ConfigError(f"max_candidates must be in [1, {MAX_CANDIDATES_LIMIT}], got {max_candidates!r}")
        if not (0.0 <= float(min_range) < float(max_range)):
            raise ConfigError(f"need 0 <= min_range < max_range, got {min_range!r}, {max_range!r}")
        self.seed = int(seed)
        self.max_candidates = int(max_candidates)
        self.nms = bool(nms)
        if not (np.isfinite(float(collision_thresh)) and float(collision_thresh) >= 0.0):
            raise ConfigError(f"collision_thresh must be a number >= 0 (0 = off), got {collision_thresh!r}")
        self.collision_thresh = float(collision_thresh)
        self.min_range = float(min_range)
        self.max_range = float(max_range)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(seed={self.seed}, max_candidates={self.max_candidates})"

    def predict(self, points: np.ndarray) -> np.ndarray:
        """Upstream's (K, 17) grasp array for a (num_points, 3) float32 camera-frame cloud.

        The one hook a port fills (gn, sbg, eg do, through :class:`PublishedNetDetector`).
        """
        raise DetectorError(f"{type(self).__name__} defines no predict(): a port implements it")

    def detect(self, frame: RGBDFrame) -> GraspCandidates:
        """Candidates in the camera frame, in NMS / score order (detector rank 0 first)."""
        crop = crop_cloud(frame, self.min_range, self.max_range)
        if len(crop) < MIN_POINTS:
            return GraspCandidates.empty()
        pts = sample_points(crop, self.num_points, sampling_rng(self.seed, frame)).astype(np.float32)
        arr = self.predict(pts)
        if self.collision_thresh > 0 and len(arr):
            arr = arr[~collision_mask(crop, arr, collision_thresh=self.collision_thresh)]
        return candidates_from_grasp_array(arr, self.max_candidates, nms=self.nms)


_NETS: dict = {}


class PublishedNetDetector(UpstreamDetector, metaclass=ABCMeta):
    """A ported network on its published weights: checkpoint lookup, one cached model, torch threads.

    Subclasses set ``name``, ``num_points`` and ``weights`` (:class:`PublishedWeights`) and
    implement :meth:`build` (the untrained network), :meth:`load` (fill it, strictly) and
    :meth:`run` (network + upstream decode -> the (K, 17) grasp array).

    Args:
        seed, max_candidates, nms, collision_thresh, min_range, max_range: see :class:`UpstreamDetector`.
        checkpoint: the weights file (default: the weights folder, :func:`weights_dir`).
        camera: which published file, ``realsense`` or ``kinect``.
        threads: torch CPU threads while predicting (None: torch's default; 1 on a busy machine,
            where a second thread that cannot get a core spins).
    """

    weights: PublishedWeights

    def __init__(self, seed: int = 0, max_candidates: int = DEFAULT_MAX_CANDIDATES, *,
                 checkpoint: str | os.PathLike | None = None,
                 camera: str = "realsense", threads: int | None = None, **kwargs):
        super().__init__(seed, max_candidates, **kwargs)
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
            raise ConfigError(f"threads must be a positive integer, got {threads!r}")
        self.threads = threads
        self.checkpoint = str(resolve_checkpoint(self.weights, checkpoint, camera))
        key = (type(self).__name__, os.path.realpath(self.checkpoint), os.path.getmtime(self.checkpoint))
        if key not in _NETS:
            net = self.build()
            self.load(net, self.checkpoint)
            for k in [k for k in _NETS if k[0] == key[0]]:  # one model per detector: memory stays flat
                del _NETS[k]
            _NETS[key] = net.eval()
        self.net = _NETS[key]

    @abstractmethod
    def build(self):
        """The untrained network (an ``nn.Module`` with the published state-dict names)."""

    def load(self, net, path) -> None:
        """Fill ``net`` from the published file at ``path`` (every tensor consumed, every parameter filled)."""
        load_into(net, load_published(path), what=f"{self.name} checkpoint {path}")

    @abstractmethod
    def run(self, net, points):
        """(K, 17) grasp array for a (num_points, 3) float32 tensor."""

    def predict(self, points: np.ndarray) -> np.ndarray:
        import torch

        prev = torch.get_num_threads()
        if self.threads:
            torch.set_num_threads(int(self.threads))
        try:
            with torch.no_grad():
                out = self.run(self.net, torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32)))
        finally:
            torch.set_num_threads(prev)
        return np.asarray(out, dtype=np.float64)
