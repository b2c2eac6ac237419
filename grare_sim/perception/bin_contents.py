"""What the robot sees in the grasping tray, from the observation alone.

The paper stops after "two consecutive observations contain no segmented
objects"; this is that test without the simulator's answers. The tray's
geometry comes from the cell (``frame.meta["workspace"]``, which the wrist
camera fills from :func:`grare_sim.sim.cell.grasp_workspace`), never from the
scene's object list, and ``frame.segmentation`` is never read.

An object is a segment of :class:`~grare_sim.perception.segmenter.GeometricSegmenter`
(points above the tray's floor and walls beyond the depth noise, split at
depth and colour boundaries) of at least ``min_pixels`` full-resolution
pixels. One object may count as two segments and two touching objects of one
colour as one: the stopping rule only needs "none" to be right.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from grare_sim.perception import MIN_OBJECT_PIXELS
from grare_sim.perception.segmenter import GeometricSegmenter
from grare_sim.types import RGBDFrame

#: Segments smaller than this (full-resolution pixels) are not objects: the loop's own

_DEFAULT: list = []  # one shared segmenter (it caches the camera's ray images)

__all__ = ["observed_objects"]


def _with_workspace(frame: RGBDFrame) -> RGBDFrame:
    """The frame with the cell's tray geometry in its meta (a frame rendered without one)."""
    if frame.meta and frame.meta.get("workspace") is not None:
        return frame
    from grare_sim.sim.cell import grasp_workspace

    return dataclasses.replace(frame, meta={**(frame.meta or {}), "workspace": grasp_workspace()})


def observed_objects(frame: RGBDFrame, segmenter: GeometricSegmenter | None = None,
                     min_pixels: int = MIN_OBJECT_PIXELS) -> list[int]:
    """Segment labels of the objects seen in the grasping tray (empty list: the tray looks empty).

    Args:
        frame: an observation (RGB, depth, intrinsics, camera pose; ``meta["workspace"]``
            the tray, else the cell's).
        segmenter: the segmenter to use (default: one shared :class:`GeometricSegmenter`).
        min_pixels: the smallest segment, in full-resolution pixels, that counts as an object.
    """
    if segmenter is None:
        if not _DEFAULT:
            _DEFAULT.append(GeometricSegmenter())
        segmenter = _DEFAULT[0]
    small = segmenter.segment_small(_with_workspace(frame))
    if small.max() < 0:
        return []
    f = int(segmenter.p.scale)
    area = np.bincount(small[small >= 0].ravel()) * (f * f)
    return [int(i) for i in np.flatnonzero(area >= min_pixels)]
