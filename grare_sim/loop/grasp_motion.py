"""Grasp motion: IK for the pre-grasp pose, the straight approach and the lift of one candidate."""

from __future__ import annotations

import numpy as np

LIFT_HEIGHT = 0.15  # m, straight up after closing
APPROACH_STEPS = 6  # IK points along the straight approach
LIFT_STEPS = 4  # IK points along the lift
MAX_JOINT_JUMP = 0.5  # rad between neighbouring IK points: more is a branch switch, not a straight line
APPROACH_CLEARANCE = 0.003  # m: wrist, palm and camera keep this far from the cell on approach and lift


def grasp_poses(ik, R: np.ndarray, tcp: np.ndarray, q_seed: np.ndarray, pregrasp_offset: float):
    """``(q_pre, approach, lift)`` joint configurations for a grasp with world axes ``R`` at ``tcp``:
    the pre-grasp ``pregrasp_offset`` back along the approach (IK from ``q_seed``, either jaw
    symmetry), the straight approach to the grasp and the lift; None if any point fails."""
    approach = R[:, 0]
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = tcp - pregrasp_offset * approach
    pre = ik.solve(T, q_seed, symmetric=True)
    if not pre.success:
        return None
    R_used = ik.fk(pre.q)[:3, :3]
    line, q = [], pre.q
    for s in np.linspace(0.0, 1.0, APPROACH_STEPS + 1)[1:]:
        T[:3, :3] = R_used
        T[:3, 3] = tcp - (1.0 - s) * pregrasp_offset * approach
        res = ik.solve(T, q)
        if not res.success or np.abs(res.q - q).max() > MAX_JOINT_JUMP:
            return None
        line.append(res.q)
        q = res.q
    lift = []
    for s in np.linspace(0.0, 1.0, LIFT_STEPS + 1)[1:]:
        T[:3, 3] = tcp + np.array([0.0, 0.0, s * LIFT_HEIGHT])
        res = ik.solve(T, q)
        if not res.success or np.abs(res.q - q).max() > MAX_JOINT_JUMP:
            return None
        lift.append(res.q)
        q = res.q
    return pre.q, line, lift
