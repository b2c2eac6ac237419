"""Bin walls in the antipodal detector's collision check (issue #16).

The detector's profiles see only observed points, and an object resting on a flared wall hides
the wall under it from the camera. The wall planes that :func:`grare_sim.geometry.support.split_support`
finds are extended behind what occludes them: inside a convex bin every point below the rim lies
on the inner side of every wall, so a hand corner below a wall's top behind its plane is in the
wall (or beyond it, the wall between the jaws).
"""

from __future__ import annotations

import numpy as np

from ..robots import robotiq_2f85 as G


def hand_corners(p0, a, y, z, tcp, yc, width) -> np.ndarray:
    """(K, 20, 3) corners of both fingers (8 each) and the palm's front face (4), camera frame."""
    hf, L, T = G.FINGER_HEIGHT / 2, G.FINGER_LENGTH, G.FINGER_THICKNESS
    xs, ys, zs = [], [], []
    for side in (-1.0, 1.0):
        for dy in (0.0, T):
            for dx in (0.0, -L):
                for dz in (-hf, hf):
                    xs.append(tcp + dx)
                    ys.append(yc + side * (width / 2 + dy))
                    zs.append(np.full(len(tcp), dz))
    for dy in (-G.PALM_HALF_Y, G.PALM_HALF_Y):
        for dz in (-G.PALM_HALF_Z, G.PALM_HALF_Z):
            xs.append(tcp - L)
            ys.append(yc + dy)
            zs.append(np.full(len(tcp), dz))
    X, Y, Z = (np.stack(v, axis=1)[..., None] for v in (xs, ys, zs))
    return p0[:, None, :] + X * a[:, None, :] + Y * y[:, None, :] + Z * z[:, None, :]


def clear_of_walls(p0, a, y, z, tcp, yc, width, scene, margin) -> np.ndarray:
    """(K,) bool: no finger or palm corner below a wall's top lies behind its plane or within
    ``margin`` of it (``scene``: :func:`~grare_sim.geometry.support.split_support`'s dict)."""
    c = hand_corners(p0, a, y, z, tcp, yc, width)
    h = c @ scene["up"] + scene["offset"] if scene["offset"] is not None else None
    ok = np.ones(len(tcp), bool)
    for n, d, top in scene["walls"]:
        bad = (c @ n + d) < margin
        if h is not None:
            bad &= h < top
        ok &= ~bad.any(axis=1)
    return ok
