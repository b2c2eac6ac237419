"""Perception from what the robot sees (RGB, depth, intrinsics, camera pose).

Mask providers for GraRe's object context, by name:

- ``own`` (the default of ``eval``, ``bench`` and :func:`grare_sim.orders.make_order`):
  :class:`grare_sim.perception.segmenter.GeometricMaskProvider`, a geometric
  promptable segmenter on RGB-D (never reads ``frame.segmentation``).
- ``truth``: :class:`grare_sim.perception.masks.SegmentationMaskProvider`, the
  simulator's segmentation (privileged; an upper bound).

:func:`grare_sim.perception.bin_contents.observed_objects` tells from the
observation alone whether the grasping tray still holds objects (the
stopping rule's "no segmented objects").
"""

from __future__ import annotations

from grare_sim.errors import unknown

#: Mask-provider names accepted by :func:`make_mask_provider` (``--masks``).
MASK_PROVIDERS = ("own", "truth")
#: The mask provider used unless ``--masks`` / ``masks=`` says otherwise: the one that sees only the observation.
DEFAULT_MASKS = "own"
#: An object counts as seen in the bin from this many pixels of its segment (the loop's
#: ``LoopConfig.min_object_pixels`` defaults to it).
MIN_OBJECT_PIXELS = 50


def make_mask_provider(name: str, cfg=None):
    """A mask provider by name (one of :data:`MASK_PROVIDERS`); ``cfg`` a GraReConfig."""
    if name == "truth":
        from grare_sim.perception.masks import SegmentationMaskProvider

        return SegmentationMaskProvider(cfg)
    if name == "own":
        from grare_sim.perception.segmenter import GeometricMaskProvider

        return GeometricMaskProvider(cfg)
    raise unknown("mask provider", name, MASK_PROVIDERS)


__all__ = ["DEFAULT_MASKS", "MASK_PROVIDERS", "MIN_OBJECT_PIXELS", "make_mask_provider"]
