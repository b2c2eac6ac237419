"""GraRe input features (paper Sec. "Feature Extraction"); numpy, no learning.

Three feature groups per candidate c_i = (R_i, t_i, w_i, b_i):

* **Candidate vector** (14-d): ``[R_i row-major (9), t_i [m] (3),
  w_i / width_scale, b_i]``, see :func:`candidate_vectors`.
* **Shell-stratified local geometry**: scene points within r_J = 40 mm of the
  grasp point t_i (the paper's Eq. for Y_ij uses ||x - t_i||; t_i is the
  GraspNet grasp point, see :mod:`grare_sim.types`), moved into the grasp
  frame (R_i^T (x - t_i)), split into radial shells [r_{j-1}, r_j) with edges
  (0, 5, 15, 25, 40) mm and sampled per shell by FPS with budgets
  (64, 128, 128, 192). The padded tensor has a **fixed slot layout**: shell j
  owns slots ``cfg.shell_slots()[j]``; unused slots are invalid. Points are
  divided by r_J so that they lie in the unit ball. See :func:`local_shells`.
* **Object context**: a ``mask_provider`` (the MobileSAM seam) turns the
  projected grasp centre into a pixel mask (rejected outside 200 px ..
  40 % of the image); the voxels of S whose first point's pixel lies in the
  mask are sampled to 512 by FPS, normalised to the unit sphere and grouped
  into 32 patches x 32 points (FPS centres + kNN), see
  :func:`object_patches`. Object features are computed once per distinct
  mask and indexed per candidate (``object_index``, -1 = no object context).

The scene cloud S is the depth image back-projected at ``cfg.cloud_stride``
and voxelised at 8 mm (voxel centroids), paper Table feature_hparams.

Storage for training (the choice this module is designed around): a dataset
stores per frame the compact :class:`FrameInputs` — the voxelised scene cloud
(a few thousand points), the 512 sampled points of each distinct object mask
and one object row per candidate — about 50-150 KB per frame instead of
6 KB per candidate for padded shells. :func:`features_from_inputs` rebuilds
the shells, patches and candidate vectors deterministically and fast
(milliseconds per frame), so the training loop can rebuild on the fly.

Pipeline::

    inputs = prepare_frame(frame, cands, cfg)            # or prepare_from_points(...)
    feats = features_from_inputs(inputs, cands, cfg)     # dict of torch tensors
    # or in one step: feats = build_features(frame, cands, cfg)
    batch = collate_features([feats_a, feats_b])         # training batches
    sample = subset_features(batch, rows)                # candidate subsets

Determinism: no randomness anywhere. FPS starts from the point nearest the
shell's (or set's) centre; ties resolve by position in a sorted order.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Callable, Protocol, runtime_checkable

import numpy as np
from scipy.spatial import cKDTree

from grare_sim.rerank.config import GraReConfig
from grare_sim.rerank.fusion import zscore
from grare_sim.types import GraspCandidates, RGBDFrame

__all__ = [
    "FrameInputs", "MaskProvider", "SegmentationMaskProvider", "candidate_vectors", "voxel_downsample",
    "fps_batched", "local_shells", "sample_object_sets", "sample_object_points", "object_patches", "mask_area_ok",
    "project_points", "prepare_frame", "prepare_from_points", "features_from_inputs", "build_features",
    "build_features_from_points", "collate_features", "subset_features", "vote_object_ids", "FEATURE_KEYS",
]

#: Keys of the feature dict consumed by :class:`grare_sim.rerank.model.GraReModel`.
#: Per-candidate (first dim K): candidate, local_points, local_valid, local_shell,
#: object_index. Per-object (first dim M): object_patches, object_centers.
FEATURE_KEYS = ("candidate", "local_points", "local_valid", "local_shell", "object_index",
                "object_patches", "object_centers")
_PER_OBJECT_KEYS = ("object_patches", "object_centers")


# ---------------------------------------------------------------------------
# Candidate vector
# ---------------------------------------------------------------------------
def candidate_vectors(cands: GraspCandidates, cfg: GraReConfig) -> np.ndarray:
    """(K, 14) float32 ``[R (9, row-major), t [m] (3), w / width_scale, b~]``.

    Confidence: with ``cfg.confidence_norm == "zscore"`` (default) b is
    z-scored within the candidate set (std 0 -> 0). Choice: the model then
    sees where a candidate stands within its own set, which is what a ranking
    needs, independently of a detector's score scale (and the fusion step
    z-scores b the same way). ``"raw"`` keeps the detector's value.
    """
    k = len(cands)
    out = np.empty((k, 14), dtype=np.float32)
    out[:, 0:9] = cands.rotations.reshape(k, 9)
    out[:, 9:12] = cands.translations
    out[:, 12] = cands.widths / cfg.width_scale
    out[:, 13] = zscore(cands.scores) if cfg.confidence_norm == "zscore" else cands.scores
    return out


# ---------------------------------------------------------------------------
# Geometry helpers
# ---------------------------------------------------------------------------
def voxel_downsample(points: np.ndarray, voxel: float):
    """Voxel-grid downsampling by centroids.

    Args:
        points: (N, 3) [m].
        voxel: voxel edge [m].

    Returns:
        centroids (V, 3) float64 in ascending voxel-key order, ``first`` (V,)
        the index of the first input point of each voxel, ``inverse`` (N,)
        the voxel of each input point.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        e = np.zeros(0, dtype=np.int64)
        return np.zeros((0, 3)), e, e
    cols = np.ascontiguousarray(points.T)  # (3, N): fast per-axis reductions
    ijk = np.floor(cols * (1.0 / voxel)).astype(np.int64)
    ijk -= ijk.min(axis=1, keepdims=True)
    dims = ijk.max(axis=1) + 1
    key = (ijk[0] * dims[1] + ijk[1]) * dims[2] + ijk[2]
    n_cells = int(dims[0] * dims[1] * dims[2])
    if n_cells <= 8 * len(points) + 1_000_000:
        # Dense grid: counting instead of sorting (a bin-sized scene at 8 mm
        # has ~10^5 cells).
        counts = np.bincount(key, minlength=n_cells)
        cells = np.flatnonzero(counts)
        lut = np.full(n_cells, -1, dtype=np.int64)
        lut[cells] = np.arange(len(cells))
        inverse = lut[key]
        n_vox = len(cells)
        sums = np.empty((n_vox, 3))
        for c in range(3):
            sums[:, c] = np.bincount(inverse, weights=cols[c], minlength=n_vox)
        first = np.full(n_vox, len(points), dtype=np.int64)
        np.minimum.at(first, inverse, np.arange(len(points)))
        return sums / counts[cells][:, None], first, inverse
    order = np.argsort(key, kind="stable")
    sk = key[order]
    start = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    counts = np.diff(np.r_[start, len(sk)])
    inverse = np.empty(len(points), dtype=np.int64)
    inverse[order] = np.repeat(np.arange(len(start)), counts)
    sums = np.add.reduceat(points[order], start, axis=0)
    return sums / counts[:, None], order[start], inverse


