"""``graspnet`` label mode: the official GraspNet evaluator's labels on the exact meshes.

graspnetAPI 1.2.11 scores a grasp with a generic finger model and dex-net's
point-contact force-closure test; this module redoes both, vectorised, so our
AP can be compared with published GraspNet numbers. ``benchmarks/
graspnet_crosscheck.py`` runs the official code on the same inputs.
The object model and its SDF are in :mod:`grare_sim.labels.graspnet_model`,
the force-closure test in :mod:`grare_sim.labels.graspnet_contacts`; this
module builds the evaluator's scene and labels the grasps.

What the evaluator does, and what we feed it (the ``pad`` mode in
:mod:`grare_sim.labels.labeler` is the 2F-85 model instead):

* **Object model** (its ``nontextured.ply``): a dense point cloud of the
  object's surface. Ours: surface samples of the union of the object's convex
  collision parts (samples inside another part dropped), object frame.
  Voxelised at 8 mm exactly as open3d's ``voxel_down_sample`` does.
* **Assignment**: a grasp belongs to the object owning the voxelised model
  point nearest its translation (no threshold, the predicted id ignored).
* **Collision / empty** (``collision_detection``): all voxelised models plus
  the table points, cropped to the assigned object's model box +- 5 cm, in
  the grasp frame; fingers x in (-0.02, depth), |y| in (w/2, w/2 + 0.01),
  palm x in (-0.03, -0.02), all |z| < 0.01; fewer than 10 points in the
  inner region = empty. The evaluator's table is a point slab; ours are the
  cell's static boxes (table, bins) as the same 8 mm point grids.
* **Force closure** (dex-net ``close_fingers`` / ``find_contact`` /
  ``Contact3D`` / ``force_closure``): on the assigned object's signed distance
  field, each jaw marches from ``c -+ w/2 y`` to the centre ``c = t + depth x``
  (samples every half cell), the first sample with |sdf| < res/sqrt(2) whose
  quadratic zero crossing is found is the contact, its normal is the plane
  fitted to the stencil points (radius 1.5 cells) that are on the surface,
  and the grasp is in force closure at mu when the line between the contacts
  is within arctan(mu) of both normals. The label is the smallest such mu.
* **SDF**: GraspNet's models come with SDFGen grids of 100^3 nodes, 5 cells
  of padding. Ours: the same 100^3 grid around the object's box, the exact
  signed distance to the union of convex parts (outside: the nearest part;
  inside: the distance to the union's boundary, as SDFGen measures it on the
  union mesh; :mod:`grare_sim.labels.graspnet_model`), values beyond ``SDF_CLAMP_CELLS``
  cells outside clamped (no test reads them: contacts and normals read
  nodes within 4 cells of the surface), stored as float32 like SDFGen.

Rounding is kept where the official code has it (float32 casts in dex-net's
grid transforms, its trilinear sum order, numpy's root finder) so that the two
agree grasp by grasp, not only on average.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grare_sim.labels.graspnet_contacts import ZC_MIN_A, force_closure_mu
from grare_sim.labels.graspnet_model import graspnet_model

# graspnetAPI 1.2.11, eval_utils.collision_detection / graspnet_eval.eval_scene
GN_HEIGHT = 0.02
GN_DEPTH_BASE = 0.02
GN_FINGER_WIDTH = 0.01
GN_OUTLIER = 0.05
GN_EMPTY_THRESH = 10
GN_MAX_WIDTH = 0.1
GN_TABLE_GRID = 0.008


# --------------------------------------------------------------------------
# Scene points (the evaluator's ``scene`` and ``table`` arrays)
# --------------------------------------------------------------------------
def transform_points(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    """The evaluator's homogeneous transform (eval_utils.transform_points), same arithmetic."""
    ones = np.ones([points.shape[0], 1], dtype=points.dtype)
    return np.matmul(T, np.concatenate([points, ones], axis=-1).T).T[:, :3]


def box_points(T_box: np.ndarray, half: np.ndarray, grid: float = GN_TABLE_GRID) -> np.ndarray:
    """One static box as the evaluator's table: ``create_table_points`` over the box, posed.

    Args:
        T_box: (4, 4) box pose; half: (3,) half extents [m].
    """
    lx, ly, lz = (2.0 * np.asarray(half, dtype=np.float64)).tolist()
    axes = [np.linspace(0, length, max(int(length / grid), 1)) for length in (lx, ly, lz)]
    xm, ym, zm = np.meshgrid(*axes, indexing="xy")
    pts = np.stack([xm - lx / 2, ym - ly / 2, zm - lz / 2], axis=-1).reshape(-1, 3)
    return transform_points(pts, np.asarray(T_box, dtype=np.float64))


@dataclass
class GraspnetScene:
    """One frame as the evaluator sees it, in the camera frame.

    Attributes:
        object_ids: (M,) scene object id of each model.
        models: M :class:`GraspnetModel` (object frame).
        poses: (M, 4, 4) object -> camera.
        table: (T, 3) static cell points in the camera frame [m].
    """

    object_ids: np.ndarray
    models: list
    poses: np.ndarray
    table: np.ndarray

    def model_points(self) -> list:
        """Voxelised model points of each object in the camera frame (the evaluator's model_trans_list)."""
        return [transform_points(m.points, p) for m, p in zip(self.models, self.poses)]


