"""Collision filtering of grasp candidates against the *observed* point cloud.

This is the deployable filter of the paper's pipeline (step 3 of a cycle): it
sees only the depth image, never the simulator's ground truth.
"""

from __future__ import annotations

import numpy as np

from grare_sim.geometry.pointcloud import voxel_grid
from grare_sim.robots.gripper_boxes import coords_in_hand, hand_reach
from grare_sim.robots.spec import GripperSpec, RobotSpec, get_gripper
from grare_sim.types import GraspCandidates

VOXEL = 0.004  # m
TOLERANCE = 0.003  # m of depth noise forgiven at box faces
_SLACK = 0.001  # m: the reach test is wider than the boxes, so it never decides a point near a face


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
    R, t = cands.rotations, cands.translations
    back, side = hand_reach(g, cands.widths)
    for s in range(0, k, chunk):
        sl = slice(s, min(k, s + chunk))
        Rc, tip = R[sl], cands.depths[sl]
        # grasp-frame coordinates p_g = R^T p - R^T t, one matrix product per axis for the chunk: (N, C)
        tR = np.einsum("ki,kij->kj", t[sl], Rc)
        x, y, z = (pts @ Rc[:, :, j].T - tR[:, j] for j in range(3))
        # the boxes' full test only where a box can be (within reach behind the tips and to the side)
        near = np.flatnonzero((x < tip + _SLACK) & (x > tip - back - _SLACK) & (np.abs(y) < side[sl] + _SLACK))
        col = near % x.shape[1]
        hit = coords_in_hand(g, x.ravel()[near], y.ravel()[near], z.ravel()[near], tip[col],
                             cands.widths[sl][col], tol)
        out[s + col[hit]] = True
    return out
