"""Build a cluttered bin scene: cell + robot + objects, dropped and settled in physics.

``build_scene(recipe)`` compiles the model and returns a :class:`Scene` whose
``qpos0`` holds the settled object poses with the arm at the observation
pose. Settled poses are cached on disk (keyed by the recipe and this module's
settling version), so a scene settles once per machine.
"""

from __future__ import annotations

import hashlib
import json
import os
import uuid
from dataclasses import dataclass, field

import numpy as np

from grare_sim.errors import ConfigError
from grare_sim.paths import cache_dir
from grare_sim.robots import UR3_2F85, RobotSpec, get_robot
from grare_sim.sim import cell as cellmod
from grare_sim.sim.suites import SceneRecipe, scene_rng
from grare_sim.types import SceneGeometry

SETTLE_VERSION = 6
DROP_INTERVAL = 0.25  # s between releases in a pile
SETTLE_MAX_TIME = 4.0  # s after the last release
SETTLE_LIN_SPEED = 0.01  # m/s: all objects slower than this ...
SETTLE_ANG_SPEED = 0.1  # rad/s: ... and this counts as settled
MAX_PENETRATION = 0.001  # m allowed at the end
OBJECT_FRICTION = (0.8, 0.005, 0.0001)
# Stiffer than MuJoCo's default contacts so a settled pile stays within 1 mm of penetration
# (time constant 2.5 timesteps; the pads keep their own, stiffer settings by priority).
OBJECT_SOLREF = (0.005, 1.0)
OBJECT_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
PALETTE = np.array([
    [0.90, 0.30, 0.25], [0.95, 0.75, 0.20], [0.35, 0.70, 0.35], [0.60, 0.40, 0.80], [0.95, 0.55, 0.20],
    [0.30, 0.75, 0.80], [0.85, 0.45, 0.65], [0.55, 0.55, 0.30], [0.80, 0.80, 0.75], [0.45, 0.30, 0.20],
])


def object_body(i: int) -> str:
    return f"obj{i}"


@dataclass
class Scene:
    """A compiled scene: model, settled initial state and object bookkeeping.

    Attributes:
        recipe: what the scene was built from.
        model: compiled MjModel.
        qpos0: (nq,) settled state with the arm at the observe pose.
        assets: one ObjectAsset per object, in scene order (object id = index).
        body_ids: (n,) MuJoCo body id per object.
        geom_to_object: geom id -> object index, for every object geom.
        info: settling figures (time, max penetration, objects left outside).
        robot: the robot and cell the scene is built in.
    """

    recipe: SceneRecipe
    model: object
    qpos0: np.ndarray
    assets: list
    body_ids: np.ndarray
    geom_to_object: dict
    info: dict = field(default_factory=dict)
    robot: RobotSpec = UR3_2F85

    @property
    def num_objects(self) -> int:
        return len(self.assets)

    def make_data(self):
        """Fresh MjData at the settled state, arm at observe, gripper open."""
        import mujoco

        data = mujoco.MjData(self.model)
        data.qpos[:] = self.qpos0
        set_arm_ctrl(self.model, data, self.robot.observe_q, gripper=0.0, robot=self.robot)
        mujoco.mj_forward(self.model, data)
        return data

    def object_poses(self, data) -> np.ndarray:
        """(n, 4, 4) world poses of the objects."""
        T = np.tile(np.eye(4), (self.num_objects, 1, 1))
        T[:, :3, :3] = data.xmat[self.body_ids].reshape(-1, 3, 3)
        T[:, :3, 3] = data.xpos[self.body_ids]
        return T

    def geometry(self, data, objects: np.ndarray | None = None) -> SceneGeometry:
        """Exact world-frame geometry for labelling (objects in ``objects``, default all)."""
        poses = self.object_poses(data)
        meshes = {}
        for i in range(self.num_objects) if objects is None else objects:
            mesh = _collision_mesh(self.assets[i]).copy()
            mesh.apply_transform(poses[i])
            meshes[int(i)] = mesh
        return SceneGeometry(object_meshes=meshes, boxes=static_boxes(self.model, data, self.robot))


def _collision_mesh(asset):
    from grare_sim.sim import objects

    return objects.collision_mesh(asset)  # bounded LRU, shared: copy before changing it


def static_boxes(model, data, robot: RobotSpec = UR3_2F85) -> list:
    """(T_world_box, half_extents) of every collision box of the cell bodies."""
    import mujoco

    out = []
    bodies = {model.body(n).id for n in robot.static_bodies}
    for g in range(model.ngeom):
        if model.geom_bodyid[g] in bodies and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX and model.geom_contype[g]:
            T = np.eye(4)
            T[:3, :3] = data.geom_xmat[g].reshape(3, 3)
            T[:3, 3] = data.geom_xpos[g]
            out.append((T, model.geom_size[g].copy()))
    return out


def set_arm_ctrl(model, data, q_arm, gripper: float | None = None, robot: RobotSpec = UR3_2F85) -> None:
    """Set the arm (and optionally the gripper) position targets."""
    for name, q in zip(robot.arm_actuators, q_arm):
        data.ctrl[model.actuator(name).id] = q
    if gripper is not None:
        data.ctrl[model.actuator(robot.gripper_actuator).id] = gripper


