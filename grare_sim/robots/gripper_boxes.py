"""A parallel-jaw gripper as boxes in the grasp frame, from its :class:`~grare_sim.robots.spec.GripperSpec`.

The grasp frame is that of :mod:`grare_sim.types` (x = approach, y = closing, z = height); a grasp's
TCP lies at ``x = depth``. Each finger is a box from the TCP back ``finger_length`` along -x, beside
the jaw opening (``|y|`` in (w/2, w/2 + finger_thickness)), ``|z| < finger_height / 2``; the pads are
its last ``pad_length`` (the closing region); the palm is a box behind the fingers; the wrist camera's
housing a box beside the palm. Every user of the gripper's shape (the labels, the detectors, the cloud
filter, the viewer) takes it from here, for the gripper it is given.

Boxes are ``(centre (K, 3), half extents (K, 3))`` in the grasp frame [m].
"""

from __future__ import annotations

import numpy as np

from grare_sim.robots.spec import GripperSpec

Box = tuple[np.ndarray, np.ndarray]


def preshape_width(gripper: GripperSpec, widths) -> np.ndarray:
    """(K,) jaw opening during the approach: the candidate's width plus ``preshape_margin``, at most the stroke."""
    return np.minimum(gripper.max_width, np.asarray(widths, dtype=np.float64) + gripper.preshape_margin)


def gripper_boxes(gripper: GripperSpec, widths, depths, sweep=None) -> dict[str, Box]:
    """The gripper's collision boxes along its approach, in the grasp frame.

    Args:
        gripper: the gripper.
        widths, depths: (K,) closing width and depth [m].
        sweep: (K,) approach length the palm and camera are swept back over
            [m]; ``pregrasp_offset`` when None (a halted approach is shorter).

    Returns:
        dict name -> box for ``finger_pos`` (+y), ``finger_neg`` (-y) at the
        closing width, ``preshape_pos`` / ``preshape_neg`` at the pre-shaped
        opening of the approach, ``palm`` (palm swept back over the approach,
        widened to the pre-shaped fingers where they reach beyond it) and
        ``camera`` (the wrist camera's housing, swept too).
    """
    g = gripper
    k = len(widths)
    sweep = np.full(k, g.pregrasp_offset) if sweep is None else np.asarray(sweep, dtype=np.float64)
    open_w = preshape_width(g, widths)
    fx = depths - g.finger_length / 2
    f_half = np.tile([g.finger_length / 2, g.finger_thickness / 2, g.finger_height / 2], (k, 1))
    palm_len = g.palm_length + sweep
    palm_half = np.stack([palm_len / 2, np.maximum(g.palm_half_y, open_w / 2 + g.finger_thickness),
                          np.full(k, g.palm_half_z)], axis=1)
    palm_c = np.stack([depths - g.finger_length - palm_len / 2, np.zeros(k), np.zeros(k)], axis=1)
    zero = np.zeros(k)
    cam_half = np.stack([g.camera_half[0] + sweep / 2, np.full(k, g.camera_half[1]), np.full(k, g.camera_half[2])],
                        axis=1)
    cam_c = np.stack([depths - g.camera_back - sweep / 2, zero, np.full(k, -g.camera_side)], axis=1)
    out = {}
    for name, w in (("finger", widths), ("preshape", open_w)):
        fy = w / 2 + g.finger_thickness / 2
        out[f"{name}_pos"] = (np.stack([fx, fy, zero], axis=1), f_half)
        out[f"{name}_neg"] = (np.stack([fx, -fy, zero], axis=1), f_half)
    out["palm"] = (palm_c, palm_half)
    out["camera"] = (cam_c, cam_half)
    return out


def jaws_box(gripper: GripperSpec, widths, depths) -> Box:
    """The space between the pre-shaped fingers (finger length x pre-shaped opening x finger height)."""
    g = gripper
    k = len(depths)
    open_w = preshape_width(g, widths)
    c = np.stack([depths - g.finger_length / 2, np.zeros(k), np.zeros(k)], axis=1)
    h = np.stack([np.full(k, g.finger_length / 2), open_w / 2, np.full(k, g.finger_height / 2)], axis=1)
    return c, h


