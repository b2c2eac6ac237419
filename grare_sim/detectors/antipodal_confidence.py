"""Confidence of the ``antipodal`` detector's hypotheses, from observed geometry only.

Antipodality of the normals near the two jaws (or a straight silhouette there), occupancy of
the pad rectangle, approach alignment with "down", centredness, depth and how much of the
fingers lies in unseen space (see :mod:`grare_sim.detectors.antipodal`, step 6).
"""

from __future__ import annotations

import numpy as np

from ..robots.spec import GripperSpec, RobotSpec, get_gripper
from ..types import RGBDFrame
from .common import DEPTH_MAX


#: Confidence weights over the observed-geometry features (sum 1).
_WEIGHTS = {"jaws": 0.40, "occupancy": 0.15, "align": 0.10, "centred": 0.05, "depth": 0.10, "clear": 0.20}


def occluded_fraction(frame: RGBDFrame, a: np.ndarray, y: np.ndarray, z: np.ndarray,
                      tcp: np.ndarray, width: np.ndarray, behind: float = 0.005, *,
                      gripper: GripperSpec | RobotSpec | str | None = None) -> np.ndarray:
    """Share of sample points on the two fingers that lie in unseen space.

    A point is unseen when it projects outside the image or lies more than
    ``behind`` metres beyond the observed surface at its pixel: the observed
    cloud cannot rule out a collision there (the occluded side of an object).
    Inputs are camera-frame (K, 3) axes / TCPs and (K,) widths; the fingers are ``gripper``'s
    (None: the default robot's).
    """
    g = get_gripper(gripper)
    xs = np.array([0.0, -0.015, -0.03])
    zs = np.array([-0.8, 0.0, 0.8]) * g.finger_height / 2
    off_y = (width / 2 + g.finger_thickness / 2)[:, None] * np.array([1.0, -1.0])[None, :]
    p = (tcp[:, None, None, None, :]
         + xs[None, :, None, None, None] * a[:, None, None, None, :]
         + off_y[:, None, :, None, None] * y[:, None, None, None, :]
         + zs[None, None, None, :, None] * z[:, None, None, None, :]).reshape(len(tcp), -1, 3)
    K = frame.intrinsics
    h, w = frame.depth.shape
    zc = np.maximum(p[..., 2], 1e-6)
    col = np.round(K[0, 0] * p[..., 0] / zc + K[0, 2]).astype(np.int64)
    row = np.round(K[1, 1] * p[..., 1] / zc + K[1, 2]).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h) & (p[..., 2] > 0)
    d = frame.depth[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)]
    unseen = ~inside | ((d > 0) & (p[..., 2] > d + behind))
    return unseen.mean(axis=1)