def scene_spec(assets, robot: RobotSpec = UR3_2F85):
    """MjSpec of the cell (with ``robot``) with one free body per object (collision parts + visual mesh)."""
    import mujoco

    spec = robot.cell_mjspec()
    for i, asset in enumerate(assets):
        parts = [_load_part(p) for p in asset.collision_paths]
        volume = sum(max(p.volume, 1e-9) for p in parts)
        density = asset.mass / volume  # mass from the object library, spread over the parts
        body = spec.worldbody.add_body(name=object_body(i), pos=[2.0 + 0.3 * i, 2.0, 0.5])
        body.add_freejoint(name=f"{object_body(i)}_free")
        vis = f"{object_body(i)}_visual"
        spec.add_mesh(name=vis, file=str(asset.visual_path))
        rgba = list(PALETTE[i % len(PALETTE)]) + [1.0]
        body.add_geom(name=vis, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=vis, group=2, contype=0,
                      conaffinity=0, density=0, rgba=rgba)
        for j, path in enumerate(asset.collision_paths):
            name = f"{object_body(i)}_col{j}"
            spec.add_mesh(name=name, file=str(path))
            body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, group=3,
                          density=density, friction=list(OBJECT_FRICTION), condim=3, rgba=rgba[:3] + [0.5],
                          solref=list(OBJECT_SOLREF), solimp=list(OBJECT_SOLIMP))
    # The robot's keyframes do not cover the object joints; scenes use Scene.qpos0 instead.
    for key in list(spec.keys):
        spec.delete(key)
    return spec


def _load_part(path):
    import trimesh

    return trimesh.load(path, force="mesh", process=False)


class _NoPackedLayout(ConfigError):
    """A packed draw whose objects fit by area but not side by side."""


LAYOUT_REDRAWS = 8


def build_scene(recipe: SceneRecipe, *, use_cache: bool = True, progress: bool = False,
                robot: RobotSpec | str | None = None) -> Scene:
    """Compile the scene of ``recipe`` in ``robot``'s cell (default: the UR3 + 2F-85) and settle its
    objects in physics.

    A packed draw that no layout can place is replaced by the recipe's next
    draw from the same seed stream (``recipe.draw`` counts them), so every
    (suite, index, seed) gives a scene.
    """
    from grare_sim.sim.suites import recipe as draw_recipe

    robot = get_robot(robot)
    for _ in range(LAYOUT_REDRAWS):
        try:
            return _build_scene(recipe, use_cache=use_cache, progress=progress, robot=robot)
        except _NoPackedLayout:
            recipe = draw_recipe(recipe.suite, recipe.index, recipe.seed, skip=recipe.draw + 1)
    raise ConfigError(f"scene {recipe.suite}/{recipe.index} seed {recipe.seed}: no side-by-side layout in "
                      f"{LAYOUT_REDRAWS} draws; use mode 'pile' or fewer objects")


def _build_scene(recipe: SceneRecipe, *, use_cache: bool, progress: bool, robot: RobotSpec) -> Scene:
    from grare_sim.sim import objects

    assets = [objects.get_object(o, progress=progress) for o in recipe.object_ids]
    spec = scene_spec(assets, robot)
    model = spec.compile()
    body_ids = np.array([model.body(object_body(i)).id for i in range(len(assets))], dtype=np.int64)
    geom_to_object = {g: int(np.flatnonzero(body_ids == model.geom_bodyid[g])[0])
                      for g in range(model.ngeom) if model.geom_bodyid[g] in set(body_ids.tolist())}
    scene = Scene(recipe=recipe, model=model, qpos0=model.qpos0.copy(), assets=assets,
                  body_ids=body_ids, geom_to_object=geom_to_object, robot=robot)
    path = cache_dir() / "scenes" / f"{_cache_key(recipe, assets, robot)}.json"
    if use_cache and path.is_file():
        cached = json.loads(path.read_text())
        scene.qpos0 = np.array(cached["qpos0"])
        scene.info = cached["info"]
        return scene
    scene.qpos0, scene.info = settle_best(scene)
    if use_cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        # unique temp name: two workers may settle the same scene at once (paired orders)
        tmp = path.with_suffix(f".{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
        tmp.write_text(json.dumps({"qpos0": scene.qpos0.tolist(), "info": scene.info}))
        tmp.replace(path)
    return scene


def _cache_key(recipe: SceneRecipe, assets, robot: RobotSpec = UR3_2F85) -> str:
    import mujoco

    cell = hashlib.sha1(robot.cell_xml.read_bytes()).hexdigest()  # the bin's shape decides where objects rest
    # another robot may stand in the way of a settling pile (the default's key predates the spec)
    other = [] if robot == UR3_2F85 else [robot.name, hashlib.sha1(repr(robot).encode()).hexdigest()]
    blob = json.dumps([SETTLE_VERSION, mujoco.__version__, recipe.suite, recipe.index, recipe.seed, recipe.mode,
                       list(recipe.object_ids), [a.mass for a in assets], cell]
                      + ([recipe.draw] if recipe.draw else []) + other)
    return f"{recipe.suite}-{recipe.index}-{recipe.seed}-" + hashlib.sha1(blob.encode()).hexdigest()[:12]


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
    return best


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
    set_arm_ctrl(model, data, robot.home_q, gripper=0.0, robot=robot)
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
