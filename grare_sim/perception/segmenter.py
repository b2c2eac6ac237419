"""A promptable object segmenter that sees only what the robot sees.

It stands in for the paper's MobileSAM without reading the simulator's
segmentation: inputs are the RGB image, the depth image, the intrinsics and
the camera pose (for the tray's floor and walls). Method, once per frame:

1. **Support removal.** Every pixel is back-projected; its signed distance to
   the tray (the floor plane, whose height is estimated from the depth as the
   mode of the observed world heights, and the flared wall planes of
   ``frame.meta["workspace"]``) is a multiply-add per pixel. Pixels less than
   ``max(min_height, k * sigma(z))`` above every tray face, outside the tray
   opening, or without depth, are background.
2. **Boundaries.** Between 4-neighbours: a depth jump (larger than what a
   steep surface and the stereo noise explain), or a step in rg
   chromaticity (objects differ in colour; shading changes the brightness,
   which chromaticity ignores). Both pixels of a step are marked.
3. **Segments.** 4-connected components of foreground minus boundaries;
   fragments below ``min_segment_px`` are dropped, then boundary, fragment
   and dropout pixels join a neighbouring segment (a few 3x3 dilations), so
   masks keep their rims.
4. **Merge.** (a) Adjacent segments whose shared boundary has no depth jump
   and whose mean chromaticity is close, or whose colour is nearly the same
   along a long boundary, are one object split by shading, a highlight or
   bumps (union-find over the adjacency pairs). (b) A segment lying mostly in
   another's convex hull and deeper than that one's nearest parts is its
   inside (a bowl or mug seen through its rim). (c) Unlabelled pixels inside
   a segment's outline that are not the tray's colour join it (a cup's
   floor lies too close to the tray floor for the height test).

The whole pass runs at half resolution (``scale``); masks are upsampled.

Prompts (projected grasp centres) then pick a segment: the segment under the
prompt pixel; where that pixel has none (dropout, boundary, floor), the
majority segment among the scene points within the prompt radius (30 mm) of
the grasp centre, the rule the ground-truth provider uses.

Known limits: two touching objects of one colour become one segment; an
object whose parts differ in colour and are separated by a depth step
(a mug's rim and its shaded inside, when the rim is broken) may split; an
object lying inside a bowl joins the bowl.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from grare_sim.errors import ConfigError
from grare_sim.geometry.pointcloud import vote_object_ids
from grare_sim.perception.merge import merge_enclosed, merge_segments
from grare_sim.perception.masks import MaskParams, MaskSettings, prompt_one
from grare_sim.sim.camera import DepthNoise
from grare_sim.types import RGBDFrame

# grasp_workspace()'s default wall clearance: its wall rows lie this far above the wall faces.
_WALL_CLEARANCE = 0.008

__all__ = ["SegmenterParams", "GeometricSegmenter", "GeometricMaskProvider"]


@dataclass(frozen=True)
class SegmenterParams:
    """Tuning of :class:`GeometricSegmenter` (lengths in m, chromaticities x 255).

    Attributes:
        scale: the image is segmented at 1 / scale resolution (speed).
        min_height: minimum height above the tray's faces of an object pixel.
        noise_k: the height and depth-jump margins also exceed ``noise_k``
            times the stereo noise sigma(z).
        jump: depth step between neighbours that marks a boundary (on top of
            the noise margin).
        chroma_step: rg-chromaticity step (x 255) between neighbours that
            marks a boundary.
        min_segment_px: smaller fragments (full-resolution pixels) are
            absorbed into their neighbours.
        absorb_px: how far (full-resolution pixels) boundary / fragment
            pixels may join a segment.
        merge_chroma: mean-chromaticity distance below which adjacent,
            depth-continuous segments merge.
        merge_jump_frac: the share of depth-jump pixels along a shared
            boundary below which it counts as depth-continuous.
        merge_chroma_strict: mean-chromaticity distance below which adjacent
            segments merge whatever the depth along their boundary.
        enclosed_frac: share of a segment's pixels inside another's outline
            above which it counts as enclosed by it.
    """

    scale: int = 2
    min_height: float = 0.0025
    noise_k: float = 4.0
    jump: float = 0.004
    chroma_step: float = 6.0
    min_segment_px: int = 60
    absorb_px: int = 6
    merge_chroma: float = 16.0
    merge_jump_frac: float = 0.2
    merge_chroma_strict: float = 5.0
    enclosed_frac: float = 0.6

    def __post_init__(self):
        if not (isinstance(self.scale, int) and self.scale >= 1):
            raise ConfigError(f"segmenter scale must be an integer >= 1, got {self.scale!r}")
        if self.min_segment_px < 1 or self.absorb_px < 0:
            raise ConfigError(f"segmenter min_segment_px must be >= 1 and absorb_px >= 0, "
                              f"got {self.min_segment_px} and {self.absorb_px}")


class GeometricSegmenter:
    """Per-frame over-segmentation of the objects in the tray (see the module docstring)."""

    def __init__(self, params: SegmenterParams | None = None, noise: DepthNoise | None = None):
        self.p = params or SegmenterParams()
        self.noise = noise or DepthNoise()
        self._rays_key: tuple | None = None
        self._rays: np.ndarray | None = None

    def _ray_images(self, k: np.ndarray, shape, stride: int = 1) -> np.ndarray:
        """(3, h, w) float32 rays (x/z, y/z, 1) of the pixels [::stride, ::stride], cached."""
        key = (tuple(np.round(np.asarray(k, float).ravel(), 9)), tuple(shape), stride)
        if key != self._rays_key:
            u = (np.arange(0, shape[1], stride, dtype=np.float64) - k[0, 2]) / k[0, 0]
            v = (np.arange(0, shape[0], stride, dtype=np.float64) - k[1, 2]) / k[1, 1]
            h, w = len(v), len(u)
            rays = np.empty((3, h, w), np.float32)
            rays[0] = u[None, :]
            rays[1] = v[:, None]
            rays[2] = 1.0
            self._rays, self._rays_key = rays, key
        assert self._rays is not None  # a key is never None: the first call sets the rays
        return self._rays

    def foreground(self, frame: RGBDFrame, depth: np.ndarray, stride: int = 1, sigma=None) -> np.ndarray:
        """(h, w) bool: valid pixels above the tray's floor and walls, inside its opening.

        ``depth`` is the frame's depth sampled at ``[::stride, ::stride]``.
        """
        T = np.asarray(frame.T_world_cam, dtype=np.float64)
        R, t = T[:3, :3], T[:3, 3]
        rays = self._ray_images(frame.intrinsics, frame.depth.shape, stride)
        valid = depth > 0
        # World planes n.x + d (rows [n, d]): world z first, then world x and y (for
        # the tray opening's bounds), then the wall faces.
        rows = [[0.0, 0.0, 1.0, 0.0]]
        ws = frame.meta.get("workspace") if frame.meta else None
        z_max, n_box = np.inf, 0
        if ws is not None:
            lo, hi = np.asarray(ws[0], float), np.asarray(ws[1], float)
            rows += [[1, 0, 0, 0], [0, 1, 0, 0]]  # world x, y
            n_box, z_max = 2, float(hi[2])
            if len(ws) > 2:
                # Workspace rows sit grasp_workspace()'s wall_clearance (8 mm) above each wall face: undo it.
                rows += [[*r[:3], r[3] + _WALL_CLEARANCE] for r in np.asarray(ws[2], float).reshape(-1, 4)]
        W = np.asarray(rows, dtype=np.float64)
        # Into the camera frame: n_c = R^T n, d_c = d + n.t.
        Nc = (W[:, :3] @ R).astype(np.float32)  # (P, 3) = (R^T n)^T per row
        dc = (W[:, 3] + W[:, :3] @ t).astype(np.float32)
        X, Y, Z = (rays[0] * depth).reshape(-1), (rays[1] * depth).reshape(-1), depth.reshape(-1)
        # Row by row (a BLAS matmul with k = 3 costs more than it saves here).
        dist = [X * nc[0] + Y * nc[1] + Z * nc[2] + d for nc, d in zip(Nc, dc)]
        height = dist[0]
        inside = valid.reshape(-1) & (height <= z_max)
        if n_box:
            inside &= (dist[1] >= lo[0]) & (dist[1] <= hi[0]) & (dist[2] >= lo[1]) & (dist[2] <= hi[1])
        # Floor height: the mode of the observed heights at 1 mm (the floor is the
        # largest horizontal surface seen), refined by the median around it.
        hs = height[inside][::3]  # a sample is enough for the mode
        if len(hs) < 50:
            return np.zeros(depth.shape, bool)
        lo_h = float(np.percentile(hs, 1.0))
        bins = np.floor((hs - lo_h) * 1000.0).astype(np.int64)
        bins = bins[(bins >= 0) & (bins < 200)]
        mode = lo_h + (np.argmax(np.bincount(bins)) + 0.5) / 1000.0 if len(bins) else lo_h
        near = hs[np.abs(hs - mode) < 0.002]
        floor = float(np.median(near)) if len(near) else mode
        if sigma is None:
            sigma = self.noise.sigma(depth).astype(np.float32)
        margin = np.maximum(np.float32(self.p.min_height), np.float32(self.p.noise_k) * sigma).reshape(-1)
        above = height - np.float32(floor)
        for r in range(1 + n_box, len(dist)):
            above = np.minimum(above, dist[r])
        return (inside & (above > margin)).reshape(depth.shape)

    def segment(self, frame: RGBDFrame) -> np.ndarray:
        """(H, W) int32 segment label per pixel (-1 = background), labels 0..S-1."""
        small = self.segment_small(frame)
        f = int(self.p.scale)
        h, w = frame.depth.shape
        return np.repeat(np.repeat(small, f, axis=0), f, axis=1)[:h, :w] if f > 1 else small

    def segment_small(self, frame: RGBDFrame) -> np.ndarray:
        """Labels of the pixels ``[::scale, ::scale]`` (int32, -1 = background)."""
        depth = np.asarray(frame.depth, dtype=np.float32)
        if depth.ndim != 2:
            raise ConfigError(f"segmenter needs an (H, W) depth image, got shape {depth.shape}")
        rgb = np.asarray(frame.rgb)
        if rgb.ndim != 3 or rgb.shape[:2] != depth.shape:
            raise ConfigError(f"segmenter needs an (H, W, 3) RGB image matching depth {depth.shape}, got {rgb.shape}")
        p, f = self.p, int(self.p.scale)
        # Work at 1/scale resolution: the 20 ms budget; masks stay object-sized.
        d: np.ndarray = np.ascontiguousarray(depth[::f, ::f])
        # The 3x3 median fills single-pixel dropouts and lowers the noise.
        d = cv2.medianBlur(d, 3)
        sigma = self.noise.sigma(d).astype(np.float32)
        fg = self.foreground(frame, d, f, sigma)
        small = cv2.resize(np.ascontiguousarray(rgb, dtype=np.uint8), (d.shape[1], d.shape[0]),
                           interpolation=cv2.INTER_AREA).astype(np.float32)
        # rg chromaticity: invariant to shading, so a shaded inside keeps its object's colour.
        cr, cg, cb = cv2.split(small)
        norm = np.float32(255.0) / (cr + cg + cb + np.float32(30.0))
        cr *= norm
        cg *= norm
        chrom = (cr, cg)

        jump_thr = np.float32(p.jump) + np.float32(p.noise_k) * sigma
        edge = np.zeros(d.shape, bool)
        depth_edge = np.zeros(d.shape, bool)
        step = np.float32(p.chroma_step)
        for sl_a, sl_b in (((slice(None, -1), slice(None)), (slice(1, None), slice(None))),
                           ((slice(None), slice(None, -1)), (slice(None), slice(1, None)))):
            dj = np.abs(d[sl_b] - d[sl_a]) > jump_thr[sl_a]
            dc = (np.abs(cr[sl_b] - cr[sl_a]) > step) | (np.abs(cg[sl_b] - cg[sl_a]) > step)
            e = dj | dc
            edge[sl_a] |= e
            edge[sl_b] |= e
            depth_edge[sl_a] |= dj
            depth_edge[sl_b] |= dj

        core = (fg & ~edge).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(core, connectivity=4, ltype=cv2.CV_32S)
        keep = stats[:, cv2.CC_STAT_AREA] >= max(1, p.min_segment_px // (f * f))
        keep[0] = False
        remap = np.zeros(n, np.uint16)
        remap[keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.uint16)
        lab1 = remap[labels]  # 0 = none, segments 1..S
        if keep.any():
            # Boundary / fragment pixels of the foreground join a neighbouring segment
            # (3x3 dilation; the larger label wins a tie: deterministic).
            kernel = np.ones((3, 3), np.uint8)
            # Dropouts (no depth) join too: they line the steep inner walls of bowls and mugs.
            grow_into = fg | (d <= 0)
            for _ in range(max(1, p.absorb_px // f)):
                hole = grow_into & (lab1 == 0)
                if not hole.any():
                    break
                grown = cv2.dilate(lab1, kernel)
                lab1 = np.where(hole, grown, lab1)
            seg = merge_segments(lab1.astype(np.int32) - 1, chrom, depth_edge, self.p)
            # The tray's colour: the median chromaticity of the support pixels.
            support = (~fg) & (d > 0)
            tray_chrom = [float(np.median(c[support][::7])) if support.any() else 0.0 for c in chrom]
            seg = merge_enclosed(seg, d, chrom, tray_chrom, self.p)
        else:
            seg = lab1.astype(np.int32) - 1
        return seg


class GeometricMaskProvider:
    """Mask provider on :class:`GeometricSegmenter` (never reads ``frame.segmentation``).

    Same interface as :class:`grare_sim.perception.masks.SegmentationMaskProvider`:
    ``__call__(frame, uv)`` for one prompt and the batched
    ``assign(frame, uv, centers_cam, cloud=None) -> (masks, index)``.
    The frame's segmentation is computed once and reused while the same
    frame object is prompted again.
    """

    name = "own"

    def __init__(self, cfg: MaskSettings | None = None, params: SegmenterParams | None = None):
        self.cfg: MaskSettings = cfg or MaskParams()
        self.segmenter = GeometricSegmenter(params)
        self._cache: tuple[RGBDFrame | None, np.ndarray | None] = (None, None)  # (frame, its labels)

    def labels(self, frame: RGBDFrame) -> np.ndarray:
        """The frame's segment labels at 1 / scale resolution (cached for the last frame object)."""
        if self._cache[0] is not frame:
            self._cache = (frame, self.segmenter.segment_small(frame))
        assert self._cache[1] is not None  # set above for this frame
        return self._cache[1]

    @staticmethod
    def _upsample(m: np.ndarray, f: int, h: int, w: int) -> np.ndarray:
        """Nearest-neighbour upsampling of a bool mask of the pixels [::f, ::f] to (h, w)."""
        big = cv2.resize(m.view(np.uint8), (m.shape[1] * f, m.shape[0] * f), interpolation=cv2.INTER_NEAREST)
        return np.ascontiguousarray(big[:h, :w]).view(bool)

    def __call__(self, frame: RGBDFrame, uv, center_cam=None) -> np.ndarray | None:
        """One prompt. Without ``center_cam`` the prompt pixel is back-projected."""
        return prompt_one(self, frame, uv, center_cam)

    def assign(self, frame: RGBDFrame, uv, centers_cam, cloud=None):
        """Batched prompts: (list of distinct (H, W) bool masks, (K,) int64 row per prompt, -1 none)."""
        small = self.labels(frame)
        f = int(self.segmenter.p.scale)
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        centers_cam = np.asarray(centers_cam, dtype=np.float64).reshape(-1, 3)
        if len(uv) != len(centers_cam):
            raise ConfigError(f"assign needs one centre per prompt, got {len(uv)} prompts and "
                              f"{len(centers_cam)} centres")
        h, w = frame.depth.shape
        k = len(uv)
        index = np.full(k, -1, dtype=np.int64)
        if k == 0 or small.max() < 0:
            return [], index
        col = np.rint(uv[:, 0]).astype(np.int64)
        row = np.rint(uv[:, 1]).astype(np.int64)
        inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        pick = np.full(k, -1, dtype=np.int64)
        pick[inside] = small[row[inside] // f, col[inside] // f]
        need = pick < 0
        if need.any():
            if cloud is None:
                cloud = frame.point_cloud(stride=self.cfg.cloud_stride, max_depth=self.cfg.max_depth)
            points, rc = cloud
            ids = small[np.asarray(rc[:, 0]) // f, np.asarray(rc[:, 1]) // f].astype(np.int64)
            pick[need] = vote_object_ids(points, ids, centers_cam[need], self.cfg.prompt_radius)
        masks: list[np.ndarray] = []
        if not np.any(pick >= 0):
            return masks, index
        # Areas in full-resolution pixels (the area limits are the paper's, in pixels).
        area = np.bincount(small.ravel() + 1) * (f * f)
        for lab in np.unique(pick[pick >= 0]):
            if not (self.cfg.mask_min_area_px <= area[lab + 1] <= self.cfg.mask_max_area_frac * h * w):
                continue
            m = small == lab
            if f > 1:
                m = self._upsample(m, f, h, w)
            index[pick == lab] = len(masks)
            masks.append(m)
        return masks, index