def grasp_confidence(frame: RGBDFrame, X, Y, Z, hv, mi, yc, width, tcp, depth, normals, nb, a_f, y_f, z_f, p_seed, v,
                     width_margin: float, gripper: GripperSpec) -> np.ndarray:
    """(h,) confidence in [0, 1] of the kept hypotheses ``hv`` (rows of the flattened (M, O) grid).

    Args:
        frame: the observed frame (for the unseen-space test).
        X, Y, Z: (M, O, P) grasp-frame coordinates of each seed's neighbours per orientation.
        hv: (h,) kept hypotheses; mi: (h,) their seeds; yc, width, tcp, depth: (h,) their hand
            centre offset, width, TCP advance and depth [m].
        normals: (N, 3) object-cloud normals; nb: (M, P) neighbour indices (N = padding).
        a_f, y_f, z_f: (M * O, 3) grasp axes; p_seed: (M, 3) seeds; v: (3,) "down".
        width_margin: free space left on each side of the enclosed points [m].
        gripper: the hand the hypotheses are for.
    """
    H, P = X.shape[0] * X.shape[1], X.shape[2]
    hf = gripper.finger_height / 2
    Xv = X.reshape(H, P)[hv]
    Yv = Y.reshape(H, P)[hv] - yc[:, None].astype(np.float32)
    Zv = Z.reshape(H, P)[hv]
    # Neighbour normals along each kept hypothesis' closing axis.
    half_in = (width / 2 - width_margin)[:, None]
    close = (np.abs(Zv) < hf) & (Xv <= tcp[:, None]) & (np.abs(Yv) < width[:, None] / 2)
    n_close = close.sum(1)
    nh = len(hv)
    enclosed = np.flatnonzero(close)  # ~10 % of the (h, P) points
    row = enclosed // P
    # n . y per enclosed neighbour, as three products summed in order (einsum's own sum, without its
    # slow loop), each normal component gathered on its own; elsewhere 1, which the jaw masks below
    # turn into +0 in either sign (only enclosed points are ever counted)
    ncols = np.ascontiguousarray(np.vstack([normals, np.zeros((1, 3))]).astype(np.float32).T)  # (3, N + 1)
    nb_e = nb[mi[row], enclosed - row * P]  # neighbour rows of the enclosed points
    yv = y_f[hv].astype(np.float32)[row]
    ny_e = ncols[0][nb_e] * yv[:, 0]
    ny_e += ncols[1][nb_e] * yv[:, 1]
    ny_e += ncols[2][nb_e] * yv[:, 2]
    ny = np.ones((nh, P), np.float32)
    ny.reshape(-1)[enclosed] = ny_e
    # (a) Normals near each jaw facing that jaw (seen where the sides are visible).
    right = close & (Yv > half_in - 0.006)
    left = close & (Yv < -(half_in - 0.006))
    s_r = (np.clip(ny, 0, 1) * right).sum(1) / np.maximum(right.sum(1), 1)
    s_l = (np.clip(-ny, 0, 1) * left).sum(1) / np.maximum(left.sum(1), 1)
    # (b) Silhouette at each jaw: the outermost enclosed point per height
    # slice should not move along the closing axis (contact face parallel
    # to the pad); a slanted edge or a corner makes it drift.
    # (b) and (c) scatter the enclosed points only (extremes and occupancy: no order to keep)
    nz = 4
    y_c = Yv.reshape(-1)[enclosed]
    zb = np.clip(((Zv.reshape(-1)[enclosed] + hf) / (2 * hf) * nz).astype(np.int32), 0, nz - 1)
    cell_c = row * nz + zb
    ext_r = np.full(nh * nz, -np.inf, np.float32)
    ext_l = np.full(nh * nz, np.inf, np.float32)
    np.maximum.at(ext_r, cell_c, y_c)
    np.minimum.at(ext_l, cell_c, y_c)
    ext_r2, ext_l2 = ext_r.reshape(nh, nz), ext_l.reshape(nh, nz)
    seen = np.isfinite(ext_r2)
    n_seen = seen.sum(1)
    drift_r = np.where(seen, ext_r2, -np.inf).max(1) - np.where(seen, ext_r2, np.inf).min(1)
    drift_l = np.where(seen, ext_l2, -np.inf).max(1) - np.where(seen, ext_l2, np.inf).min(1)
    slice_h = 2 * hf * np.maximum(n_seen - 1, 1) / nz
    tilt_r = np.degrees(np.arctan2(drift_r, slice_h))
    tilt_l = np.degrees(np.arctan2(drift_l, slice_h))
    e_r = np.where(n_seen >= 2, np.clip(1 - (tilt_r - 10.0) / 20.0, 0, 1), 0.5)
    e_l = np.where(n_seen >= 2, np.clip(1 - (tilt_l - 10.0) / 20.0, 0, 1), 0.5)
    jaws = np.sqrt(np.maximum(s_r, e_r) * np.maximum(s_l, e_l))
    # (c) Occupancy of the pad rectangle (span x pad height, 5 mm cells).
    ny_cells = np.maximum(np.ceil(2 * half_in[:, 0] / 0.005 - 1e-6), 1).astype(np.int32)
    yc_idx = np.minimum(np.maximum(((y_c + half_in[row, 0]) / 0.005).astype(np.int32), 0), ny_cells[row] - 1)
    occupied = np.zeros(nh * 64 * nz, bool)
    occupied[(row * 64 + yc_idx) * nz + zb] = True
    occupancy = occupied.reshape(nh, -1).sum(1) / (ny_cells * nz)
    align = np.clip((a_f[hv] @ v - 0.5) / 0.5, 0.0, 1.0)
    mean_y = (Yv * close).sum(1) / np.maximum(n_close, 1)
    centred = 1.0 - np.clip(np.abs(mean_y) / np.maximum(half_in[:, 0], 1e-3), 0.0, 1.0)
    clear = 1.0 - occluded_fraction(frame, a_f[hv], y_f[hv], z_f[hv],
                                    p_seed[mi] + (tcp[:, None] * a_f[hv] + yc[:, None] * y_f[hv]), width,
                                    gripper=gripper)
    feats = {"jaws": jaws, "occupancy": np.clip(occupancy, 0, 1), "align": align, "centred": centred,
             "depth": depth / DEPTH_MAX, "clear": clear}
    return np.asarray(sum(_WEIGHTS[k] * feats[k] for k in _WEIGHTS))
