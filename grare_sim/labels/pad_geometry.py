"""The 2F-85's collision boxes in the grasp frame and their tests against the static cell (``pad`` labels)."""

from __future__ import annotations

import numpy as np

from grare_sim.robots import robotiq_2f85 as g
from grare_sim.loop.execution import GUARD_SLACK, PRESHAPE_MARGIN

#: Penetration below which a point or box touching the gripper is not a collision [m].
COLLISION_TOL = 0.001
#: Precision of the guarded-approach halt found by bisection [m].
GUARD_TOL = 1.0e-4


def preshape_width(widths) -> np.ndarray:
    """(K,) jaw opening during the approach: the candidate's width plus PRESHAPE_MARGIN, at most the stroke."""
    return np.minimum(g.MAX_WIDTH, np.asarray(widths, dtype=np.float64) + PRESHAPE_MARGIN)


def _gripper_boxes(widths, depths, sweep=None):
    """Collision boxes of the 2F-85 in the grasp frame.

    Args:
        widths, depths: (K,) closing width and depth [m].
        sweep: (K,) approach length the palm and camera are swept back over
            [m]; PREGRASP_OFFSET when None (a halted approach is shorter).

    Returns:
        dict name -> (centre (K, 3), half extents (K, 3)) [m] for
        ``finger_pos`` (+y), ``finger_neg`` (-y) at the closing width,
        ``preshape_pos`` / ``preshape_neg`` at the pre-shaped opening of the
        approach, ``palm`` (palm swept back over the approach) and ``camera``
        (the D435 housing, swept too).
    """
    k = len(widths)
    sweep = np.full(k, g.PREGRASP_OFFSET) if sweep is None else np.asarray(sweep, dtype=np.float64)
    open_w = preshape_width(widths)
    fx = depths - g.FINGER_LENGTH / 2
    f_half = np.tile([g.FINGER_LENGTH / 2, g.FINGER_THICKNESS / 2, g.FINGER_HEIGHT / 2], (k, 1))
    palm_len = g.PALM_LENGTH + sweep
    palm_half = np.stack(
        [
            palm_len / 2,
            np.maximum(g.PALM_HALF_Y, open_w / 2 + g.FINGER_THICKNESS),
            np.full(k, g.PALM_HALF_Z),
        ],
        axis=1,
    )
    palm_c = np.stack([depths - g.FINGER_LENGTH - palm_len / 2, np.zeros(k), np.zeros(k)], axis=1)
    zero = np.zeros(k)
    # the wrist camera's housing, swept back over the approach like the palm
    cam_half = np.stack([g.CAMERA_HALF[0] + sweep / 2, np.full(k, g.CAMERA_HALF[1]), np.full(k, g.CAMERA_HALF[2])],
                        axis=1)
    cam_c = np.stack([depths - g.CAMERA_BACK - sweep / 2, zero, np.full(k, -g.CAMERA_SIDE)], axis=1)
    out = {}
    for name, w in (("finger", widths), ("preshape", open_w)):
        fy = w / 2 + g.FINGER_THICKNESS / 2
        out[f"{name}_pos"] = (np.stack([fx, fy, zero], axis=1), f_half)
        out[f"{name}_neg"] = (np.stack([fx, -fy, zero], axis=1), f_half)
    out["palm"] = (palm_c, palm_half)
    out["camera"] = (cam_c, cam_half)
    return out


def _guard_shift(rot_w, t_w, widths, depths, static_boxes, slack: float = GUARD_SLACK) -> np.ndarray:
    """(K,) how far back along -x a guarded approach halts on the static cell [m].

    0 where the gripper clears the cell at the grasp pose; the smallest shift
    (to within GUARD_TOL, rounded up) that clears it where that is at most
    ``slack``; inf where even ``slack`` does not (a collision). The swept
    palm and camera keep their back end (the pre-grasp pose): their sweep
    shortens by the shift.
    """
    k = len(t_w)
    shift = np.zeros(k)

    def hits(idx, s):
        boxes = _gripper_boxes(widths[idx], depths[idx], g.PREGRASP_OFFSET - s)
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
