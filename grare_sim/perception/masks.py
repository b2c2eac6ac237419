"""Object masks for GraRe's object context: the mask-provider interface (the MobileSAM seam).

A provider turns a prompt pixel (the projected grasp centre) into an (H, W)
bool mask; :class:`SegmentationMaskProvider` reads the simulator's
segmentation (privileged), :mod:`grare_sim.perception.segmenter` segments
RGB-D. Masks outside the paper's area limits (200 px .. 40 % of the image)
are rejected (:func:`mask_area_ok`).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Protocol, runtime_checkable
from collections.abc import Callable

import numpy as np

from grare_sim.geometry.pointcloud import back_project_pixel, vote_object_ids
from grare_sim.types import RGBDFrame
from grare_sim.errors import InputError

__all__ = ["MaskParams", "MaskProvider", "SegmentationMaskProvider", "mask_area_ok", "prompt_one", "generic_assign"]


@dataclass(frozen=True)
class MaskParams:
    """What the mask providers read; :class:`grare_sim.rerank.config.GraReConfig` carries the same fields
    (its defaults are these), so a model's config passes for it."""

    prompt_radius_mm: float = 30.0  # Table feature_hparams: prompt cluster radius
    mask_min_area_px: int = 200  # Table feature_hparams: minimum mask area
    mask_max_area_frac: float = 0.40  # Table feature_hparams: maximum mask area
    cloud_stride: int = 2  # ours
    max_depth: float = 2.0  # ours [m]

    @property
    def prompt_radius(self) -> float:
        return self.prompt_radius_mm / 1000.0


class MaskSettings(Protocol):
    """For the checker: what the providers read of a ``cfg``, as :class:`MaskParams` and
    :class:`grare_sim.rerank.config.GraReConfig` both give it."""

    @property
    def prompt_radius(self) -> float: ...
    @property
    def mask_min_area_px(self) -> int: ...
    @property
    def mask_max_area_frac(self) -> float: ...
    @property
    def cloud_stride(self) -> int: ...
    @property
    def max_depth(self) -> float: ...


def mask_area_ok(mask: np.ndarray, cfg: MaskSettings) -> bool:
    """Paper's mask rejection rule: 200 px <= area <= 40 % of the image."""
    area = int(np.count_nonzero(mask))
    return cfg.mask_min_area_px <= area <= cfg.mask_max_area_frac * mask.size


@runtime_checkable
class MaskProvider(Protocol):
    """The MobileSAM seam: a point prompt -> an object mask.

    ``__call__(frame, uv)`` gets the frame and the (u, v) = (column, row)
    pixel of the projected grasp centre and returns an (H, W) bool mask or
    None. A provider may also define the batched method
    ``assign(frame, uv, centers_cam, cloud=None) -> (masks, index)`` returning
    a list of distinct masks and a (K,) int64 row into it per prompt (-1 for
    none); :func:`prepare_frame` uses it when present and otherwise calls the
    provider once per distinct (rounded) pixel and merges identical masks.
    Masks outside the paper's area limits are rejected by the caller.
    """

    def __call__(self, frame: RGBDFrame, uv) -> np.ndarray | None: ...


def prompt_one(provider, frame: RGBDFrame, uv, center_cam=None) -> np.ndarray | None:
    """One prompt through ``provider.assign``; without ``center_cam`` the prompt pixel is back-projected."""
    if center_cam is None:
        center_cam = back_project_pixel(frame.depth, frame.intrinsics, uv)
        if center_cam is None:
            return None
    masks, index = provider.assign(frame, np.asarray(uv, float).reshape(1, 2),
                                   np.asarray(center_cam, float).reshape(1, 3))
    return None if index[0] < 0 else masks[index[0]]


class SegmentationMaskProvider:
    """Default provider: the simulator's segmentation stands in for MobileSAM.

    For a grasp centre c it looks at the scene points within the prompt
    cluster radius (30 mm) of c, takes the object ids of their pixels, and
    picks the majority id (background pixels, id < 0, do not vote; ties go to
    the smaller id). The mask is every pixel of that id; it is rejected
    (None) when its area is below 200 px or above 40 % of the image.

    Privileged information: the segmentation is ground truth, so this
    provider gives cleaner masks than MobileSAM would.
    """

    def __init__(self, cfg: MaskSettings | None = None):
        self.cfg: MaskSettings = cfg or MaskParams()

    def __call__(self, frame: RGBDFrame, uv, center_cam=None) -> np.ndarray | None:
        """One prompt. Without ``center_cam`` the prompt pixel is back-projected."""
        return prompt_one(self, frame, uv, center_cam)

    def assign(self, frame: RGBDFrame, uv, centers_cam, cloud=None):
        """Batched prompts: (masks, (K,) index) as the :class:`MaskProvider` protocol says.

        Args:
            cloud: optional ``(points (N, 3), pixel_rc (N, 2))`` to vote with
                (e.g. the voxelised scene cloud); default: the frame's cloud
                at ``cfg.cloud_stride``.
        """
        if frame.segmentation is None:
            raise InputError("SegmentationMaskProvider needs frame.segmentation")
        seg = np.asarray(frame.segmentation)
        centers_cam = np.asarray(centers_cam, dtype=np.float64).reshape(-1, 3)
        if cloud is None:
            cloud = frame.point_cloud(stride=self.cfg.cloud_stride, max_depth=self.cfg.max_depth)
        points, rc = cloud
        ids = seg[rc[:, 0], rc[:, 1]].astype(np.int64)
        winner = vote_object_ids(points, ids, centers_cam, self.cfg.prompt_radius)
        masks: list[np.ndarray]
        masks, index = [], np.full(len(centers_cam), -1, dtype=np.int64)
        if not np.any(winner >= 0):
            return masks, index
        for oid in np.unique(winner[winner >= 0]):
            mask = seg == oid
            a = np.count_nonzero(mask)
            if not (self.cfg.mask_min_area_px <= a <= self.cfg.mask_max_area_frac * seg.size):
                continue
            index[winner == oid] = len(masks)
            masks.append(mask)
        return masks, index


def generic_assign(provider: Callable, frame: RGBDFrame, uv: np.ndarray, ok: np.ndarray, cfg: MaskSettings):
    """Call a plain provider once per distinct rounded pixel; merge identical masks."""
    masks: list[np.ndarray]
    masks, index = [], np.full(len(uv), -1, dtype=np.int64)
    by_hash: dict[bytes, int] = {}
    by_pixel: dict[tuple[int, int], int] = {}
    for i in np.flatnonzero(ok):
        key = (int(round(uv[i, 0])), int(round(uv[i, 1])))
        if key not in by_pixel:
            m = provider(frame, key)
            row = -1
            if m is not None:
                m = np.asarray(m, dtype=bool)
                if m.shape != frame.depth.shape:
                    raise InputError(f"mask provider returned shape {m.shape}, expected {frame.depth.shape}")
                if mask_area_ok(m, cfg):
                    h = hashlib.blake2b(np.packbits(m).tobytes(), digest_size=16).digest()
                    if h not in by_hash:
                        by_hash[h] = len(masks)
                        masks.append(m)
                    row = by_hash[h]
            by_pixel[key] = row
        index[i] = by_pixel[key]
    return masks, index
