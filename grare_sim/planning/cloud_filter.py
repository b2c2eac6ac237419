"""Collision filtering of grasp candidates against the *observed* point cloud.

This is the deployable filter of the paper's pipeline (step 3 of a cycle): it
sees only the depth image, never the simulator's ground truth.
"""

from __future__ import annotations

import numpy as np

from grare_sim.geometry.pointcloud import voxel_grid
from grare_sim.robots.gripper_boxes import points_in_hand
from grare_sim.robots.spec import GripperSpec, RobotSpec, get_gripper
from grare_sim.types import GraspCandidates

VOXEL = 0.004  # m
TOLERANCE = 0.003  # m of depth noise forgiven at box faces


def gripper_collides(points_cam: np.ndarray, cands: GraspCandidates, tol: float = TOLERANCE, chunk: int = 64, *,
                     gripper: GripperSpec | RobotSpec | str | None = None) -> np.ndarray:
    """(K,) bool: the gripper's fingers, palm or wrist-camera housing at a candidate contain observed points.

    Args:
        points_cam: (N, 3) observed points in the camera frame [m].
        cands: candidates in the camera frame.
        tol: boxes shrink by this much, so noise on a touched surface is forgiven.
        gripper: the gripper (see :func:`grare_sim.robots.spec.get_gripper`; None: the default robot's).
    """
    g = get_gripper(gripper)
    k = len(cands)
    out = np.zeros(k, dtype=bool)
    if k == 0 or len(points_cam) == 0:
        return out
    # one point (the first) per occupied 4 mm voxel
    _, first, _ = voxel_grid(points_cam, VOXEL)
    pts = points_cam[np.sort(first)]
    for s in range(0, k, chunk):
        sl = slice(s, min(k, s + chunk))
        # points in each grasp frame: p_g = R^T (p - t)
        local = np.matmul(pts[None] - cands.translations[sl, None], cands.rotations[sl])
        out[sl] = points_in_hand(g, local, cands.depths[sl, None], cands.widths[sl, None], tol).any(axis=1)
    return out
