"""Common adapter for the GraspNet-family detectors ported from their upstream code (gn, sbg, eg).

Each ported detector is a :class:`UpstreamDetector` subclass that only turns a
sampled camera-frame cloud into upstream's grasp array; everything around the
network lives here, shared:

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
  :func:`grare_sim.labels.offline_metrics.grasp_nms`, the exact grasp_nms semantics),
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
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from ..robots import robotiq_2f85 as G
from ..errors import CheckpointError, ConfigError, DetectorError
from ..labels.offline_metrics import grasp_nms
from ..paths import cache_dir
from ..types import GRASPNET_COLUMNS, GraspCandidates, RGBDFrame
from ..geometry.pointcloud import voxel_down_sample_open3d as voxel_down_sample, workspace_mask
from .common import depth_hash

#: graspnetAPI GraspGroup.nms() defaults (translation_thresh=0.03, rotation_thresh=30 deg).
NMS_TRANS = 0.03
NMS_ROT_DEG = 30.0
#: demo.py --collision_thresh / --voxel_size and its detect(approach_dist=0.05).
COLLISION_THRESH = 0.01
COLLISION_VOXEL = 0.01
APPROACH_DIST = 0.05
#: ModelFreeCollisionDetector's fixed finger (collision_detector.py) [m].
FINGER_WIDTH = 0.01
FINGER_LENGTH = 0.06
#: Most candidates a detector may return (GN/SBG decode 1024 seeds per frame).
MAX_CANDIDATES_LIMIT = 1024
#: Fewer valid points than this in the crop: no candidates (the network needs a scene).
MIN_POINTS = 256
#: Sub-folder of the user cache holding the published weight files.
WEIGHTS_SUBDIR = "weights"


# --------------------------------------------------------------------------
# weights
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class PublishedWeights:
    """Where a detector's published weights come from.

    Attributes:
        detector: registry name (``"gn"``).
        files: variant -> published file name (``{"realsense": "checkpoint-rs.tar", ...}``).
        page: the page the files are linked from.
    """

    detector: str
    files: Mapping[str, str]
    page: str


def weights_dir(detector: str | None = None) -> Path:
    """The documented weights folder ``<user cache>/weights[/<detector>]`` (not created here)."""
    base = cache_dir() / WEIGHTS_SUBDIR
    return base / detector if detector else base


def resolve_checkpoint(weights: PublishedWeights, checkpoint: str | os.PathLike | None = None,
                       variant: str = "realsense") -> Path:
    """The checkpoint file to load: ``checkpoint`` if given, else ``weights_dir(detector) / file``.

    Raises:
        ConfigError: unknown ``variant`` (lists the valid ones).
        DetectorError: the file does not exist (one line: file, page, where to put it).
    """
    if variant not in weights.files:
        raise ConfigError(f"unknown {weights.detector} weights variant {variant!r}; valid choices: "
                          f"{', '.join(sorted(weights.files))}")
    fname = weights.files[variant]
    if checkpoint is not None:
        path = Path(checkpoint).expanduser()
        if not path.is_file():
            raise DetectorError(f"detector {weights.detector!r}: checkpoint {str(path)!r} does not exist (the "
                                f"published file is {fname}, from {weights.page})")
        return path
    path = weights_dir(weights.detector) / fname
    if not path.is_file():
        raise DetectorError(f"detector {weights.detector!r} needs its published weights {fname} (from "
                            f"{weights.page}); put it at {path} or pass --detector-kwargs checkpoint=PATH")
    return path


def load_published(path: str | os.PathLike, key: str = "model_state_dict") -> dict:
    """The state dict inside a published checkpoint (``{key: state_dict, ...}`` or a bare state dict).

    Loaded with ``weights_only=True`` on the CPU; a ``module.`` prefix (DataParallel) is stripped.

    Raises:
        CheckpointError: not a torch file, or no state dict inside.
    """
    import torch

    try:
        obj = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(f"{path} is corrupt or not a torch checkpoint file ({type(exc).__name__})") from exc
    state = obj.get(key, obj) if isinstance(obj, dict) else None
    if not isinstance(state, dict) or not state or not all(torch.is_tensor(v) for v in state.values()):
        found = sorted(map(str, obj))[:8] if isinstance(obj, dict) else type(obj).__name__
        raise CheckpointError(f"{path} holds no state dict under {key!r} (found: {found})")
    if all(k.startswith("module.") for k in state):
        state = {k[len("module."):]: v for k, v in state.items()}
    return state


Rename = Callable[[str], "str | None"]
Relayout = Callable[[str, "object", tuple], "object"]


def convert_state_dict(source: Mapping, target: Mapping, rename: Rename | Mapping[str, str] | None = None,
                       relayout: Relayout | None = None, what: str = "checkpoint") -> dict:
    """Map a published state dict onto ``target`` (our module's ``state_dict()``), strictly.

    Args:
        source: published name -> tensor.
        target: our name -> tensor (only names and shapes are read).
        rename: published name -> our name (a callable returning None for "no
            target", or a mapping; missing names map to themselves).
        relayout: ``(our name, tensor, target shape) -> tensor`` (e.g. a
            transpose or a squeeze); default: unchanged.
        what: how the error names the source.

    Returns:
        our name -> tensor, exactly the keys of ``target``, shapes equal.

    Raises:
        CheckpointError: a source tensor maps to no target, two map to one,
            a shape differs after relayout, or a target stays empty; the
            message lists the first five offenders of each kind.
    """
    if rename is None:
        fn = lambda k: k  # noqa: E731
    elif callable(rename):
        fn = rename
    else:
        fn = lambda k: rename.get(k, k)  # noqa: E731
    out: dict = {}
    unused, doubled, shapes = [], [], []
    for key, tensor in source.items():
        name = fn(key)
        if name is None or name not in target:
            unused.append(key if name is None or name == key else f"{key}->{name}")
            continue
        if name in out:
            doubled.append(f"{key}->{name}")
            continue
        want = tuple(target[name].shape)
        value = relayout(name, tensor, want) if relayout is not None else tensor
        if tuple(value.shape) != want:
            shapes.append(f"{key} {tuple(tensor.shape)} vs {name} {want}")
            continue
        out[name] = value.to(dtype=target[name].dtype)
    missing = [k for k in target if k not in out]
    problems = []
    for label, items in (("unused source tensors", unused), ("mapped twice", doubled),
                         ("shape mismatches", shapes), ("unfilled targets", missing)):
        if items:
            more = f" (+{len(items) - 5} more)" if len(items) > 5 else ""
            problems.append(f"{len(items)} {label}: {', '.join(items[:5])}{more}")
    if problems:
        raise CheckpointError(f"{what} does not match the model layout: " + "; ".join(problems))
    return out


def random_state_dict(layout: Mapping[str, tuple], seed: int = 0) -> dict:
    """Seeded random tensors in a published layout (name -> shape), for parity tests and smoke runs.

    Same seed, same tensors (one ``torch.Generator``, names in the given
    order). Scaled so activations stay O(1) through deep stacks: weights
    ``N(0, 1/fan_in)``, biases ``0.1 N(0, 1)``; BatchNorm ``weight`` and
    ``running_var`` in [0.5, 1.5], ``running_mean`` ``0.1 N(0, 1)``,
    ``num_batches_tracked`` 0. A name is a BatchNorm's when a
    ``running_mean`` sits beside it.
    """
    import torch

    g = torch.Generator().manual_seed(int(seed))
    bn_prefixes = {k[: -len("running_mean")] for k in layout if k.endswith("running_mean")}
    out = {}
    for name, shape in layout.items():
        shape = tuple(int(s) for s in shape)
        prefix, leaf = name.rsplit(".", 1) if "." in name else ("", name)
        prefix = prefix + "." if prefix else ""
        if leaf == "num_batches_tracked":
            out[name] = torch.zeros(shape, dtype=torch.int64)
        elif prefix in bn_prefixes and leaf in ("weight", "running_var"):
            out[name] = 0.5 + torch.rand(shape, generator=g)
        elif prefix in bn_prefixes or leaf == "bias" or len(shape) < 2:
            out[name] = 0.1 * torch.randn(shape, generator=g)
        else:
            fan_in = max(1, int(np.prod(shape)) // shape[0])
            out[name] = torch.randn(shape, generator=g) / float(np.sqrt(fan_in))
    return out


def load_into(model, source: Mapping, rename=None, relayout=None, what: str = "checkpoint"):
    """:func:`convert_state_dict` then ``model.load_state_dict(..., strict=True)``; returns ``model``."""
    model.load_state_dict(convert_state_dict(source, model.state_dict(), rename, relayout, what), strict=True)
    return model


# --------------------------------------------------------------------------
# input
# --------------------------------------------------------------------------
def sampling_rng(seed: int, frame: RGBDFrame) -> np.random.Generator:
    """The per-frame Generator: the detector seed and a hash of the depth bytes (as cgn / antipodal)."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, depth_hash(frame.depth)])


def crop_cloud(frame: RGBDFrame, min_range: float = 0.1, max_range: float = 1.5) -> np.ndarray:
    """Camera-frame points of the valid depth pixels inside the workspace crop, pixel order (M, 3)."""
    pts, _ = frame.point_cloud(stride=1, max_depth=max_range)
    pts = pts[pts[:, 2] >= min_range]
    return pts[workspace_mask(frame, pts)]


def sample_points(points: np.ndarray, num_points: int, rng: np.random.Generator) -> np.ndarray:
    """Upstream's draw (demo.py): ``num_points`` indices without replacement, or all + the rest with replacement."""
    n = len(points)
    if n >= num_points:
        idx = rng.choice(n, num_points, replace=False)
    else:
        idx = np.concatenate([np.arange(n), rng.choice(n, num_points - n, replace=True)])
    return points[idx]


def upstream_cloud(frame: RGBDFrame, rng: np.random.Generator, num_points: int, *, min_range: float = 0.1,
                   max_range: float = 1.5) -> np.ndarray | None:
    """The (num_points, 3) float32 camera-frame input cloud, or None with fewer than MIN_POINTS valid points."""
    pts = crop_cloud(frame, min_range, max_range)
    if len(pts) < MIN_POINTS:
        return None
    return sample_points(pts, num_points, rng).astype(np.float32)


def voxel_coords(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Integer voxel coordinates ``floor(p / voxel_size)`` (MinkowskiEngine's quantisation of ``p / voxel``)."""
    return np.floor(np.asarray(points, dtype=np.float64) / float(voxel_size)).astype(np.int64)


# --------------------------------------------------------------------------
# output
# --------------------------------------------------------------------------
def candidates_from_grasp_array(arr: np.ndarray, max_candidates: int = MAX_CANDIDATES_LIMIT, *, nms: bool = True,
                                trans_thresh: float = NMS_TRANS,
                                rot_thresh_deg: float = NMS_ROT_DEG) -> GraspCandidates:
    """Upstream's (K, 17) GraspGroup array -> our candidates (see the module docstring).

    Rows with a non-finite score are dropped first (NMS cannot order them).
    Then ``GraspGroup.nms()`` (if ``nms``), ``sort_by_score()``, the first
    ``max_candidates``, widths clipped to ``[0, MAX_WIDTH]``. Rotation,
    translation, height and depth are kept as they are; object ids too.
    """
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != GRASPNET_COLUMNS:
        raise DetectorError(f"upstream grasp array must be (K, {GRASPNET_COLUMNS}), got {arr.shape}")
    arr = arr[np.isfinite(arr[:, 0])]
    if len(arr) == 0:
        return GraspCandidates.empty()
    cands = GraspCandidates.from_graspnet_array(arr)
    if nms:
        order = grasp_nms(cands, cands.scores, trans_thresh, rot_thresh_deg)  # descending score
    else:
        order = np.argsort(-cands.scores, kind="stable")
    order = order[: int(max_candidates)]
    out = cands.subset(order)
    out.widths = np.clip(out.widths, 0.0, G.MAX_WIDTH)
    out.detector_rank = np.arange(len(out), dtype=np.int64)
    return out


def collision_mask(scene_points: np.ndarray, arr: np.ndarray, voxel_size: float = COLLISION_VOXEL,
                   approach_dist: float = APPROACH_DIST, collision_thresh: float = COLLISION_THRESH,
                   chunk: int = 64) -> np.ndarray:
    """(K,) True where a GraspGroup row collides with the scene, as ModelFreeCollisionDetector.detect.

    The scene is voxelised as open3d does; in each grasp's frame the points
    in the two fingers (x in (depth - 0.06, depth), 1 cm beyond each jaw), the
    bottom (1 cm behind the fingers) and the approach path (``approach_dist``
    behind that), all within the grasp height, are counted; a collision is a
    count above ``collision_thresh`` times the volume of those parts in voxels.
    """
    arr = np.asarray(arr)
    k = len(arr)
    out = np.zeros(k, dtype=bool)
    if k == 0:
        return out
    pts = voxel_down_sample(scene_points, voxel_size)
    approach_dist = max(approach_dist, FINGER_WIDTH)
    fl, fw = FINGER_LENGTH, FINGER_WIDTH
    for s in range(0, k, chunk):
        a = arr[s:s + chunk]
        T, R = a[:, 13:16], a[:, 4:13].reshape(-1, 3, 3)
        h, d, w = a[:, 2:3], a[:, 3:4], a[:, 1:2]
        t = np.matmul(pts[None, :, :] - T[:, None, :], R)
        x, y, z = t[:, :, 0], t[:, :, 1], t[:, :, 2]
        m1 = (z > -h / 2) & (z < h / 2)
        m2 = (x > d - fl) & (x < d)
        m3 = y > -(w / 2 + fw)
        m4 = y < -w / 2
        m5 = y < (w / 2 + fw)
        m6 = y > w / 2
        m7 = (x <= d - fl) & (x > d - fl - fw)
        m8 = (x <= d - fl - fw) & (x > d - fl - fw - approach_dist)
        hit = (m1 & m2 & m3 & m4) | (m1 & m2 & m5 & m6) | (m1 & m3 & m5 & m7) | (m1 & m3 & m5 & m8)
        v3 = voxel_size ** 3
        lr = h * fl * fw / v3
        bottom = h * (w + 2 * fw) * fw / v3
        shifting = h * (w + 2 * fw) * approach_dist / v3
        volume = (lr * 2 + bottom + shifting).reshape(-1)
        out[s:s + chunk] = hit.sum(axis=1) / (volume + 1e-6) > collision_thresh
    return out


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

    def __init__(self, seed: int = 0, max_candidates: int = 300, *, nms: bool = True,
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

    def __init__(self, seed: int = 0, max_candidates: int = 300, *, checkpoint: str | os.PathLike | None = None,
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
