"""The static cell (table, bins) with the robot attached, as an MjSpec."""

from __future__ import annotations

import numpy as np

from grare_sim.paths import ASSETS
from grare_sim.sim import robot

CELL_XML = ASSETS / "cell" / "cell.xml"

# Interiors of the two bins in the world frame [m]: (x_min, x_max, y_min, y_max, floor_z).
# Must agree with assets/cell/cell.xml.
# GRASP_BIN is the tray's flat floor (objects are dropped and placed over it).
GRASP_BIN = (0.27 - 0.100, 0.27 + 0.100, -0.120, 0.120, 0.010)
PLACE_BIN = (-0.02 - 0.120, -0.02 + 0.120, 0.30 - 0.120, 0.30 + 0.120, 0.010)
GRASP_BIN_WALL_TOP = 0.055
GRASP_BIN_FLARE = 0.045  # m: 45-degree walls reach this far out beyond the floor at their top
# An object is "in the grasping bin" anywhere over the tray, flared walls included.
GRASP_BIN_TRAY = (GRASP_BIN[0] - GRASP_BIN_FLARE, GRASP_BIN[1] + GRASP_BIN_FLARE,
                  GRASP_BIN[2] - GRASP_BIN_FLARE, GRASP_BIN[3] + GRASP_BIN_FLARE, GRASP_BIN[4])
PLACE_BIN_WALL_TOP = 0.07
# Static collision geoms that make up the cell (for labels and planning margins).
STATIC_BODIES = ("table", "grasp_bin", "place_bin")


def cell_spec():
    """MjSpec of the cell with the UR3 + 2F-85 mounted at the world origin."""
    import mujoco

    cell = mujoco.MjSpec.from_file(str(CELL_XML))
    cell.attach(robot.robot_spec(), prefix=robot.ROBOT_PREFIX, site=cell.site("robot_mount"))
    return cell


def grasp_workspace(wall_clearance: float = 0.008) -> tuple:
    """The grasping tray's interior for detectors to crop to (``RGBDFrame.meta["workspace"]``).

    Returns ``(lo, hi, planes)``: a world AABB over the tray's opening and (4, 4) rows
    ``[n, d]`` of its flared walls, a point ``p`` being inside where ``n . p + d >= 0`` for
    every row: at least ``wall_clearance`` [m] above each wall's inner face (wall points
    themselves, with depth noise, stay out; objects resting on a wall stay in).
    """
    x0, x1, y0, y1, floor = GRASP_BIN
    f = GRASP_BIN_FLARE
    lo = np.array([x0 - f, y0 - f, floor - 0.005])
    hi = np.array([x1 + f, y1 + f, GRASP_BIN_WALL_TOP + 0.2])
    s = np.sqrt(0.5)
    rows = []
    for n, p0 in (((-s, 0, s), (x1, 0, floor)), ((s, 0, s), (x0, 0, floor)),
                  ((0, -s, s), (0, y1, floor)), ((0, s, s), (0, y0, floor))):
        n = np.array(n)
        rows.append([*n, -float(n @ np.array(p0)) - wall_clearance])
    return lo, hi, np.array(rows)


def in_region(p, region, z_max: float = 1.0) -> bool:
    """Whether world point p lies inside a bin interior column."""
    x0, x1, y0, y1, z0 = region
    return bool(x0 <= p[0] <= x1 and y0 <= p[1] <= y1 and z0 - 0.02 <= p[2] <= z_max)
