"""Build a cluttered bin scene: cell + robot + objects, dropped and settled in physics.

``build_scene(recipe)`` compiles the model and returns a :class:`Scene` whose
``qpos0`` holds the settled object poses with the arm at the observation
pose. Settling lives in :mod:`grare_sim.sim.settle`; settled poses are cached on
disk (keyed by the recipe and this module's settling version), so a scene settles
once per machine.
"""

from __future__ import annotations

import hashlib
import json
import os
import uuid
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grare_sim.errors import ConfigError
from grare_sim.paths import cache_dir
from grare_sim.robots import UR3_2F85, RobotSpec, get_robot
from grare_sim.sim.settle import (_collision_mesh, _NoPackedLayout, settle_best)
from grare_sim.sim.suites import SceneRecipe
from grare_sim.types import SceneGeometry

SETTLE_VERSION = 6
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
    model: Any  # mujoco.MjModel (the C extension has no type stubs)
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
    robot.set_ctrl(model, data, q_arm, gripper)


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


LAYOUT_REDRAWS = 8
#: The code a settled pose depends on (the spec the objects are compiled into and the settling itself).
SETTLE_CODE = ("grare_sim.sim.settle", "grare_sim.sim.scene:scene_spec", "grare_sim.sim.scene:_build_scene")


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
            # from the same file: a suite file may carry a built-in suite's name, or one of its own
            recipe = draw_recipe(recipe.source or recipe.suite, recipe.index, recipe.seed, skip=recipe.draw + 1)
    raise ConfigError(f"scene {recipe.suite}/{recipe.index} seed {recipe.seed}: no side-by-side layout in "
                      f"{LAYOUT_REDRAWS} draws; use mode 'pile' or fewer objects")


def scene_cached(recipe: SceneRecipe, *, robot: RobotSpec | str | None = None) -> bool:
    """Whether :func:`build_scene` would load ``recipe``'s settled pile from the cache (its objects
    are loaded, or built, to tell)."""
    from grare_sim.sim import objects

    robot = get_robot(robot)
    assets = [objects.get_object(o) for o in recipe.object_ids]
    return (cache_dir() / "scenes" / f"{_cache_key(recipe, assets, robot)}.json").is_file()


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
    from grare_sim.environment import code_digest, versions

    # the objects' own keys carry their geometry and how it was built; the settling code and the
    # libraries it runs decide where they come to rest
    blob = json.dumps([SETTLE_VERSION, mujoco.__version__, recipe.suite, recipe.index, recipe.seed, recipe.mode,
                       list(recipe.object_ids), [a.mass for a in assets], cell,
                       [a.cache_key for a in assets], code_digest(*SETTLE_CODE), versions("numpy", "scipy")]
                      + ([recipe.draw] if recipe.draw else []) + other)
    return f"{recipe.suite}-{recipe.index}-{recipe.seed}-" + hashlib.sha1(blob.encode()).hexdigest()[:12]
