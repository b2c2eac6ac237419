"""Placement: the release pose over the placement bin for the object in the hand."""

from __future__ import annotations

import numpy as np

from grare_sim.errors import PlanningError
from grare_sim.loop.config import DEFAULT_LOOP, LoopConfig

# release spots over the placement bin (offsets from its centre [m]), tried in turn
PLACE_SPOTS = ((0.0, 0.0), (0.045, 0.045), (-0.045, 0.045), (0.045, -0.045), (-0.045, -0.045))
# release grid over the placement bin, nearest its centre first, and the wrist turns tried there
_PLACE_STEPS = (-0.06, -0.03, 0.0, 0.03, 0.06)
PLACE_GRID = tuple(sorted(((dx, dy) for dx in _PLACE_STEPS for dy in _PLACE_STEPS),
                          key=lambda p: (round(p[0] ** 2 + p[1] ** 2, 6), p)))
PLACE_YAWS = (0.0, np.pi / 2, -np.pi / 2)
# The transfer ends above the release pose and the hand goes straight down into the bin (and back up
# after the release): a joint-space path into the low release pose sweeps the held object through
# the bin's wall.
_BOX_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)


def solve_place(ik, place_bin: tuple, q_observe: np.ndarray, q_home: np.ndarray,
                config: LoopConfig = DEFAULT_LOOP) -> np.ndarray:
    """Arm joints with the TCP ``config.place_height`` above the placement bin's centre, approach
    pointing down."""
    x0, x1, y0, y1, floor = place_bin
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]).T  # approach down
    T[:3, 3] = [(x0 + x1) / 2, (y0 + y1) / 2, floor + config.place_height]
    res = ik.solve(T, q_observe, symmetric=True, extra_seeds=(q_home,))
    if not res.success:
        raise PlanningError("the placement pose above the placement bin is unreachable by IK: "
                            "check the robot spec's placement bin and the cell layout")
    return res.q


def object_corners(model, data, body_id: int) -> np.ndarray:
    """(8 G, 3) world corners of a body's geom bounding boxes [m]."""
    m, d = model, data
    geoms = np.flatnonzero(m.geom_bodyid == body_id)
    pts = [(m.geom_aabb[g, :3] + _BOX_SIGNS * m.geom_aabb[g, 3:]) @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
           for g in geoms]
    return np.concatenate(pts, axis=0)


def place_config(ik, checker, data, tcp_site: int, corners: np.ndarray, place_bin: tuple,
                 q_place: np.ndarray, config: LoopConfig = DEFAULT_LOOP) -> np.ndarray:
    """Release pose: the held object's lowest point ``config.release_clearance`` above the
    placement-bin floor (a drop from the fixed ``place_height`` bounces objects out of the bin;
    never below ``min_place_height``), at the first spot of a grid
    over the bin (nearest the centre first, the wrist turned 0 or +-90 degrees) where the object's
    footprint (``corners``, world) lies inside the bin's walls and the pose clears the objects
    already placed (``checker``, the object attached). If none fits, the first clear spot of
    PLACE_SPOTS, overhang or not; else ``q_place``."""
    R_tcp = data.site_xmat[tcp_site].reshape(3, 3)
    p_tcp = data.site_xpos[tcp_site]
    in_tcp = (corners - p_tcp) @ R_tcp  # corners in the TCP frame (the object is held rigidly)
    hang = float(p_tcp[2] - corners[:, 2].min())
    base = ik.fk(q_place)
    heights = [place_bin[4] + float(np.clip(hang + config.release_clearance + lift, config.min_place_height,
                                            config.place_height)) for lift in (0.0, 0.05, 0.10)]

    def clear(R, t):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        res = ik.solve(T, q_place)
        return res.q if res.success and checker.valid(res.q) else None

    for z in heights:
        for yaw in PLACE_YAWS:
            c, s_ = np.cos(yaw), np.sin(yaw)
            R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]) @ base[:3, :3]
            for dx, dy in PLACE_GRID:
                t = base[:3, 3] + [dx, dy, 0.0]
                t[2] = z
                if inside_xy(in_tcp @ R.T + t, place_bin, config.place_wall_margin):
                    q = clear(R, t)
                    if q is not None:
                        return q
    for z in heights:
        for dx, dy in PLACE_SPOTS:
            t = base[:3, 3] + [dx, dy, 0.0]
            t[2] = z
            q = clear(base[:3, :3], t)
            if q is not None:
                return q
    return q_place


def inside_xy(points: np.ndarray, region, margin: float) -> bool:
    """Whether every point's (x, y) lies inside ``region`` shrunk by ``margin``."""
    x0, x1, y0, y1 = region[:4]
    x, y = points[:, 0], points[:, 1]
    return bool(((x >= x0 + margin) & (x <= x1 - margin) & (y >= y0 + margin) & (y <= y1 - margin)).all())


def descent_line(ik, data, tcp_site: int, corners: np.ndarray, q_release: np.ndarray, rim_z: float,
                 config: LoopConfig = DEFAULT_LOOP):
    """Joint points of the straight vertical descent to ``q_release`` (``config.descent_steps``
    points): the first the pre-place pose, with the held object (``corners``, world, rigid in the
    hand) ``config.pre_place_clearance`` above ``rim_z``,
    the last ``q_release``. ``[q_release]`` when the release pose already clears the rim; None when
    IK cannot follow the line."""
    R_tcp = data.site_xmat[tcp_site].reshape(3, 3)
    in_tcp = (corners - data.site_xpos[tcp_site]) @ R_tcp
    T = ik.fk(q_release)
    lowest = float((in_tcp @ T[:3, :3].T + T[:3, 3])[:, 2].min())
    rise = rim_z + config.pre_place_clearance - lowest
    if rise <= 0.0:
        return [np.asarray(q_release, float)]
    z0 = float(T[2, 3])
    up, q = [], np.asarray(q_release, float)
    for s in np.linspace(0.0, 1.0, config.descent_steps + 1)[1:]:  # solved upwards from the release pose
        T[2, 3] = z0 + s * rise
        res = ik.solve(T, q)
        if not res.success or np.abs(res.q - q).max() > config.max_descent_jump:
            return None
        up.append(res.q)
        q = res.q
    return up[::-1] + [np.asarray(q_release, float)]