def fps_batched(points: np.ndarray, n_valid: np.ndarray, k: int) -> np.ndarray:
    """Farthest point sampling, vectorised over groups, iterative over samples.

    Args:
        points: (G, M, 3) padded point groups; the first ``n_valid[g]`` rows
            of group g are real.
        n_valid: (G,) number of real points per group (>= 1).
        k: samples per group.

    Returns:
        (G, k) int64 row indices. Sampling starts at row 0 of each group (the
        callers sort rows so that row 0 is the point nearest the centre).
        Groups with fewer than k real points repeat already chosen rows.
    """
    points = np.asarray(points, dtype=np.float32)
    g, m, _ = points.shape
    idx = np.zeros((g, k), dtype=np.int64)
    if g == 0 or k == 0:
        return idx
    valid = np.arange(m)[None, :] < np.asarray(n_valid)[:, None]
    dist = np.where(valid, np.float32(np.inf), np.float32(-1.0))
    rows = np.arange(g)
    cur = np.zeros(g, dtype=np.int64)
    for s in range(k):
        idx[:, s] = cur
        p = points[rows, cur]
        d = points - p[:, None, :]
        d = np.einsum("gmc,gmc->gm", d, d)
        np.minimum(dist, d, out=dist, where=valid)
        cur = np.argmax(dist, axis=1)
    return idx


