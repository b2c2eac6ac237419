"""The gripper's collision boxes against the static cell (``pad`` labels): the guarded approach's halt and
the separating-axis test. The boxes themselves are :mod:`grare_sim.robots.gripper_boxes`'s."""

from __future__ import annotations

import numpy as np

from grare_sim.robots.gripper_boxes import gripper_boxes
from grare_sim.robots.spec import GripperSpec

#: Penetration below which a point or box touching the gripper is not a collision [m].
COLLISION_TOL = 0.001
#: Precision of the guarded-approach halt found by bisection [m].
GUARD_TOL = 1.0e-4


def _guard_shift(gripper: GripperSpec, rot_w, t_w, widths, depths, static_boxes,
                 slack: float | None = None) -> np.ndarray:
    """(K,) how far back along -x a guarded approach halts on the static cell [m].

    0 where the gripper clears the cell at the grasp pose; the smallest shift
    (to within GUARD_TOL, rounded up) that clears it where that is at most
    ``slack`` (the gripper's ``guard_slack`` when None); inf where even ``slack``
    does not (a collision). The swept palm and camera keep their back end (the
    pre-grasp pose): their sweep shortens by the shift.
    """
    slack = gripper.guard_slack if slack is None else slack
    k = len(t_w)
    shift = np.zeros(k)

    def hits(idx, s):
        boxes = gripper_boxes(gripper, widths[idx], depths[idx], gripper.pregrasp_offset - s)
        return _static_collision(rot_w[idx], t_w[idx] - s[:, None] * rot_w[idx, :, 0], boxes, static_boxes)

    idx = np.flatnonzero(hits(np.arange(k), np.zeros(k)))
    if len(idx) == 0:
        return shift
    far = hits(idx, np.full(len(idx), slack))
    shift[idx[far]] = np.inf
    idx = idx[~far]
    lo, hi = np.zeros(len(idx)), np.full(len(idx), slack)
    while len(idx) and (hi - lo).max() > GUARD_TOL:
        mid = (lo + hi) / 2
        h = hits(idx, mid)
        lo, hi = np.where(h, mid, lo), np.where(h, hi, mid)
    shift[idx] = hi
    return shift


def obb_overlap(c_a, r_a, h_a, c_b, r_b, h_b) -> np.ndarray:
    """Separating-axis overlap test of oriented boxes A (batched) and one box B.

    Args:
        c_a: (M, 3) centres, r_a: (M, 3, 3) axes as columns, h_a: (M, 3) half
            extents of boxes A [m].
        c_b: (3,), r_b: (3, 3), h_b: (3,) the same for box B.

    Returns:
        (M,) bool, True where the boxes overlap (touching counts as overlap).
    """
    rot = np.einsum("mji,jk->mik", r_a, r_b)  # B axes in A's frame
    t = np.einsum("mji,mj->mi", r_a, c_b - c_a)
    ab = np.abs(rot) + 1e-12
    sep = np.zeros(len(c_a), dtype=bool)
    for i in range(3):  # A's face axes
        sep |= np.abs(t[:, i]) > h_a[:, i] + ab[:, i, :] @ h_b
    for j in range(3):  # B's face axes
        ra = np.einsum("mi,mi->m", h_a, ab[:, :, j])
        sep |= np.abs(np.einsum("mi,mi->m", t, rot[:, :, j])) > ra + h_b[j]
    for i in range(3):  # edge-edge cross axes
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            ra = h_a[:, i1] * ab[:, i2, j] + h_a[:, i2] * ab[:, i1, j]
            rb = h_b[j1] * ab[:, i, j2] + h_b[j2] * ab[:, i, j1]
            sep |= np.abs(t[:, i2] * rot[:, i1, j] - t[:, i1] * rot[:, i2, j]) > ra + rb
    return ~sep


def _static_collision(rot_w, t_w, boxes, static_boxes) -> np.ndarray:
    """(K,) bool: any gripper box overlaps a static cell box by more than the tolerance."""
    k = len(t_w)
    hit = np.zeros(k, dtype=bool)
    for c_loc, half in boxes.values():
        c_w = t_w + np.einsum("kij,kj->ki", rot_w, c_loc)
        h = np.maximum(half - COLLISION_TOL, 0.0)
        for T_world_box, h_b in static_boxes:
            T_world_box = np.asarray(T_world_box, dtype=np.float64)
            hit |= obb_overlap(c_w, rot_w, h, T_world_box[:3, 3], T_world_box[:3, :3], np.asarray(h_b, float))
    return hit
