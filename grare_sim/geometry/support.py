"""The support of a bin scene: floor plane, objects above it, walls (used by the antipodal detector)."""

from __future__ import annotations

from typing import Any

import numpy as np

from grare_sim.geometry.pointcloud import pca_normals, ransac_plane, unit

__all__ = ["split_support"]


def _higher_support(cloud, h, off, up, clearance: float, band: float, normal_k: int):
    """(heights, offset) relative to a higher parallel layer covering a large area, when there is one."""
    n = len(cloud)
    # A higher parallel layer covering a large area is the real support
    # (bin floor above the table); object tops are smaller than 20 cm.
    e1 = unit(np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0]))
    e2 = np.cross(up, e1)
    for _ in range(2):
        above = (h > clearance) & (h < 0.15)
        if above.sum() < 0.15 * n:
            break
        hist, edges = np.histogram(h[above], bins=np.arange(clearance, 0.15 + band, band))
        if len(hist) < 2:
            break
        pair = hist[:-1] + hist[1:]
        j = int(np.argmax(pair))
        if pair[j] < 0.15 * n:
            break
        level = float(np.median(h[above & (h >= edges[j]) & (h < edges[j + 2])]))
        layer = np.abs(h - level) < band
        lp = cloud[layer]
        span1 = np.subtract(*np.percentile(lp @ e1, [95, 5]))
        span2 = np.subtract(*np.percentile(lp @ e2, [95, 5]))
        if min(span1, span2) < 0.2:
            break
        # a support is flat: a band cut from sloped (flared) bin walls is not
        from scipy.spatial import cKDTree

        ln, _ = pca_normals(lp, cKDTree(lp), normal_k)
        if np.mean(np.abs(ln @ up) > 0.9) < 0.6:
            break
        h = h - level
        off = off - level
    return h, off


def split_support(cloud: np.ndarray, rng: np.random.Generator, plane_clearance: float, normal_k: int) -> dict:
    """Support plane, object mask and seedable mask of a voxelised bin-scene cloud (camera frame).

    The dominant plane facing the camera (MSAC with a 4 mm band, then the
    densest 1 mm slice, refitted), then a higher parallel plane when one
    covers a large area (a bin floor above the table). Points up to
    max(``plane_clearance``, 4 x the floor's noise) above the support, and
    every point below it, are background; large planes steeper than 25
    degrees spanning 20 cm or more with nothing behind them below their top
    (bin walls, vertical or flared) stay objects but are not seedable, and
    are returned as walls. ``normal_k``:
    neighbours per PCA normal of the flatness check.

    Returns a dict: ``up`` (3,) support normal towards the camera (default
    -z), ``offset`` (None without a support), ``object`` (N,) bool,
    ``height`` (N,) above the support (with one), ``seedable`` (N,) bool,
    ``walls`` list of ``(normal (3,), offset, top)``: the plane
    ``normal . p + offset = 0`` with the camera on its positive side, and the
    height above the support of its highest inliers (inf without a support).
    """
    n = len(cloud)
    out: dict[str, Any] = {"up": np.array([0.0, 0.0, -1.0]), "offset": None, "object": np.ones(n, bool)}
    # 512 hypotheses: under a full pile the floor can be a fifth of the cloud (1 % of 3-point samples)
    plane = ransac_plane(cloud, rng, 512, 0.008, normal_ok=lambda m: np.abs(m[:, 2]) > 0.5, tight=0.004)
    noise = 0.0
    if plane is not None and plane[2].sum() >= max(100, 0.1 * n):
        up, off, _, noise = plane
        # Depth noise widens every band: support clearance, layers, walls.
        # 4 sigma of the refined floor (about 2.7 mm for the D435 at 0.4 m): thin objects stay objects
        clearance = max(plane_clearance, 4.0 * noise)
        band = max(0.004, 2.5 * noise)
        h = cloud @ up + off  # height above the plane, camera side positive
        h, off = _higher_support(cloud, h, off, up, clearance, band, normal_k)
        out.update(up=up, offset=off, object=h > clearance, height=h)
    # Large steep planes that bound the cloud (bin walls) are obstacles, not grasp targets; a flared
    # wall is as steep as 45 degrees.
    seedable = out["object"].copy()
    walls = []
    pool = out["object"].copy()  # points still searched for walls
    up = out["up"]
    has_support = out["offset"] is not None
    obj = cloud[out["object"]]
    obj_h: Any = out["height"][out["object"]] if has_support else None
    for _ in range(6):
        idx = np.flatnonzero(pool)
        if len(idx) < 150:
            break
        P = cloud[idx]
        wall = ransac_plane(P, rng, 128, max(0.005, 2.5 * noise), normal_ok=lambda m: np.abs(m @ up) < 0.9)
        if wall is None or wall[2].sum() < max(150, 0.05 * n):
            break
        nw, dw, inl, _ = wall
        e = unit(np.cross(nw, up))
        s = P[inl] @ e
        lo, hi = np.percentile(s, [5, 95])
        pool[idx[inl]] = False
        if hi - lo < 0.2:  # an object face, not a wall: keep its seeds
            continue
        top = float(np.percentile(out["height"][idx[inl]], 99)) + 0.005 if has_support else np.inf
        # A wall bounds the bin: below its top and along its length nothing lies behind it (a
        # plane fitted across a pile has half the pile behind it).
        so = obj @ e
        along = (so > lo) & (so < hi) & ((obj_h < top) if has_support else True)
        if np.mean(obj[along] @ nw + dw < -(0.01 + 2 * noise)) > 0.02:
            continue
        se = P @ e
        near = (np.abs(P @ nw + dw) < 0.012 + 2 * noise) & (se > lo - 0.01) & (se < hi + 0.01)
        seedable[idx[near]] = False
        pool[idx[near]] = False
        walls.append((nw, float(dw), top))
    out["seedable"] = seedable
    out["walls"] = walls
    return out