def project_points(points_cam: np.ndarray, intrinsics: np.ndarray, image_shape) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection (OpenCV).

    Returns:
        uv (K, 2) float pixel coordinates (u = column, v = row) and a (K,)
        bool mask of points in front of the camera and inside the image.
    """
    p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    z = p[:, 2]
    safe = np.where(z > 1e-9, z, 1.0)
    u = intrinsics[0, 0] * p[:, 0] / safe + intrinsics[0, 2]
    v = intrinsics[1, 1] * p[:, 1] / safe + intrinsics[1, 2]
    h, w = image_shape[:2]
    ok = (z > 1e-9) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    return np.stack([u, v], axis=1), ok


# ---------------------------------------------------------------------------
# Local geometry
# ---------------------------------------------------------------------------
def local_shells(scene_points: np.ndarray, rotations: np.ndarray, translations: np.ndarray,
                 cfg: GraReConfig, tree: cKDTree | None = None) -> dict:
    """Shell-stratified local point sets for K candidates.

    Args:
        scene_points: (N, 3) scene cloud in the camera frame [m] (voxelised).
        rotations: (K, 3, 3) R_cam_grasp.
        translations: (K, 3) grasp points t [m] (the shell centre).
        tree: optional prebuilt ``cKDTree(scene_points)``.

    Returns:
        dict of numpy arrays: ``points`` (K, P, 3) float32, R^T (x - t) / r_J
        (P = sum of budgets = 512; invalid slots are 0), ``valid`` (K, P)
        bool, ``shell`` (P,) int64 shell id of each slot, ``counts`` (K, J)
        int64 points per shell before sampling (diagnostics).

    Within budget a shell keeps all its points; over budget FPS picks
    ``kappa_j`` of them, starting at the point nearest t (FPS is done on
    camera-frame offsets; it is rotation invariant).
    """
    scene_points = np.asarray(scene_points, dtype=np.float32).reshape(-1, 3)
    rot = np.asarray(rotations, dtype=np.float32).reshape(-1, 3, 3)
    t = np.asarray(translations, dtype=np.float64).reshape(-1, 3)
    k, n_sh, p_slots = len(t), cfg.n_shells, cfg.local_points
    r_out = cfg.local_radius
    slots = cfg.shell_slots()
    shell_of_slot = np.repeat(np.arange(n_sh), np.diff([0] + [b for _, b in slots])).astype(np.int64)
    offsets = np.zeros((k * p_slots, 3), dtype=np.float32)
    valid = np.zeros(k * p_slots, dtype=bool)
    counts = np.zeros((k, n_sh), dtype=np.int64)
    if k == 0 or len(scene_points) == 0:
        return {"points": offsets.reshape(k, p_slots, 3), "valid": valid.reshape(k, p_slots),
                "shell": shell_of_slot, "counts": counts}

    # All (candidate, point) pairs within r_J, as flat arrays.
    tree = tree if tree is not None else cKDTree(scene_points)
    pairs = cKDTree(t).sparse_distance_matrix(tree, r_out, output_type="ndarray")
    keep = pairs["v"] < r_out  # shells are half-open [r_{j-1}, r_j)
    ci, pi, dist = pairs["i"][keep], pairs["j"][keep], pairs["v"][keep]
    shell = np.zeros(len(dist), dtype=np.int64)
    for edge_mm in cfg.shell_edges_mm[1:-1]:
        shell += dist >= edge_mm / 1000.0
    group = ci * n_sh + shell
    n_groups = k * n_sh
    # Stable sort by group; 16-bit keys use numpy's radix sort.
    gkey = group.astype(np.uint16) if n_groups <= np.iinfo(np.uint16).max else group
    order = np.argsort(gkey, kind="stable")
    group, pi, dist = group[order], pi[order], dist[order]
    cand_of_pair = group // n_sh
    off = scene_points[pi] - t.astype(np.float32)[cand_of_pair]
    gcount = np.bincount(group, minlength=n_groups)
    counts[:] = gcount.reshape(k, n_sh)
    gstart = np.cumsum(gcount) - gcount
    budgets = np.asarray(cfg.shell_budgets, dtype=np.int64)
    slot_start = np.asarray([a for a, _ in slots], dtype=np.int64)
    g_shell = group - cand_of_pair * n_sh

    # Groups within budget: every point. Flat slot = cand * P + shell start + rank.
    direct = gcount[group] <= budgets[g_shell]
    flat = cand_of_pair * p_slots + slot_start[g_shell] + (np.arange(len(group)) - gstart[group])
    offsets[flat[direct]] = off[direct]
    valid[flat[direct]] = True
    offsets = offsets.reshape(k, p_slots, 3)
    valid = valid.reshape(k, p_slots)

    # Groups over budget: FPS per shell, batched over candidates.
    all_groups = np.arange(n_groups)
    for j in range(n_sh):
        over = np.flatnonzero((gcount > budgets[j]) & (all_groups % n_sh == j))
        if len(over) == 0:
            continue
        m = int(gcount[over].max())
        ar = np.arange(m)[None, :]
        rows = np.minimum(gstart[over][:, None] + ar, len(off) - 1)
        inside = ar < gcount[over][:, None]
        # Put the point nearest t first: FPS starts at row 0.
        nearest = np.argmin(np.where(inside, dist[rows], np.inf), axis=1)
        first = rows[:, 0].copy()
        rows[np.arange(len(over)), 0] = rows[np.arange(len(over)), nearest]
        rows[np.arange(len(over)), nearest] = first
        pts = off[rows]
        sel = fps_batched(pts, gcount[over], int(budgets[j]))
        a = slot_start[j]
        offsets[over // n_sh, a:a + budgets[j]] = pts[np.arange(len(over))[:, None], sel]
        valid[over // n_sh, a:a + budgets[j]] = True
    # Into the grasp frame: y = R^T (x - t), as row vectors (x - t) @ R.
    points = np.matmul(offsets, rot) * np.float32(1.0 / r_out)
    return {"points": points, "valid": valid, "shell": shell_of_slot, "counts": counts}


# ---------------------------------------------------------------------------
# Object context
# ---------------------------------------------------------------------------
def mask_area_ok(mask: np.ndarray, cfg: GraReConfig) -> bool:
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
        u, v = int(round(float(uv[0]))), int(round(float(uv[1])))
        h, w = frame.depth.shape
        if not (0 <= v < h and 0 <= u < w) or not frame.depth[v, u] > 0:
            return None
        z = float(frame.depth[v, u])
        kk = frame.intrinsics
        center_cam = np.array([(u - kk[0, 2]) * z / kk[0, 0], (v - kk[1, 2]) * z / kk[1, 1], z])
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

    def __init__(self, cfg: GraReConfig | None = None):
        self.cfg = cfg or GraReConfig()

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
            raise ValueError("SegmentationMaskProvider needs frame.segmentation")
        seg = np.asarray(frame.segmentation)
        centers_cam = np.asarray(centers_cam, dtype=np.float64).reshape(-1, 3)
        if cloud is None:
            cloud = frame.point_cloud(stride=self.cfg.cloud_stride, max_depth=self.cfg.max_depth)
        points, rc = cloud
        ids = seg[rc[:, 0], rc[:, 1]].astype(np.int64)
        winner = vote_object_ids(points, ids, centers_cam, self.cfg.prompt_radius)
        masks, index = [], np.full(len(centers_cam), -1, dtype=np.int64)
        if not np.any(winner >= 0):
            return masks, index
        area = np.bincount((seg.ravel() + 1).astype(np.int64))  # area[id + 1]
        for oid in np.unique(winner[winner >= 0]):
            a = area[oid + 1] if oid + 1 < len(area) else 0
            if not (self.cfg.mask_min_area_px <= a <= self.cfg.mask_max_area_frac * seg.size):
                continue
            index[winner == oid] = len(masks)
            masks.append(seg == oid)
        return masks, index


def vote_object_ids(points: np.ndarray, point_ids: np.ndarray, centers: np.ndarray, radius: float) -> np.ndarray:
    """(K,) majority object id (>= 0) among the points within ``radius`` of each centre, -1 if none."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    point_ids = np.asarray(point_ids, dtype=np.int64).reshape(-1)
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    out = np.full(len(centers), -1, dtype=np.int64)
    fg = point_ids >= 0
    if len(centers) == 0 or not np.any(fg):
        return out
    pts, pid = points[fg], point_ids[fg]
    pairs = cKDTree(centers).sparse_distance_matrix(cKDTree(pts), radius, output_type="ndarray")
    ci, pj = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
    if len(ci) == 0:
        return out
    uids, inv = np.unique(pid[pj], return_inverse=True)
    votes = np.bincount(ci * len(uids) + inv.reshape(-1), minlength=len(centers) * len(uids))
    votes = votes.reshape(len(centers), len(uids))
    has = votes.max(axis=1) > 0
    out[has] = uids[np.argmax(votes[has], axis=1)]  # argmax: ties -> smaller id
    return out


