"""Core data types shared by every module.

Frames are named in variable names. The camera frame is OpenCV's (x right,
y down, z forward), as GraspNet-1Billion uses.

Grasp frame (GraspNet convention): x = approach direction, y = closing
(width) direction, z = height direction. ``translation`` is the grasp point;
the fingertips lie at ``t + depth * x``. On the 2F-85 the TCP site (the
fingertip centre between the pads) is placed at ``t + depth * x``; see
:func:`tcp_positions`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from grare_sim.errors import InputError

#: Columns of GraspNet's GraspGroup array (graspnetAPI): score, width, height,
#: depth, rotation (9, row-major), translation (3), object id.
GRASPNET_COLUMNS = 17


@dataclass
class GraspCandidates:
    """A batch of K 6-DoF parallel-jaw grasp candidates in the camera frame.

    Attributes:
        rotations: (K, 3, 3) rotation matrices R_cam_grasp; columns are the
            approach (x), closing (y) and height (z) axes.
        translations: (K, 3) grasp points [m].
        widths: (K,) jaw opening [m].
        heights: (K,) finger height [m].
        depths: (K,) approach depth from the grasp point to the fingertips [m].
        scores: (K,) detector confidences (higher is better).
        object_ids: (K,) object id the detector attributes (-1 when unknown).
        detector_rank: (K,) rank of each row in the detector's own order
            (0 = tried first). Defaults to descending ``scores``.
    """

    rotations: np.ndarray
    translations: np.ndarray
    widths: np.ndarray
    heights: np.ndarray
    depths: np.ndarray
    scores: np.ndarray
    object_ids: np.ndarray = None  # type: ignore[assignment]
    detector_rank: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self):
        self.rotations = np.asarray(self.rotations, dtype=np.float64).reshape(-1, 3, 3)
        k = len(self.rotations)
        self.translations = np.asarray(self.translations, dtype=np.float64).reshape(k, 3)
        for name in ("widths", "heights", "depths", "scores"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.float64).reshape(k))
        if self.object_ids is None:
            self.object_ids = np.full(k, -1, dtype=np.int64)
        self.object_ids = np.asarray(self.object_ids, dtype=np.int64).reshape(k)
        if self.detector_rank is None:
            self.detector_rank = rank_of(self.scores)
        self.detector_rank = np.asarray(self.detector_rank, dtype=np.int64).reshape(k)

    def __len__(self) -> int:
        return len(self.rotations)

    @classmethod
    def empty(cls) -> GraspCandidates:
        z = np.zeros(0)
        return cls(np.zeros((0, 3, 3)), np.zeros((0, 3)), z, z, z, z)

    def subset(self, idx) -> GraspCandidates:
        """Rows ``idx`` (indices or boolean mask); the detector ranks are re-packed."""
        idx = np.asarray(idx)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        return GraspCandidates(
            self.rotations[idx], self.translations[idx], self.widths[idx], self.heights[idx],
            self.depths[idx], self.scores[idx], self.object_ids[idx],
            rank_of(-self.detector_rank[idx].astype(np.float64)),
        )

    def detector_order(self) -> np.ndarray:
        """Row indices in the detector's own order."""
        return np.argsort(self.detector_rank, kind="stable")

    # --- GraspNet GraspGroup interop -------------------------------------
    def to_graspnet_array(self) -> np.ndarray:
        """(K, 17) float64 array in graspnetAPI's GraspGroup column layout."""
        k = len(self)
        out = np.empty((k, GRASPNET_COLUMNS), dtype=np.float64)
        out[:, 0] = self.scores
        out[:, 1] = self.widths
        out[:, 2] = self.heights
        out[:, 3] = self.depths
        out[:, 4:13] = self.rotations.reshape(k, 9)
        out[:, 13:16] = self.translations
        out[:, 16] = self.object_ids
        return out

    @classmethod
    def from_graspnet_array(cls, arr: np.ndarray) -> GraspCandidates:
        arr = np.asarray(arr, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != GRASPNET_COLUMNS:
            raise InputError(f"GraspGroup array must be (K, 17), got {arr.shape}")
        return cls(
            rotations=arr[:, 4:13].reshape(-1, 3, 3),
            translations=arr[:, 13:16],
            widths=arr[:, 1],
            heights=arr[:, 2],
            depths=arr[:, 3],
            scores=arr[:, 0],
            object_ids=arr[:, 16].astype(np.int64),
        )

    def tcp_positions(self) -> np.ndarray:
        """(K, 3) fingertip-centre points t + depth * approach (the 2F-85 TCP)."""
        return self.translations + self.depths[:, None] * self.rotations[:, :, 0]

    def poses(self) -> np.ndarray:
        """(K, 4, 4) homogeneous T_cam_grasp."""
        t = np.tile(np.eye(4), (len(self), 1, 1))
        t[:, :3, :3] = self.rotations
        t[:, :3, 3] = self.translations
        return t


def rank_of(scores: np.ndarray) -> np.ndarray:
    """Rank (0 = best) of each entry under descending score, ties by index."""
    scores = np.asarray(scores, dtype=np.float64)
    order = np.argsort(-scores, kind="stable")
    rank = np.empty(len(scores), dtype=np.int64)
    rank[order] = np.arange(len(scores))
    return rank


@dataclass
class RGBDFrame:
    """One wrist-camera observation.

    Attributes:
        rgb: (H, W, 3) uint8.
        depth: (H, W) float32 depth along the optical axis [m]; 0 = no return.
        intrinsics: (3, 3) pinhole K (OpenCV convention).
        T_world_cam: (4, 4) camera pose in the world (OpenCV camera axes).
        segmentation: (H, W) int32 object id per pixel, -1 for background
            (robot, bins, table). Privileged: ordering policies may use it
            only through a ``mask_provider``.
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: np.ndarray
    T_world_cam: np.ndarray
    segmentation: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def point_cloud(self, stride: int = 1, max_depth: float = 2.0):
        """Back-project valid depth pixels.

        Returns:
            points (N, 3) in the camera frame [m], and the (N, 2) pixel
            (row, col) indices they came from.
        """
        d = self.depth[::stride, ::stride]
        ok = (d > 0) & (d < max_depth)
        rc = np.empty((int(np.count_nonzero(ok)), 2), dtype=np.intp)
        rows, cols = rc[:, 0], rc[:, 1]
        rows[:], cols[:] = np.nonzero(ok)
        pts = np.empty((len(rc), 3))
        z = pts[:, 2]
        z[:] = d[ok]  # row-major, as nonzero's order
        rc *= stride
        fx, fy = self.intrinsics[0, 0], self.intrinsics[1, 1]
        cx, cy = self.intrinsics[0, 2], self.intrinsics[1, 2]
        np.divide((cols - cx) * z, fx, out=pts[:, 0])
        np.divide((rows - cy) * z, fy, out=pts[:, 1])
        return pts, rc


@dataclass
class GraspLabels:
    """Analytic ground truth per candidate (never shown to ordering policies).

    Attributes:
        mu: (K,) smallest friction coefficient in {0.2, ..., 1.2} giving force
            closure; ``inf`` where none does (or collision / empty).
        collision: (K,) bool, gripper geometry intersects an object or the cell.
        empty: (K,) bool, no object surface between the fingers.
        object_id: (K,) int, object the grasp would take (-1 for none).
    """

    mu: np.ndarray
    collision: np.ndarray
    empty: np.ndarray
    object_id: np.ndarray

    def success(self, mu_max: float = 0.4) -> np.ndarray:
        """Paper's success: collision-free, nonempty, force closure at mu <= mu_max."""
        return (~self.collision) & (~self.empty) & np.isfinite(self.mu) & (self.mu <= mu_max + 1e-9)

    def graspnet_score(self) -> np.ndarray:
        """Official evaluator's per-grasp score: mu, or -1 if invalid."""
        s = np.where(np.isfinite(self.mu), self.mu, -1.0)
        return np.where(self.collision | self.empty, -1.0, s)


@dataclass
class SceneGeometry:
    """Exact scene geometry for ground-truth labelling (world frame).

    Attributes:
        object_meshes: object id -> trimesh.Trimesh of the object's collision
            geometry (the union of the convex parts MuJoCo simulates), posed
            in the world frame.
        boxes: static cell geometry as (T_world_box (4, 4), half_extents (3,))
            pairs: table top, bin floors and walls.
    """

    object_meshes: dict
    boxes: list
