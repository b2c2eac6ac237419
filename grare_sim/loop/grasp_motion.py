"""Grasp motion: IK for the pre-grasp pose, the straight approach and the lift of one candidate."""

from __future__ import annotations

import numpy as np

from grare_sim.loop.config import DEFAULT_LOOP, LoopConfig


def grasp_poses(ik, R: np.ndarray, tcp: np.ndarray, q_seed: np.ndarray, pregrasp_offset: float,
                config: LoopConfig = DEFAULT_LOOP):
    """``(q_pre, approach, lift)`` joint configurations for a grasp with world axes ``R`` at ``tcp``:
    the pre-grasp ``pregrasp_offset`` back along the approach (IK from ``q_seed``, either jaw
    symmetry), the straight approach to the grasp (``config.approach_steps`` points) and the lift
    (``config.lift_steps`` points up to ``config.lift_height``); None if any point fails or two
    neighbouring points are more than ``config.max_joint_jump`` apart (a branch switch)."""
    approach = R[:, 0]
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = tcp - pregrasp_offset * approach
    pre = ik.solve(T, q_seed, symmetric=True)
    if not pre.success:
        return None
    R_used = ik.fk(pre.q)[:3, :3]
    line, q = [], pre.q
    for s in np.linspace(0.0, 1.0, config.approach_steps + 1)[1:]:
        T[:3, :3] = R_used
        T[:3, 3] = tcp - (1.0 - s) * pregrasp_offset * approach
        res = ik.solve(T, q)
        if not res.success or np.abs(res.q - q).max() > config.max_joint_jump:
            return None
        line.append(res.q)
        q = res.q
    lift = []
    for s in np.linspace(0.0, 1.0, config.lift_steps + 1)[1:]:
        T[:3, 3] = tcp + np.array([0.0, 0.0, s * config.lift_height])
        res = ik.solve(T, q)
        if not res.success or np.abs(res.q - q).max() > config.max_joint_jump:
            return None
        lift.append(res.q)
        q = res.q
    return pre.q, line, lift