def _generic_assign(provider: Callable, frame: RGBDFrame, uv: np.ndarray, ok: np.ndarray, cfg: GraReConfig):
    """Call a plain provider once per distinct rounded pixel; merge identical masks."""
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
                    raise ValueError(f"mask provider returned shape {m.shape}, expected {frame.depth.shape}")
                if mask_area_ok(m, cfg):
                    h = hashlib.blake2b(np.packbits(m).tobytes(), digest_size=16).digest()
                    if h not in by_hash:
                        by_hash[h] = len(masks)
                        masks.append(m)
                    row = by_hash[h]
            by_pixel[key] = row
        index[i] = by_pixel[key]
    return masks, index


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
    out, big = [None] * len(point_sets), []
    for i, pts in enumerate(point_sets):
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        if len(pts) == 0:
            raise ValueError("sample_object_sets needs non-empty point sets")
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


def object_patches(object_points: np.ndarray, cfg: GraReConfig,
                   counts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Normalise (unit sphere) and group object point sets into patches.

    Args:
        object_points: (M, 512, 3) sampled object points [m] (camera frame).
        counts: (M,) number of distinct leading rows (see
            :func:`sample_object_points`); default all 512.

    Returns:
        patches (M, G, S, 3) float32: the S = 32 nearest neighbours of each of
        the G = 32 FPS centres, relative to their centre (Point-MAE grouping),
        sorted by distance; centres (M, G, 3) float32 in unit-sphere
        coordinates (centroid of the distinct points at 0, max radius 1).
    """
    x = np.asarray(object_points, dtype=np.float32).reshape(-1, cfg.object_points, 3)
    m, n, g, s = len(x), x.shape[1], cfg.object_patches, cfg.patch_size
    if m == 0:
        return np.zeros((0, g, s, 3), np.float32), np.zeros((0, g, 3), np.float32)
    counts = np.full(m, n, dtype=np.int64) if counts is None else np.clip(np.asarray(counts, np.int64), 1, n)
    first = (np.arange(n)[None, :] < counts[:, None]).astype(np.float32)
    centroid = (x * first[..., None]).sum(1) / counts[:, None].astype(np.float32)
    x = x - centroid[:, None, :]
    r = np.sqrt((x ** 2).sum(-1)).max(axis=1)
    x = x / np.maximum(r, 1e-9)[:, None, None]
    # FPS over the distinct rows only (row 0 = the point nearest the centroid).
    cidx = fps_batched(x, counts, g)
    centers = x[np.arange(m)[:, None], cidx]  # (M, G, 3)
    # kNN among the distinct rows.
    d = (centers * centers).sum(-1)[:, :, None] - 2.0 * np.matmul(centers, x.transpose(0, 2, 1)) \
        + (x * x).sum(-1)[:, None, :]
    d = np.where(first[:, None, :] > 0, d, np.float32(np.inf)).astype(np.float32)
    s_eff = min(s, n)
    nn = np.argsort(d, axis=2)[:, :, :s_eff]
    # Sets with fewer than S distinct points: repeat their neighbours cyclically.
    kk = np.minimum(counts, s)[:, None, None]
    nn = np.take_along_axis(nn, np.arange(s)[None, None, :] % kk, 2)
    patches = x[np.arange(m)[:, None, None], nn] - centers[:, :, None, :]
    return patches.astype(np.float32), centers.astype(np.float32)


# ---------------------------------------------------------------------------
# Frame -> compact inputs -> feature tensors
# ---------------------------------------------------------------------------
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
    def from_arrays(cls, d) -> "FrameInputs":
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
    groups = []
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
    scene, first, _ = voxel_downsample(points, cfg.voxel_size)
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
        masks, index = _generic_assign(provider, frame, uv, ok, cfg)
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
    scene, first, _ = voxel_downsample(points, cfg.voxel_size)
    if masks is not None:
        if pixel_rc is None:
            raise ValueError("masks need pixel_rc (row, col) per point")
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


def features_from_inputs(inputs: FrameInputs, cands: GraspCandidates, cfg: GraReConfig) -> dict:
    """:class:`FrameInputs` + candidates -> the model's feature dict (torch tensors).

    Keys (see :data:`FEATURE_KEYS`): ``candidate`` (K, 14) float32;
    ``local_points`` (K, 512, 3) float32, ``local_valid`` (K, 512) bool,
    ``local_shell`` (K, 512) int64; ``object_index`` (K,) int64;
    ``object_patches`` (M, 32, 32, 3) and ``object_centers`` (M, 32, 3)
    float32. Branches switched off in ``cfg`` are skipped (their keys are
    absent).
    """
    import torch

    k = len(cands)
    if len(inputs.object_index) != k:
        raise ValueError(f"FrameInputs has {len(inputs.object_index)} candidates, cands has {k}")
    out = {"candidate": torch.from_numpy(candidate_vectors(cands, cfg))}
    if cfg.use_local:
        loc = local_shells(inputs.scene_points, cands.rotations, cands.translations, cfg)
        out["local_points"] = torch.from_numpy(loc["points"])
        out["local_valid"] = torch.from_numpy(loc["valid"])
        out["local_shell"] = torch.from_numpy(loc["shell"]).expand(k, -1)
    if cfg.use_object:
        patches, centers = object_patches(inputs.object_points, cfg, inputs.object_counts)
        out["object_patches"] = torch.from_numpy(patches)
        out["object_centers"] = torch.from_numpy(centers)
        out["object_index"] = torch.from_numpy(np.asarray(inputs.object_index, dtype=np.int64))
    return out


def build_features(frame: RGBDFrame, cands: GraspCandidates, cfg: GraReConfig,
                   mask_provider: Callable | None = None) -> dict:
    """One frame's feature dict: :func:`prepare_frame` then :func:`features_from_inputs`."""
    return features_from_inputs(prepare_frame(frame, cands, cfg, mask_provider), cands, cfg)


def build_features_from_points(points_cam: np.ndarray, cands: GraspCandidates, cfg: GraReConfig,
                               **kwargs) -> dict:
    """Frame-free :func:`build_features`; ``kwargs`` as in :func:`prepare_from_points`."""
    return features_from_inputs(prepare_from_points(points_cam, cands, cfg, **kwargs), cands, cfg)


def subset_features(feats: dict, idx) -> dict:
    """Rows ``idx`` of a feature dict (e.g. a training sample of candidates).

    Per-candidate tensors are indexed; only the objects still referenced are
    kept and ``object_index`` is re-packed. Build features on a frame's full
    candidate set first and subset afterwards: the confidence z-score in
    ``candidate`` is a property of the full set.
    """
    import torch

    idx = torch.as_tensor(np.asarray(idx), dtype=torch.long).reshape(-1)
    out = {key: v[idx] for key, v in feats.items() if key not in _PER_OBJECT_KEYS}
    if "object_index" in feats:
        oi = out["object_index"]
        used = torch.unique(oi[oi >= 0])
        remap = torch.full((len(feats["object_patches"]) + 1,), -1, dtype=torch.long)
        remap[used] = torch.arange(len(used))
        out["object_index"] = remap[oi]  # -1 -> remap[-1] = -1
        for key in _PER_OBJECT_KEYS:
            out[key] = feats[key][used]
    return out


def collate_features(feature_dicts: list[dict]) -> dict:
    """Concatenate feature dicts of several frames into one batch.

    Per-candidate tensors are concatenated along K; per-object tensors along
    M, with ``object_index`` shifted so that it points into the joined
    object tensors. Every dict must have the same keys.
    """
    import torch

    if not feature_dicts:
        raise ValueError("collate_features needs at least one feature dict")
    keys = set(feature_dicts[0])
    for d in feature_dicts[1:]:
        if set(d) != keys:
            raise ValueError(f"feature dicts have different keys: {sorted(keys)} vs {sorted(d)}")
    out = {}
    for key in keys:
        if key == "object_index":
            parts, offset = [], 0
            for d in feature_dicts:
                idx = d["object_index"]
                parts.append(torch.where(idx >= 0, idx + offset, idx))
                offset += len(d["object_patches"])
            out[key] = torch.cat(parts)
        else:
            out[key] = torch.cat([d[key] for d in feature_dicts])
    return out
