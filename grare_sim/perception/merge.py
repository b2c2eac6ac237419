"""The merge steps of :class:`grare_sim.perception.segmenter.GeometricSegmenter` (step 4 of its docstring).

``p`` is the segmenter's :class:`~grare_sim.perception.segmenter.SegmenterParams`.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["merge_segments", "merge_enclosed"]


def merge_segments(seg: np.ndarray, chrom: tuple[np.ndarray, np.ndarray], depth_edge: np.ndarray, p) -> np.ndarray:
    """Merge segments that belong together.

    Rule (a) of the segmenter's module docstring: adjacent and depth-continuous along
    their shared boundary with close mean chromaticities, or nearly one
    chromaticity along a long boundary whatever the depth.
    """
    s = int(seg.max()) + 1
    if s < 2:
        return seg
    bg = s  # background / unlabelled: its pairs are dropped below
    g = np.where(seg >= 0, seg, bg).astype(np.int64)
    keys, jumps = [], []
    for a, b, ea, eb in ((g[:, :-1], g[:, 1:], depth_edge[:, :-1], depth_edge[:, 1:]),
                         (g[:-1], g[1:], depth_edge[:-1], depth_edge[1:])):
        m = a != b
        am, bm = a[m], b[m]
        keys.append(np.minimum(am, bm) * (s + 1) + np.maximum(am, bm))
        jumps.append(ea[m] | eb[m])
    key = np.concatenate(keys)
    if len(key) == 0:
        return seg
    jump = np.concatenate(jumps).astype(np.float64)
    uk, inv = np.unique(key, return_inverse=True)
    cnt = np.bincount(inv).astype(np.float64)
    jfrac = np.bincount(inv, weights=jump) / cnt
    ia, ib = uk // (s + 1), uk % (s + 1)
    flat = g.ravel()
    area = np.bincount(flat, minlength=s + 1).astype(np.float64)
    mean_c = np.stack([np.bincount(flat, weights=c.ravel(), minlength=s + 1) for c in chrom],
                      axis=1) / np.maximum(area, 1)[:, None]
    pair = ib < bg  # both are segments
    ia, ib, cnt, jfrac = ia[pair], ib[pair], cnt[pair], jfrac[pair]
    cdist = np.linalg.norm(mean_c[ia] - mean_c[ib], axis=1)
    continuous = (jfrac < p.merge_jump_frac) & (cdist < p.merge_chroma) & (cnt >= 3)
    # One colour along a long shared boundary: one bumpy object despite depth steps.
    same_colour = (cdist < p.merge_chroma_strict) & (cnt >= 10)
    ok = continuous | same_colour
    parent = np.arange(s)

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b in zip(ia[ok], ib[ok]):  # sorted pairs: deterministic
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([find(x) for x in range(s)])
    _, dense = np.unique(roots, return_inverse=True)
    lut = np.concatenate([dense.astype(np.int32), [-1]])
    return lut[seg]  # -1 indexes the trailing -1

def merge_enclosed(seg: np.ndarray, depth: np.ndarray, chrom: tuple[np.ndarray, np.ndarray], tray_chrom,
                   p) -> np.ndarray:
    """Rules (b) and (c) of the segmenter's module docstring, on whole regions.

    A segment with most of its pixels inside another's convex hull and
    deeper on average than that one's nearest tenth joins it (a rim broken by a highlight still encloses
    its inside). Then each segment takes the unlabelled pixels inside its
    outer contour: a cup's floor lies too close to the tray floor to pass
    the height test, but it is seen through the cup's rim.
    """
    s = int(seg.max()) + 1
    if s < 1:
        return seg
    flat = seg.ravel()
    fgm = flat >= 0
    area = np.bincount(flat[fgm], minlength=s)
    dv = (depth > 0).ravel() & fgm
    mean_d = np.bincount(flat[dv], weights=depth.ravel()[dv], minlength=s) / np.maximum(
        np.bincount(flat[dv], minlength=s), 1)
    parent = np.arange(s)
    min_area = 4 * max(1, p.min_segment_px // (p.scale ** 2))
    ys, xs = np.nonzero(seg >= 0)
    lab_of = seg[ys, xs]
    order = np.argsort(lab_of, kind="stable")
    starts = np.searchsorted(lab_of[order], np.arange(s + 1))
    pts = np.stack([xs[order], ys[order]], axis=1).astype(np.int32)
    if s >= 2:
        for a in np.argsort(-area, kind="stable"):  # large enclosers first
            if area[a] < min_area or parent[a] != a:
                continue
            own_pts = pts[starts[a]:starts[a + 1]]
            hull = cv2.convexHull(own_pts)
            # "Not on top of a": deeper than a's nearest tenth (a bowl's rim, a box's top).
            da = depth[own_pts[:, 1], own_pts[:, 0]]
            da = da[da > 0]
            near_a = float(np.percentile(da, 10)) if len(da) else np.inf
            x0, y0, bw, bh = cv2.boundingRect(hull)  # work in the hull's box only
            hull_img = np.zeros((bh, bw), np.uint8)
            cv2.fillConvexPoly(hull_img, hull - np.array([x0, y0], np.int32), 1)
            roi = seg[y0:y0 + bh, x0:x0 + bw]
            hit = np.bincount(roi[(hull_img > 0) & (roi >= 0)], minlength=s)
            cand = (hit >= p.enclosed_frac * area) & (np.arange(s) != a) & (mean_d > near_a) \
                & (area < area[a] * 4) & (parent == np.arange(s))
            parent[cand] = a
        roots = parent.copy()
        for _ in range(s):  # chains a <- b <- c resolve in at most s steps
            nxt = parent[roots]
            if np.array_equal(nxt, roots):
                break
            roots = nxt
        _, dense = np.unique(roots, return_inverse=True)
        seg = np.concatenate([dense.astype(np.int32), [-1]])[seg]
    # Holes: unlabelled pixels inside a segment's outer contour, unless they
    # have the tray's colour (the floor seen through a pair of scissors' handle).
    out = seg.copy()
    not_tray = (np.abs(chrom[0] - np.float32(tray_chrom[0])) > 2 * p.chroma_step) \
        | (np.abs(chrom[1] - np.float32(tray_chrom[1])) > 2 * p.chroma_step)
    # Bounding boxes of the merged segments from those of the parts (pixels sorted by part).
    st = starts[:-1]
    part_box = np.stack([np.minimum.reduceat(pts[:, 0], st), np.maximum.reduceat(pts[:, 0], st),
                         np.minimum.reduceat(pts[:, 1], st), np.maximum.reduceat(pts[:, 1], st)], axis=1)
    new_of_part = dense if s >= 2 else np.zeros(s, np.int64)
    for a in range(int(seg.max()) + 1):
        pb = part_box[new_of_part == a]
        box = (slice(pb[:, 2].min(), pb[:, 3].max() + 1), slice(pb[:, 0].min(), pb[:, 1].max() + 1))
        m = (seg[box] == a).astype(np.uint8)
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        filled = np.zeros_like(m)
        cv2.drawContours(filled, contours, -1, 1, thickness=-1)
        o = out[box]
        o[(filled > 0) & (o < 0) & not_tray[box]] = a
    return out