def scene_from_sim(scene, data, T_world_cam: np.ndarray) -> GraspnetScene:
    """The evaluator's view of a built scene (``grare_sim.sim.scene.Scene``) in a MuJoCo state."""
    from grare_sim.sim import objects
    from grare_sim.sim.scene import static_boxes

    T_cw = np.linalg.inv(np.asarray(T_world_cam, dtype=np.float64))
    poses = scene.object_poses(data)
    models = [graspnet_model(objects.collision_mesh(a)) for a in scene.assets]
    cam_poses = np.stack([T_cw @ p for p in poses]) if len(poses) else np.zeros((0, 4, 4))
    boxes = static_boxes(scene.model, data)
    table = np.concatenate([box_points(T_cw @ T, h) for T, h in boxes]) if boxes else np.zeros((0, 3))
    return GraspnetScene(np.arange(len(models), dtype=np.int64), models, cam_poses, table)


# --------------------------------------------------------------------------
# Labels
# --------------------------------------------------------------------------
def assign_objects(translations: np.ndarray, model_points: list) -> np.ndarray:
    """(K,) index of the model owning the point nearest each translation (eval_grasp's assignment)."""
    k = len(translations)
    if k == 0 or not model_points:
        return np.full(k, -1, dtype=np.int64)
    scene = np.concatenate(model_points)
    seg = np.concatenate([np.full(len(p), i, dtype=np.int64) for i, p in enumerate(model_points)])
    out = np.empty(k, dtype=np.int64)
    for s in range(0, k, 64):  # the evaluator's dense distances, argmin keeps its first-index ties
        d = np.linalg.norm(translations[s : s + 64, None, :] - scene[None], axis=-1)
        out[s : s + 64] = seg[np.argmin(d, axis=-1)]
    return out


def _collision_empty(rot, trans, widths, depths, model, workspace):
    """collision_detection's masks for grasps of one object (camera frame)."""
    k = len(trans)
    coll = np.zeros(k, dtype=bool)
    empty = np.zeros(k, dtype=bool)
    lo, hi = model.min(axis=0) - GN_OUTLIER, model.max(axis=0) + GN_OUTLIER
    ws = workspace[np.all((workspace > lo) & (workspace < hi), axis=1)]
    h, db, fw = GN_HEIGHT, GN_DEPTH_BASE, GN_FINGER_WIDTH
    for s in range(0, k, 32):
        sl = slice(s, s + 32)
        target = np.matmul(ws[None, :, :] - trans[sl, None, :], rot[sl])
        x, y, z = target[..., 0], target[..., 1], target[..., 2]
        w, d = widths[sl, None], depths[sl, None]
        m1 = (z > -h / 2) & (z < h / 2)
        m2 = (x > -db) & (x < d)
        m3 = y > -(w / 2 + fw)
        m4 = y < -w / 2
        m5 = y < (w / 2 + fw)
        m6 = y > w / 2
        m7 = (x > -(db + fw)) & (x < -db)
        left, right = m1 & m2 & m3 & m4, m1 & m2 & m5 & m6
        bottom = m1 & m3 & m5 & m7
        inner = m1 & m2 & ~m4 & ~m6
        coll[sl] = np.any(left | right | bottom, axis=-1)
        empty[sl] = np.sum(inner, axis=-1) < GN_EMPTY_THRESH
    return coll, empty


def label_graspnet(cands, gscene: GraspnetScene, min_a: float = ZC_MIN_A):
    """The evaluator's label of every candidate (camera frame); ``min_a``: dex-net's degenerate-quadratic
    threshold (:func:`grare_sim.labels.graspnet_contacts.force_closure_mu`).

    Returns:
        GraspLabels: ``mu`` (dex-net's minimal force-closure mu, inf for none),
        ``collision`` (finger or palm box holds a point), ``empty`` (< 10 inner
        points), ``object_id`` (object owning the nearest voxelised model point).
    """
    from grare_sim.types import GraspLabels

    k = len(cands)
    rot, trans = cands.rotations, cands.translations
    widths = np.clip(cands.widths, 0.0, GN_MAX_WIDTH)  # eval_scene clips to [0, max_width]
    depths = cands.depths
    model_pts = gscene.model_points()
    assigned = assign_objects(trans, model_pts)
    collision = np.zeros(k, dtype=bool)
    empty = np.ones(k, dtype=bool)
    mu = np.full(k, np.inf)
    if k == 0 or not model_pts:
        return GraspLabels(mu, collision, empty, np.full(k, -1, dtype=np.int64))
    workspace = np.concatenate(model_pts + [gscene.table])
    for i, (model, pose) in enumerate(zip(gscene.models, gscene.poses)):
        rows = np.flatnonzero(assigned == i)
        if len(rows) == 0:
            continue
        coll, emp = _collision_empty(rot[rows], trans[rows], widths[rows], depths[rows], model_pts[i], workspace)
        collision[rows], empty[rows] = coll, emp
        todo = rows[~coll & ~emp]
        if len(todo) == 0:
            continue
        # collision_detection's dex-net grasp: jaw centre and closing axis in the object frame
        centre = rot[todo][:, :, 0] * depths[todo, None] + trans[todo]
        centre = transform_points(centre, np.linalg.inv(pose))
        axis = np.matmul(pose[:3, :3].T[None], rot[todo])[:, :, 1]
        mu[todo] = force_closure_mu(model, centre, axis, widths[todo], min_a)
    mu = np.where(collision | empty, np.inf, mu)
    return GraspLabels(mu=mu, collision=collision, empty=empty, object_id=gscene.object_ids[assigned])
