"""Point-cloud operations shared by the detectors, perception, the planner and the re-ranker.

numpy + scipy only; nothing here knows about grasps, models or the robot.

* Voxel grids: :func:`voxel_grid` (centroids, first point and voxel of every
  point), :func:`voxel_centroids` (centroids only, the built-in detectors'
  grid) and :func:`voxel_down_sample_open3d` (open3d's grid, for the GraspNet
  tools and the ported detectors).
* Sampling: :func:`fps_batched` (farthest point sampling over padded groups).
* Camera: :func:`project_points` (camera frame -> pixels) and
  :func:`back_project_pixel` (one pixel + depth -> camera frame).
* Surfaces: :func:`pca_normals`, :func:`ransac_plane`.
* Regions: :func:`workspace_mask` (the cell's bin interior),
  :func:`vote_object_ids` (majority object id near each centre).

Two voxel grids, on purpose: they differ in how a point is put in a cell.
:func:`voxel_grid` computes ``floor(p * (1 / voxel))`` and sums centroids by
counting (dense boxes) or sorting (sparse boxes); :func:`voxel_centroids`
computes ``floor(p / voxel)`` and sums by counting. The two disagree for points
lying exactly on a cell boundary and, on sparse boxes, in the last bits of the
centroids; the re-ranker's features and the detectors' candidates are pinned to
their own grid bit for bit, so each keeps its rule. On generic clouds (camera
depth) they give the same cells. open3d's grid is a third one: its cells start
half a voxel below the cloud's minimum.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["voxel_grid", "voxel_centroids", "voxel_down_sample_open3d", "fps_batched", "project_points",
           "back_project_pixel", "unit", "pca_normals", "ransac_plane", "workspace_mask", "vote_object_ids"]


# ---------------------------------------------------------------------------
# Voxel grids
# ---------------------------------------------------------------------------
def _cell_keys(cells: np.ndarray) -> tuple[np.ndarray, int]:
    """Flat cell key per point from (3, N) cell coordinates (overwritten: callers pass a
    temporary), and the number of cells of their box."""
    ijk = np.floor(cells, out=cells).astype(np.int64)
    ijk -= ijk.min(axis=1, keepdims=True)
    dims = ijk.max(axis=1) + 1
    key = ijk[0] * dims[1]
    key += ijk[1]
    key *= dims[2]
    key += ijk[2]
    return key, int(dims[0] * dims[1] * dims[2])


def voxel_grid(points: np.ndarray, voxel: float):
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
    key, n_cells = _cell_keys(cols * (1.0 / voxel))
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


def voxel_centroids(points: np.ndarray, voxel: float) -> np.ndarray:
    """Centroid of the points in each occupied ``voxel``-sized cell, in cell order (the detectors' grid)."""
    if len(points) == 0:
        return points.reshape(0, 3)
    flat, _ = _cell_keys((points / voxel).T)
    _, inv, counts = np.unique(flat, return_inverse=True, return_counts=True)
    out = np.empty((len(counts), 3))
    for j in range(3):
        out[:, j] = np.bincount(inv, weights=points[:, j], minlength=len(counts)) / counts
    return out


def voxel_down_sample_open3d(points: np.ndarray, voxel: float) -> np.ndarray:
    """open3d's ``voxel_down_sample``: the mean of the points in each voxel (the GraspNet tools' grid).

    The grid starts half a voxel below the points' minimum; points are
    accumulated in input order (so each mean has open3d's rounding). Output is
    sorted by voxel index (open3d's order is its hash map's).
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return pts.copy()
    lo = pts.min(axis=0) - voxel * 0.5
    idx = np.floor((pts - lo) / voxel).astype(np.int64)
    _, inv, cnt = np.unique(idx, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    acc = np.zeros((len(cnt), 3))
    np.add.at(acc, inv, pts)
    return acc / cnt[:, None]


# ---------------------------------------------------------------------------
# Sampling
# ---------------------------------------------------------------------------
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
    # one contiguous array per coordinate and preallocated buffers: the squared distance is the same
    # sum (dx^2 + dy^2) + dz^2 an einsum over the coordinates makes, at a fifth of its cost
    coords = [np.ascontiguousarray(points[..., c]) for c in range(3)]
    d, tmp = np.empty((g, m), np.float32), np.empty((g, m), np.float32)
    for s in range(k):
        idx[:, s] = cur
        for c, pc in enumerate(coords):
            np.subtract(pc, pc[rows, cur][:, None], out=tmp)
            if c == 0:
                np.multiply(tmp, tmp, out=d)
            else:
                np.multiply(tmp, tmp, out=tmp)
                np.add(d, tmp, out=d)
        np.minimum(dist, d, out=dist, where=valid)
        cur = np.argmax(dist, axis=1)
    return idx


# ---------------------------------------------------------------------------
# Camera
# ---------------------------------------------------------------------------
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


def back_project_pixel(depth: np.ndarray, intrinsics: np.ndarray, uv) -> np.ndarray | None:
    """The camera-frame point [m] of the pixel nearest ``uv`` = (column, row); None off the image or without depth."""
    u, v = int(round(float(uv[0]))), int(round(float(uv[1])))
    h, w = depth.shape
    if not (0 <= v < h and 0 <= u < w) or not depth[v, u] > 0:
        return None
    z = float(depth[v, u])
    kk = intrinsics
    return np.array([(u - kk[0, 2]) * z / kk[0, 0], (v - kk[1, 2]) * z / kk[1, 1], z])


# ---------------------------------------------------------------------------
# Surfaces
# ---------------------------------------------------------------------------
def unit(v: np.ndarray) -> np.ndarray:
    """``v`` scaled to unit length along its last axis (zero vectors stay zero)."""
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def pca_normals(points: np.ndarray, tree, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (smallest PCA axis of the k nearest points), facing the camera.

    Returns the (N, 3) normals and the (N, k) sorted neighbour distances.
    """
    if len(points) == 0:
        return points.reshape(0, 3), np.zeros((0, k))
    k = min(k, len(points))
    dist, nb = tree.query(points, k=k)
    nb = nb.reshape(len(points), k)
    dist = dist.reshape(len(points), k)
    q = points[nb]
    q = q - q.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", q, q)
    normals = np.linalg.eigh(cov)[1][:, :, 0]
    flip = (normals * points).sum(axis=1) > 0  # camera at the origin
    normals[flip] *= -1.0
    return normals, dist


def ransac_plane(points: np.ndarray, rng: np.random.Generator, iters: int, thresh: float,
                 normal_ok=None, sample: int = 2000, tight: float | None = None):
    """Largest plane by RANSAC, refined by iterated least squares.

    Hypotheses are scored by inlier count (``|distance| < thresh``) on a
    subsample; the winner is refitted three times on its inliers with a
    shrinking band (thresh, 0.75 thresh, 0.6 thresh), which removes the tilt a
    noisy 3-point sample leaves. With ``tight`` [m] hypotheses are scored with
    that band (MSAC's truncated quadratic), and the winner is moved onto the
    densest 1 mm slice of its inliers and refitted with bands shrinking to
    ``tight``: two parallel surfaces closer than ``thresh`` (a tray floor
    10 mm above the table) otherwise give one tilted plane between them.

    Returns ``(normal, offset, inlier_mask, noise)`` with ``normal . p + offset
    = 0`` on the plane, ``offset >= 0`` (the camera origin on the positive
    side) and ``noise`` a robust (MAD) standard deviation of the inlier
    distances [m]; or None when no admissible plane exists.
    """
    n = len(points)
    if n < 3:
        return None
    tri = rng.integers(0, n, size=(iters, 3))
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    nrm = np.cross(b - a, c - a)
    length = np.linalg.norm(nrm, axis=1)
    good = length > 1e-12
    nrm = nrm / np.where(good, length, 1.0)[:, None]
    if normal_ok is not None:
        good &= normal_ok(nrm)
    if not good.any():
        return None
    off = -(nrm * a).sum(axis=1)
    sub = points if n <= sample else points[rng.choice(n, sample, replace=False)]
    if tight is None:
        counts = (np.abs(sub @ nrm.T + off) < thresh).sum(axis=0)
    else:  # MSAC: a truncated quadratic prefers the flattest of the samples on one surface
        counts = np.clip(1.0 - ((sub @ nrm.T + off) / tight) ** 2, 0.0, None).sum(axis=0)
    counts[~good] = -1
    j = int(np.argmax(counts))
    normal, offset = nrm[j], float(off[j])
    if tight is None:
        bands = (thresh, 0.75 * thresh, 0.6 * thresh)
    else:
        bands = (tight, 0.75 * tight, 0.5 * tight)
        # onto the densest 1 mm slice (3-bin smoothed) within thresh
        d = points @ normal + offset
        d = d[np.abs(d) < thresh]
        hist, edges = np.histogram(d, bins=max(3, int(round(2 * thresh / 0.001))), range=(-thresh, thresh))
        j = int(np.argmax(np.convolve(hist, np.ones(3), mode="same")))
        offset -= 0.5 * (edges[j] + edges[j + 1])
    for band in bands:
        inl = np.abs(points @ normal + offset) < band
        if inl.sum() < 3:
            break
        centre = points[inl].mean(axis=0)
        cand = np.linalg.svd(points[inl] - centre, full_matrices=False)[2][2]
        if normal_ok is not None and not normal_ok(cand[None])[0]:
            break
        normal, offset = cand, -float(cand @ centre)
    if offset < 0:
        normal, offset = -normal, -offset
    dist = points @ normal + offset
    inl = np.abs(dist) < thresh
    if inl.sum() < 3:
        return None
    core = np.abs(dist) < (thresh if tight is None else min(tight, thresh))
    noise = 1.4826 * float(np.median(np.abs(dist[core if core.sum() >= 3 else inl])))
    return normal, offset, inl, noise


# ---------------------------------------------------------------------------
# Regions
# ---------------------------------------------------------------------------
def workspace_mask(frame, points_cam: np.ndarray) -> np.ndarray:
    """(N,) bool: points inside the frame's workspace, if it names one.

    ``frame.meta["workspace"]`` = (lo (3,), hi (3,)[, planes (P, 4)]) in the world
    frame: the known bin interior that every bin-picking cell crops to (cell
    geometry, not ground truth about the objects), a box and optionally
    half-spaces ``n . p + d >= 0`` (a tray's sloped walls). All points count
    when it is absent. ``frame`` needs ``meta`` and ``T_world_cam``.
    """
    box = frame.meta.get("workspace") if frame.meta else None
    if box is None or len(points_cam) == 0:
        return np.ones(len(points_cam), dtype=bool)
    lo, hi = (np.asarray(b, dtype=np.float64) for b in box[:2])
    T = frame.T_world_cam
    p = points_cam @ T[:3, :3].T + T[:3, 3]
    inside = np.all((p >= lo) & (p <= hi), axis=1)
    if len(box) > 2 and box[2] is not None:
        planes = np.asarray(box[2], dtype=np.float64).reshape(-1, 4)
        inside &= np.all(p @ planes[:, :3].T + planes[:, 3] >= 0.0, axis=1)
    return inside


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
