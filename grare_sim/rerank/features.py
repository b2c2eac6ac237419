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

The scene cloud S and the object point sets come from the stored inputs
(:mod:`grare_sim.rerank.inputs`, :class:`FrameInputs`); masks from a mask
provider (:mod:`grare_sim.perception.masks`); batches are joined by
:mod:`grare_sim.rerank.batching`. The names of those modules stay importable
from here.

Pipeline::

    inputs = prepare_frame(frame, cands, cfg)            # or prepare_from_points(...)   (inputs)
    feats = features_from_inputs(inputs, cands, cfg)     # dict of torch tensors          (here)
    # or in one step: feats = build_features(frame, cands, cfg)
    batch = collate_features([feats_a, feats_b])         # training batches               (batching)
    sample = subset_features(batch, rows)                # candidate subsets              (batching)

Determinism: no randomness anywhere. FPS starts from the point nearest the
shell's (or set's) centre; ties resolve by position in a sorted order.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

from grare_sim.geometry.pointcloud import fps_batched
from grare_sim.rerank.config import GraReConfig
from grare_sim.rerank.fusion import zscore
from grare_sim.rerank.inputs import (FrameInputs, prepare_frame, prepare_from_points)
from grare_sim.types import GraspCandidates, RGBDFrame
from grare_sim.errors import InputError

__all__ = ["candidate_vectors", "local_shells", "object_patches", "features_from_inputs", "build_features",
           "build_features_from_points"]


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
    offsets: np.ndarray = np.zeros((k * p_slots, 3), dtype=np.float32)  # flat here, (K, P, 3) below
    valid: np.ndarray = np.zeros(k * p_slots, dtype=bool)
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
    # the s_eff nearest, sorted: a partition first (the other rows need no order)
    part = np.argpartition(d, s_eff - 1, axis=2)[:, :, :s_eff] if s_eff < n else np.argsort(d, axis=2)
    nn = np.take_along_axis(part, np.argsort(np.take_along_axis(d, part, 2), axis=2), 2)
    # Sets with fewer than S distinct points: repeat their neighbours cyclically.
    kk = np.minimum(counts, s)[:, None, None]
    nn = np.take_along_axis(nn, np.arange(s)[None, None, :] % kk, 2)
    patches = x[np.arange(m)[:, None, None], nn] - centers[:, :, None, :]
    return patches.astype(np.float32), centers.astype(np.float32)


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
        raise InputError(f"FrameInputs has {len(inputs.object_index)} candidates, cands has {k}")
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
