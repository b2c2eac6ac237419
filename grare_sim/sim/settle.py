"""Settling a scene: objects dropped (pile) or placed (packed) in the grasping bin, simulated until
they rest (see :func:`grare_sim.sim.scene.build_scene`, which caches the result)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from grare_sim.errors import ConfigError
from grare_sim.sim import cell as cellmod
from grare_sim.sim.suites import scene_rng

if TYPE_CHECKING:
    from grare_sim.sim.scene import Scene

DROP_INTERVAL = 0.25  # s between releases in a pile
SETTLE_MAX_TIME = 4.0  # s after the last release
SETTLE_LIN_SPEED = 0.01  # m/s: all objects slower than this ...
SETTLE_ANG_SPEED = 0.1  # rad/s: ... and this counts as settled


def _collision_mesh(asset):
    from grare_sim.sim import objects

    return objects.collision_mesh(asset)  # bounded LRU, shared: copy before changing it


class _NoPackedLayout(ConfigError):
    """A packed draw whose objects fit by area but not side by side."""


def _free_qpos_adr(model, body_id: int) -> int:
    return int(model.jnt_qposadr[model.body_jntadr[body_id]])


def _free_dof_adr(model, body_id: int) -> int:
    return int(model.jnt_dofadr[model.body_jntadr[body_id]])


def _lowest_offset(asset, R: np.ndarray) -> float:
    """Distance from the body origin down to the lowest point of the rotated collision mesh."""
    v = _collision_mesh(asset).vertices @ R.T
    return float(-v[:, 2].min())


def _radius_xy(asset, R: np.ndarray) -> float:
    v = _collision_mesh(asset).vertices @ R.T
    return float(np.sqrt((v[:, :2] ** 2).sum(1)).max())


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, R.reshape(-1))
    return q


def _footprint_options(yaw: float):
    """Rotations for a packed placement: upright first, then lying on either side (long objects)."""
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    Ry = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    return [Rz, Rz @ Rx, Rz @ Ry]


def _footprint(asset, R: np.ndarray) -> np.ndarray:
    """(4, 2) corners of the object's footprint rectangle around its origin, in the rotated frame."""
    v = _collision_mesh(asset).vertices @ R.T
    yaw = np.arctan2(R[1, 0], R[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    local = v[:, :2] @ np.array([[c, -s], [s, c]])  # undo the yaw: an axis-aligned box there
    lo, hi = local.min(axis=0), local.max(axis=0)
    corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    return corners @ np.array([[c, s], [-s, c]])


def _rects_overlap(a: np.ndarray, b: np.ndarray, gap: float) -> bool:
    """Separating-axis test of two convex quads (4, 2), inflated by ``gap``."""
    for poly in (a, b):
        for k in range(4):
            edge = poly[(k + 1) % 4] - poly[k]
            axis = np.array([-edge[1], edge[0]]) / (np.linalg.norm(edge) + 1e-12)
            pa, pb = a @ axis, b @ axis
            if pa.max() + gap < pb.min() or pb.max() + gap < pa.min():
                return False
    return True


def _packed_layout(scene: Scene, rng: np.random.Generator, restarts: int = 30):
    """A packed layout (see :func:`_packed_once`), restarting when a greedy placement gets stuck."""
    for _ in range(restarts):
        layout = _packed_once(scene, rng)
        if layout is not None:
            return layout
    return None


def _packed_once(scene: Scene, rng: np.random.Generator):
    """Objects upright (or lying on a side when that is the only way in) at random yaw, footprint
    rectangles disjoint with a 5 mm gap and inside the bin; None if they cannot fit."""
    x0, x1, y0, y1, floor = cellmod.cell_geometry(scene.robot).grasp_bin
    lo, hi = np.array([x0 + 0.003, y0 + 0.003]), np.array([x1 - 0.003, y1 - 0.003])
    placed: list = []
    poses = []
    for i in np.argsort([-np.prod(a.extents) for a in scene.assets], kind="stable"):
        asset = scene.assets[i]
        for _ in range(200):
            options = _footprint_options(rng.uniform(-np.pi, np.pi))
            for R in options:
                fp = _footprint(asset, R)
                span = fp.max(axis=0) - fp.min(axis=0)
                if np.all(span < hi - lo):
                    break
            else:
                continue
            xy = rng.uniform(lo - fp.min(axis=0), hi - fp.max(axis=0))
            quad = fp + xy
            if not any(_rects_overlap(quad, q, 0.005) for q in placed):
                placed.append(quad)
                poses.append((int(i), np.array([xy[0], xy[1], floor + _lowest_offset(asset, R) + 0.002]), R))
                break
        else:
            return None
    return poses


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.random(random_state=rng).as_matrix()


SETTLE_ATTEMPTS = 6  # a pile that throws an object out of the bin is dropped again


def settle_best(scene: Scene) -> tuple[np.ndarray, dict]:
    """Settle, retrying (with the generator's next draws) while objects end outside the bin."""
    rng = scene_rng(scene.recipe.suite + "/settle", scene.recipe.index, scene.recipe.seed)
    best = None
    for attempt in range(SETTLE_ATTEMPTS):
        qpos, info = settle(scene, rng)
        info["attempts"] = attempt + 1
        if best is None or len(info["outside_bin"]) < len(best[1]["outside_bin"]):
            best = (qpos, info)
        if not info["outside_bin"]:
            break
    # SETTLE_ATTEMPTS > 0, so the loop sets best (a comment, not an assert: code_digest keys the settle cache)
    return best  # type: ignore[return-value]


def settle(scene: Scene, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Drop (pile) or place (packed) the objects and simulate until they rest.

    Pile: objects are released one at a time over a random point of the bin,
    just above the current top of the pile, in a random orientation. Packed:
    all upright at random yaw with disjoint footprints, 2 mm above the floor.
    Objects not yet released float still at a parking spot (gravity
    compensated), far from the cell.
    """
    import mujoco

    model, recipe = scene.model, scene.recipe
    # Settling runs without sleeping (the cell enables it for episodes), so settled poses are
    # those of SETTLE_VERSION 6 bit for bit: the settle loop's own stop test ends the drop.
    flags0 = model.opt.enableflags
    model.opt.enableflags = flags0 & ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    data = mujoco.MjData(model)  # the flag counts at MjData creation (MuJoCo docs, "sleep")
    robot = scene.robot
    bins = cellmod.cell_geometry(robot)
    arm_q = [model.joint(j).qposadr[0] for j in robot.arm_joints]
    data.qpos[arm_q] = robot.home_q
    robot.set_ctrl(model, data, robot.home_q, gripper=0.0)
    n = scene.num_objects
    x0, x1, y0, y1, floor = bins.grasp_bin
    gravcomp0 = model.body_gravcomp.copy()
    model.body_gravcomp[scene.body_ids] = 1.0
    steps_between = int(round(DROP_INTERVAL / model.opt.timestep))
    t0 = data.time

    def place(i, pos, R):
        adr = _free_qpos_adr(model, scene.body_ids[i])
        data.qpos[adr:adr + 3] = pos
        data.qpos[adr + 3:adr + 7] = _quat_from_matrix(R)
        dof = _free_dof_adr(model, scene.body_ids[i])
        data.qvel[dof:dof + 6] = 0.0
        model.body_gravcomp[scene.body_ids[i]] = 0.0

    try:
        if recipe.mode == "packed":
            layout = _packed_layout(scene, rng)
            if layout is None:
                raise _NoPackedLayout(
                    f"scene {recipe.suite}/{recipe.index}: {n} objects do not fit side by side in the "
                    f"{x1 - x0:.2f} x {y1 - y0:.2f} m grasping bin; use mode 'pile' or fewer objects")
            for i, pos, R in layout:
                place(i, pos, R)
            mujoco.mj_forward(model, data)
        else:
            for i in range(n):
                R = _random_rotation(rng)
                r = _radius_xy(scene.assets[i], R)
                margin = min(r, 0.06)
                x = rng.uniform(x0 + margin, x1 - margin)
                y = rng.uniform(y0 + margin, y1 - margin)
                top = _pile_top(model, data, scene, i, x, y)
                place(i, np.array([x, y, top + _lowest_offset(scene.assets[i], R) + 0.005]), R)
                mujoco.mj_forward(model, data)
                for _ in range(steps_between):
                    mujoco.mj_step(model, data)
        settle_start = data.time
        check = int(round(0.05 / model.opt.timestep))
        while data.time - settle_start < SETTLE_MAX_TIME:
            for _ in range(check):
                mujoco.mj_step(model, data)
            lin, ang = _max_speeds(model, data, scene)
            if lin < SETTLE_LIN_SPEED and ang < SETTLE_ANG_SPEED:
                break
    finally:
        model.body_gravcomp[:] = gravcomp0
        model.opt.enableflags = flags0
    lin, ang = _max_speeds(model, data, scene)
    inside = [cellmod.in_region(data.xpos[b], bins.grasp_bin_tray) for b in scene.body_ids]
    # an object leaning on the robot (a big one spilled over the near wall) leaves no valid start
    # state for the planner: it counts as thrown out, and the pile is dropped again
    for i in _touching_robot(model, data, scene, arm_q):
        inside[i] = False
    info = {
        "settle_time": float(data.time - t0),
        "max_penetration": float(max_penetration(model, data, scene)),
        "max_speed": [float(lin), float(ang)],
        "outside_bin": [i for i, ok in enumerate(inside) if not ok],
        "warnings": int(sum(w.number for w in data.warning)),
    }
    qpos = data.qpos.copy()
    qpos[arm_q] = robot.observe_q
    for j in robot.finger_joints:
        qpos[model.joint(j).qposadr[0]] = 0.0
    return qpos, info


def _touching_robot(model, data, scene: Scene, arm_q) -> set:
    """Objects in contact with the robot when the arm is at the observation pose."""
    import mujoco

    d = mujoco.MjData(model)
    d.qpos[:] = data.qpos
    d.qpos[arm_q] = scene.robot.observe_q
    mujoco.mj_forward(model, d)
    mask = scene.robot.robot_geom_mask(model)
    out = set()
    for a, b in zip(d.contact.geom1[:d.ncon], d.contact.geom2[:d.ncon]):
        for r, o in ((a, b), (b, a)):
            if mask[r] and o in scene.geom_to_object:
                out.add(scene.geom_to_object[o])
    return out


def _pile_top(model, data, scene: Scene, i: int, x: float, y: float) -> float:
    """Height of the highest released object near (x, y), or the bin floor."""
    top = cellmod.cell_geometry(scene.robot).grasp_bin[4]
    for j in range(i):
        b = scene.body_ids[j]
        p = data.xpos[b]
        r = float(np.linalg.norm(scene.assets[j].extents)) / 2
        if (p[0] - x) ** 2 + (p[1] - y) ** 2 < (r + 0.06) ** 2:
            top = max(top, p[2] + r)
    return top


def _max_speeds(model, data, scene: Scene) -> tuple[float, float]:
    lin = ang = 0.0
    for b in scene.body_ids:
        dof = _free_dof_adr(model, b)
        lin = max(lin, float(np.linalg.norm(data.qvel[dof:dof + 3])))
        ang = max(ang, float(np.linalg.norm(data.qvel[dof + 3:dof + 6])))
    return lin, ang


def max_penetration(model, data, scene: Scene) -> float:
    """Deepest contact penetration [m] involving an object geom (0 if none)."""
    n = data.ncon
    if n == 0:
        return 0.0
    is_obj = np.zeros(model.ngeom, dtype=bool)
    is_obj[list(scene.geom_to_object)] = True
    g1, g2 = data.contact.geom1[:n], data.contact.geom2[:n]
    dist = data.contact.dist[:n][is_obj[g1] | is_obj[g2]]
    return float(max(0.0, -dist.min())) if len(dist) else 0.0
