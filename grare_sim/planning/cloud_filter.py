"""Collision filtering of grasp candidates against the *observed* point cloud.

This is the deployable filter of the paper's pipeline (step 3 of a cycle): it
sees only the depth image, never the simulator's ground truth.
"""

from __future__ import annotations

import numpy as np

from grare_sim.robots import robotiq_2f85 as g
from grare_sim.geometry.pointcloud import voxel_grid
from grare_sim.types import GraspCandidates

VOXEL = 0.004  # m
TOLERANCE = 0.003  # m of depth noise forgiven at box faces


def gripper_collides(points_cam: np.ndarray, cands: GraspCandidates, tol: float = TOLERANCE,
                     chunk: int = 64) -> np.ndarray:
    """(K,) bool: the 2F-85 fingers, palm or wrist-camera housing at a candidate contain observed points.

    Args:
        points_cam: (N, 3) observed points in the camera frame [m].
        cands: candidates in the camera frame.
        tol: boxes shrink by this much, so noise on a touched surface is forgiven.
    """
    k = len(cands)
    out = np.zeros(k, dtype=bool)
    if k == 0 or len(points_cam) == 0:
        return out
    # one point (the first) per occupied 4 mm voxel
    _, first, _ = voxel_grid(points_cam, VOXEL)
    pts = points_cam[np.sort(first)]
    half_w = cands.widths / 2
    for s in range(0, k, chunk):
        sl = slice(s, min(k, s + chunk))
        # points in each grasp frame: p_g = R^T (p - t)
        local = np.matmul(pts[None] - cands.translations[sl, None], cands.rotations[sl])
        x, y, z = local[..., 0], np.abs(local[..., 1]), np.abs(local[..., 2])
        tip = cands.depths[sl, None]
        hw = half_w[sl, None]
        finger = ((x > tip - g.FINGER_LENGTH + tol) & (x < tip - tol) & (y > hw + tol)
                  & (y < hw + g.FINGER_THICKNESS - tol) & (z < g.FINGER_HEIGHT / 2 - tol))
        palm_x1 = tip - g.FINGER_LENGTH
        palm = ((x > palm_x1 - g.PALM_LENGTH) & (x < palm_x1 - tol) & (y < g.PALM_HALF_Y - tol)
                & (z < g.PALM_HALF_Z - tol))
        cam_x = tip - g.CAMERA_BACK
        hx, hy, hz = g.CAMERA_HALF
        camera = ((np.abs(x - cam_x) < hx - tol) & (y < hy - tol)
                  & (np.abs(local[..., 2] + g.CAMERA_SIDE) < hz - tol))
        out[sl] = (finger | palm | camera).any(axis=1)
    return out
