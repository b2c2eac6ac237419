"""GraRe's stored inputs: what a dataset keeps per frame, and how a frame becomes them.

A dataset stores per frame the compact :class:`FrameInputs` — the voxelised
scene cloud S (a few thousand points), the 512 sampled points of each
distinct object mask and one object row per candidate — about 50-150 KB per
frame instead of 6 KB per candidate for padded shells;
:func:`grare_sim.rerank.features.features_from_inputs` rebuilds the model's
features from them deterministically (milliseconds per frame).

The scene cloud S is the depth image back-projected at ``cfg.cloud_stride``
and voxelised at 8 mm (voxel centroids), paper Table feature_hparams. Object
context: a mask provider (:mod:`grare_sim.perception.masks`) turns the projected
grasp centre into a pixel mask; the voxels of S whose first point's pixel lies
in the mask are sampled to 512 by FPS (:func:`sample_object_sets`).
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Callable

import numpy as np

from grare_sim.geometry.pointcloud import fps_batched, project_points, vote_object_ids, voxel_grid
from grare_sim.rerank.config import GraReConfig
from grare_sim.perception.masks import SegmentationMaskProvider, generic_assign, mask_area_ok
from grare_sim.types import GraspCandidates, RGBDFrame
from grare_sim.errors import InputError

__all__ = ["FrameInputs", "prepare_frame", "prepare_from_points", "sample_object_sets", "sample_object_points"]


def sample_object_sets(point_sets: list, cfg: GraReConfig) -> list:
    """Object point sets from the objects' points of the voxelised scene cloud S.

    FPS picks ``cfg.object_points`` (512) points of each set (batched over
    the sets), starting at the point nearest its centroid. A set with fewer
    points keeps all of them, repeated cyclically up to 512 (duplicates change
    neither the FPS patch centres, the kNN patches nor max pooling; the
    normalisation uses the distinct points only).

    Args:
        point_sets: list of (n_i, 3) arrays [m], each n_i >= 1.

    Returns:
        list of ((512, 3) float32 points, number of distinct leading rows).
    """
    n_keep = cfg.object_points
    out: list[tuple[np.ndarray, int] | None]
    big: list[tuple[int, np.ndarray]]
    out, big = [None] * len(point_sets), []
    for i, pts in enumerate(point_sets):
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        if len(pts) == 0:
            raise InputError("sample_object_sets needs non-empty point sets")
        start = int(np.argmin(((pts - pts.mean(0)) ** 2).sum(1)))
        pts = np.roll(pts, -start, axis=0).astype(np.float32)
        if len(pts) > n_keep:
            big.append((i, pts))
        else:
            out[i] = (np.resize(pts, (n_keep, 3)), len(pts))
    if big:
        m = max(len(p) for _, p in big)
        padded = np.zeros((len(big), m, 3), np.float32)
        for r, (_, p) in enumerate(big):
            padded[r, :len(p)] = p
        sel = fps_batched(padded, np.array([len(p) for _, p in big]), n_keep)
        for r, (i, _) in enumerate(big):
            out[i] = (padded[r, sel[r]], n_keep)
    return out


def sample_object_points(points: np.ndarray, cfg: GraReConfig) -> tuple[np.ndarray, int] | None:
    """One set of :func:`sample_object_sets`; None for an empty set."""
    pts = np.asarray(points).reshape(-1, 3)
    return sample_object_sets([pts], cfg)[0] if len(pts) else None


@dataclass
class FrameInputs:
    """Compact per-frame inputs from which :func:`features_from_inputs` rebuilds everything.

    Attributes:
        scene_points: (N, 3) float32 voxelised scene cloud, camera frame [m].
        object_points: (M, 512, 3) float32 sampled points of each distinct
            object mask, camera frame [m].
        object_counts: (M,) int64 distinct leading rows of each object set
            (sets smaller than 512 are repeated cyclically).
        object_index: (K,) int64 row of ``object_points`` per candidate, -1
            where no mask was found / accepted.
    """

    scene_points: np.ndarray
    object_points: np.ndarray
    object_counts: np.ndarray
    object_index: np.ndarray

    def to_arrays(self) -> dict:
        """Plain numpy arrays (for ``np.savez``)."""
        return {"scene_points": self.scene_points, "object_points": self.object_points,
                "object_counts": self.object_counts, "object_index": self.object_index}

    @classmethod
    def from_arrays(cls, d) -> FrameInputs:
        return cls(np.asarray(d["scene_points"], np.float32), np.asarray(d["object_points"], np.float32),
                   np.asarray(d["object_counts"], np.int64), np.asarray(d["object_index"], np.int64))


def _stack_sets(sets, cfg):
    if not sets:
        return np.zeros((0, cfg.object_points, 3), np.float32), np.zeros(0, np.int64)
    return np.stack([p for p, _ in sets]), np.asarray([c for _, c in sets], dtype=np.int64)


def _object_inputs(scene: np.ndarray, labels: np.ndarray, cand_label: np.ndarray, cfg):
    """Object sets from labelled scene voxels; per-candidate rows into them.

    Args:
        scene: (N, 3) voxelised cloud; labels: (N,) int label per voxel (-1
            none); cand_label: (K,) label per candidate (-1 none).

    Returns:
        object_points (M, 512, 3), object_counts (M,), object_index (K,):
        one set per distinct candidate label in ascending label order; labels
        without points give -1.
    """
    cand_label = np.asarray(cand_label, dtype=np.int64).reshape(-1)
    index = np.full(len(cand_label), -1, dtype=np.int64)
    groups: list[np.ndarray] = []
    for lab in np.unique(cand_label[cand_label >= 0]):
        pts = scene[labels == lab]
        if len(pts):
            index[cand_label == lab] = len(groups)
            groups.append(pts)
    obj, cnt = _stack_sets(sample_object_sets(groups, cfg), cfg)
    return obj, cnt, index


def prepare_frame(frame: RGBDFrame, cands: GraspCandidates, cfg: GraReConfig,
                  mask_provider: Callable | None = None) -> FrameInputs:
    """Frame + candidates -> :class:`FrameInputs` (all branches, whatever the switches).

    The scene cloud S is the depth image back-projected at ``cfg.cloud_stride``
    and voxelised at ``cfg.voxel_size``; a voxel belongs to a mask when the
    pixel of its first point does ("the predicted mask selects 3D points
    from S"). Prompts are the projections of the grasp points t; candidates
    whose t projects outside the image get no object context.

    Args:
        mask_provider: the MobileSAM seam (see :class:`MaskProvider`); default
            :class:`SegmentationMaskProvider` (needs ``frame.segmentation``).
    """
    points, rc = frame.point_cloud(stride=cfg.cloud_stride, max_depth=cfg.max_depth)
    scene, first, _ = voxel_grid(points, cfg.voxel_size)
    scene_rc = rc[first]
    provider = mask_provider if mask_provider is not None else SegmentationMaskProvider(cfg)
    centers = cands.translations
    uv, ok = project_points(centers, frame.intrinsics, frame.depth.shape)
    if len(cands) == 0:
        masks, index = [], np.zeros(0, dtype=np.int64)
    elif hasattr(provider, "assign"):
        masks, index = provider.assign(frame, uv, centers, cloud=(scene, scene_rc))
        index = np.where(ok, np.asarray(index, dtype=np.int64).reshape(-1), -1)
        if masks:
            keep = np.array([mask_area_ok(np.asarray(m, bool), cfg) for m in masks], dtype=bool)
            index = np.where((index >= 0) & keep[np.maximum(index, 0)], index, -1)
        else:
            index[:] = -1
    else:
        masks, index = generic_assign(provider, frame, uv, ok, cfg)
    labels = np.full(len(scene), -1, dtype=np.int64)
    for i in np.unique(index[index >= 0]):  # masks may overlap: the first one used wins
        hit = np.asarray(masks[i], bool)[scene_rc[:, 0], scene_rc[:, 1]] & (labels < 0)
        labels[hit] = i
    obj, cnt, index = _object_inputs(scene, labels, index, cfg)
    return FrameInputs(scene.astype(np.float32), obj, cnt, index)


def prepare_from_points(points_cam: np.ndarray, cands: GraspCandidates, cfg: GraReConfig, *,
                        point_object_ids: np.ndarray | None = None,
                        object_areas: dict | None = None, image_size: int | None = None,
                        pixel_rc: np.ndarray | None = None, masks=None) -> FrameInputs:
    """Frame-free variant of :func:`prepare_frame`.

    Args:
        points_cam: (N, 3) camera-frame cloud [m] (raw or already voxelised;
            it is voxelised at ``cfg.voxel_size`` here).
        point_object_ids: (N,) object id per point (-1 background): the
            segmentation-provider rule (majority id within 30 mm) picks each
            candidate's object. Area limits apply when ``object_areas``
            (id -> pixel area) and ``image_size`` (H * W) are given.
        pixel_rc, masks: alternatively (N, 2) pixel (row, col) per point and a
            list of (H, W) bool masks: points are labelled by the first mask
            holding their pixel, then the same vote runs; masks outside the
            area limits are dropped.

    Intrinsics are not needed: the vote is done in 3D.
    """
    points = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    scene, first, _ = voxel_grid(points, cfg.voxel_size)
    if masks is not None:
        if pixel_rc is None:
            raise InputError("masks need pixel_rc (row, col) per point")
        rc = np.asarray(pixel_rc, dtype=np.int64).reshape(-1, 2)
        labels = np.full(len(points), -1, dtype=np.int64)
        for i, m in enumerate(masks):
            if not mask_area_ok(np.asarray(m, bool), cfg):
                continue
            hit = np.asarray(m, bool)[rc[:, 0], rc[:, 1]] & (labels < 0)
            labels[hit] = i
    elif point_object_ids is not None:
        labels = np.asarray(point_object_ids, dtype=np.int64).reshape(-1)
        if object_areas is not None and image_size is not None:
            bad = [oid for oid, a in object_areas.items()
                   if not cfg.mask_min_area_px <= a <= cfg.mask_max_area_frac * image_size]
            labels = np.where(np.isin(labels, np.asarray(bad, dtype=np.int64)), -1, labels)
    else:
        labels = np.full(len(points), -1, dtype=np.int64)
    # Voxel labels: the label of each voxel's first point (as in prepare_frame).
    vlabels = labels[first] if len(points) else np.zeros(0, np.int64)
    winner = vote_object_ids(scene, vlabels, cands.translations, cfg.prompt_radius)
    obj, cnt, index = _object_inputs(scene, vlabels, winner, cfg)
    return FrameInputs(scene.astype(np.float32), obj, cnt, index)
