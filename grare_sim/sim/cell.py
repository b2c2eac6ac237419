"""The static cell (table, bins) with the robot attached, and the bins' geometry read from it.

Bin geometry comes from named sites and geoms of the compiled cell (the robot spec names
them): a box site per bin (centre at the floor's top, half sizes along x and y) and the
wall geoms. ``GRASP_BIN``, ``PLACE_BIN`` and the other constants below are read the first
time they are used.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from grare_sim.robots import UR3_2F85, RobotSpec

CELL_XML = UR3_2F85.cell_xml
# Static collision geoms that make up the cell (for labels and planning margins).
STATIC_BODIES = UR3_2F85.static_bodies


@dataclass(frozen=True)
class CellGeometry:
    """Interiors of the two bins in the world frame [m]: (x_min, x_max, y_min, y_max, floor_z)."""

    grasp_bin: tuple  # the tray's flat floor (objects are dropped and placed over it)
    grasp_bin_wall_top: float
    grasp_bin_flare: float  # 45-degree walls reach this far out beyond the floor at their top
    grasp_bin_tray: tuple  # anywhere over the tray, flared walls included
    place_bin: tuple
    place_bin_wall_top: float


def _box_corners(model, data, g: int) -> np.ndarray:
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    return (signs * model.geom_size[g]) @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]


def _interior(model, data, site: str) -> tuple:
    s = model.site(site).id
    c, h = data.site_xpos[s], model.site_size[s]
    return (float(c[0] - h[0]), float(c[0] + h[0]), float(c[1] - h[1]), float(c[1] + h[1]), float(c[2]))


@functools.cache
def cell_geometry(spec: RobotSpec = UR3_2F85) -> CellGeometry:
    """The bins of ``spec``'s cell, read from the compiled cell model (no robot needed).

    Wall heights and the tray's flare are rounded to 0.1 mm: they come out of a rotated
    plank's corners, whose sizes cell.xml gives to 10 micrometres (0.03536 for 0.05 / sqrt 2)."""
    import mujoco

    model = mujoco.MjSpec.from_file(str(spec.cell_xml)).compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    grasp = _interior(model, data, spec.grasp_bin_site)
    place = _interior(model, data, spec.place_bin_site)
    # the +x wall's highest corner is the top of its inner face
    px = _box_corners(model, data, model.geom(spec.grasp_bin_walls[0]).id)
    top = px[np.argmax(px[:, 2])]
    wall_top, flare = round(float(top[2]), 4), round(float(top[0]) - grasp[1], 4)
    tray = (grasp[0] - flare, grasp[1] + flare, grasp[2] - flare, grasp[3] + flare, grasp[4])
    place_top = max(float(_box_corners(model, data, model.geom(w).id)[:, 2].max()) for w in spec.place_bin_walls)
    return CellGeometry(grasp, wall_top, flare, tray, place, round(place_top, 4))


_CONSTANTS = {"GRASP_BIN": "grasp_bin", "PLACE_BIN": "place_bin", "GRASP_BIN_WALL_TOP": "grasp_bin_wall_top",
              "GRASP_BIN_FLARE": "grasp_bin_flare", "GRASP_BIN_TRAY": "grasp_bin_tray",
              "PLACE_BIN_WALL_TOP": "place_bin_wall_top"}


def __getattr__(name: str):
    if name in _CONSTANTS:
        return getattr(cell_geometry(), _CONSTANTS[name])
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def cell_spec(spec: RobotSpec = UR3_2F85):
    """MjSpec of the cell with the robot (default: the UR3 + 2F-85) mounted at the world origin."""
    return spec.cell_mjspec()


def grasp_workspace(wall_clearance: float = 0.008, spec: RobotSpec = UR3_2F85) -> tuple:
    """The grasping tray's interior for detectors to crop to (``RGBDFrame.meta["workspace"]``).

    Returns ``(lo, hi, planes)``: a world AABB over the tray's opening and (4, 4) rows
    ``[n, d]`` of its flared walls, a point ``p`` being inside where ``n . p + d >= 0`` for
    every row: at least ``wall_clearance`` [m] above each wall's inner face (wall points
    themselves, with depth noise, stay out; objects resting on a wall stay in).
    """
    geo = cell_geometry(spec)
    x0, x1, y0, y1, floor = geo.grasp_bin
    f = geo.grasp_bin_flare
    lo = np.array([x0 - f, y0 - f, floor - 0.005])
    hi = np.array([x1 + f, y1 + f, geo.grasp_bin_wall_top + 0.2])
    s = np.sqrt(0.5)
    rows = []
    for n, p0 in (((-s, 0, s), (x1, 0, floor)), ((s, 0, s), (x0, 0, floor)),
                  ((0, -s, s), (0, y1, floor)), ((0, s, s), (0, y0, floor))):
        nv = np.array(n)
        rows.append([*nv, -float(nv @ np.array(p0)) - wall_clearance])
    return lo, hi, np.array(rows)


def in_region(p, region, z_max: float = 1.0) -> bool:
    """Whether world point p lies inside a bin interior column."""
    x0, x1, y0, y1, z0 = region
    return bool(x0 <= p[0] <= x1 and y0 <= p[1] <= y1 and z0 - 0.02 <= p[2] <= z_max)