def fingers_box(gripper: GripperSpec, widths, depths) -> Box:
    """One box enclosing both pre-shaped fingers, the pads and the closing region between them."""
    g = gripper
    k = len(depths)
    c = np.stack([depths - g.finger_length / 2, np.zeros(k), np.zeros(k)], axis=1)
    h = np.stack([np.full(k, g.finger_length / 2), preshape_width(g, widths) / 2 + g.finger_thickness,
                  np.full(k, max(g.finger_height, g.pad_height) / 2)], axis=1)
    return c, h


def pad_region(gripper: GripperSpec, x, z, depths) -> np.ndarray:
    """Bool: grasp-frame points (coordinates ``x``, ``z``) within the pads' footprint along x and z
    (``depths`` broadcast against them); the closing width is the caller's ``|y|`` test."""
    g = gripper
    return (x > depths - g.pad_length) & (x < depths) & (np.abs(z) < g.pad_height / 2)


def points_in_hand(gripper: GripperSpec, local, depths, widths, tol: float) -> np.ndarray:
    """Bool (..., N): grasp-frame points ``local`` (..., N, 3) inside the fingers at the closing width, the
    palm or the camera housing of the gripper at the grasp pose (no approach sweep), each box shrunk by
    ``tol`` (the back of the palm excepted); ``depths`` and ``widths`` broadcast as (..., 1)."""
    return coords_in_hand(gripper, local[..., 0], local[..., 1], local[..., 2], depths, widths, tol)


def coords_in_hand(gripper: GripperSpec, x, y, z, depths, widths, tol: float) -> np.ndarray:
    """:func:`points_in_hand` on the grasp-frame coordinates given apart (``x``, ``y``, ``z`` and
    ``depths``, ``widths`` broadcast together)."""
    g = gripper
    y, z_abs = np.abs(y), np.abs(z)
    tip, hw = depths, widths / 2
    finger = ((x > tip - g.finger_length + tol) & (x < tip - tol) & (y > hw + tol)
              & (y < hw + g.finger_thickness - tol) & (z_abs < g.finger_height / 2 - tol))
    palm_x1 = tip - g.finger_length
    palm = ((x > palm_x1 - g.palm_length) & (x < palm_x1 - tol) & (y < g.palm_half_y - tol)
            & (z_abs < g.palm_half_z - tol))
    cam_x = tip - g.camera_back
    hx, hy, hz = g.camera_half
    camera = ((np.abs(x - cam_x) < hx - tol) & (y < hy - tol) & (np.abs(z + g.camera_side) < hz - tol))
    return finger | palm | camera


def hand_reach(gripper: GripperSpec, widths) -> tuple[float, np.ndarray]:
    """How far behind the fingertips (along -x) and how far to either side (``|y|``, per width) any
    box of :func:`points_in_hand` reaches [m]: a point outside lies in no box."""
    g = gripper
    back = max(g.finger_length + g.palm_length, g.camera_back + g.camera_half[0])
    side = np.maximum(np.maximum(np.asarray(widths) / 2 + g.finger_thickness, g.palm_half_y), g.camera_half[1])
    return back, side


def hand_corners(gripper: GripperSpec, p0, a, y, z, tcp, yc, width) -> np.ndarray:
    """(K, 20, 3) corners of both fingers (8 each) and of the palm's front face (4), in the frame of ``p0``.

    Args:
        p0: (K, 3) grasp frame origins; a, y, z: (K, 3) its approach, closing and height axes.
        tcp: (K,) TCP along ``a``; yc: (K,) the hand's centre along ``y``; width: (K,) jaw opening [m].
    """
    g = gripper
    hf, L, T = g.finger_height / 2, g.finger_length, g.finger_thickness
    xs, ys, zs = [], [], []
    for side in (-1.0, 1.0):
        for dy in (0.0, T):
            for dx in (0.0, -L):
                for dz in (-hf, hf):
                    xs.append(tcp + dx)
                    ys.append(yc + side * (width / 2 + dy))
                    zs.append(np.full(len(tcp), dz))
    for dy in (-g.palm_half_y, g.palm_half_y):
        for dz in (-g.palm_half_z, g.palm_half_z):
            xs.append(tcp - L)
            ys.append(yc + dy)
            zs.append(np.full(len(tcp), dz))
    X, Y, Z = (np.stack(v, axis=1)[..., None] for v in (xs, ys, zs))
    return p0[:, None, :] + X * a[:, None, :] + Y * y[:, None, :] + Z * z[:, None, :]
