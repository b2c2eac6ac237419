"""Bin walls in the antipodal detector's collision check.

The detector's profiles see only observed points, and an object resting on a flared wall hides
the wall under it from the camera. The wall planes that :func:`grare_sim.geometry.support.split_support`
finds are extended behind what occludes them: inside a convex bin every point below the rim lies
on the inner side of every wall, so a hand corner below a wall's top behind its plane is in the
wall (or beyond it, the wall between the jaws).
"""

from __future__ import annotations

import numpy as np

from ..robots import gripper_boxes
from ..robots.spec import GripperSpec, RobotSpec, get_gripper


def hand_corners(p0, a, y, z, tcp, yc, width, *, gripper: GripperSpec | RobotSpec | str | None = None) -> np.ndarray:
    """(K, 20, 3) corners of both fingers (8 each) and the palm's front face (4), camera frame
    (:func:`grare_sim.robots.gripper_boxes.hand_corners` of ``gripper``; None: the default robot's)."""
    return gripper_boxes.hand_corners(get_gripper(gripper), p0, a, y, z, tcp, yc, width)


def clear_of_walls(p0, a, y, z, tcp, yc, width, scene, margin, *,
                   gripper: GripperSpec | RobotSpec | str | None = None) -> np.ndarray:
    """(K,) bool: no finger or palm corner below a wall's top lies behind its plane or within
    ``margin`` of it (``scene``: :func:`~grare_sim.geometry.support.split_support`'s dict)."""
    c = hand_corners(p0, a, y, z, tcp, yc, width, gripper=gripper)
    h = c @ scene["up"] + scene["offset"] if scene["offset"] is not None else None
    ok = np.ones(len(tcp), bool)
    for n, d, top in scene["walls"]:
        bad = (c @ n + d) < margin
        if h is not None:
            bad &= h < top
        ok &= ~bad.any(axis=1)
    return ok
