"""The ported detectors' input cloud and output decoding, as upstream's demo does them.

Input: the workspace crop and the seeded point draw; output: the (K, 17) grasp array to
candidates (NMS, score order) and the model-free collision filter. See
:mod:`grare_sim.detectors.upstream` for the rules.
"""

from __future__ import annotations

import numpy as np

from ..errors import DetectorError
from ..robots.spec import GripperSpec, RobotSpec, get_gripper
from ..grasps import grasp_nms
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
                                rot_thresh_deg: float = NMS_ROT_DEG,
                                gripper: GripperSpec | RobotSpec | str | None = None) -> GraspCandidates:
    """Upstream's (K, 17) GraspGroup array -> our candidates (see the module docstring).

    Rows with a non-finite score are dropped first (NMS cannot order them).
    Then ``GraspGroup.nms()`` (if ``nms``), ``sort_by_score()``, the first
    ``max_candidates``, widths clipped to ``[0, max_width]`` of ``gripper`` (None:
    the default robot's). Rotation, translation, height and depth are kept as
    they are; object ids too.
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
    out.widths = np.clip(out.widths, 0.0, get_gripper(gripper).max_width)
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
