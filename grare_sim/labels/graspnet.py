"""``graspnet`` label mode: the official GraspNet evaluator's labels on the exact meshes.

graspnetAPI 1.2.11 scores a grasp with a generic finger model and dex-net's
point-contact force-closure test; this module redoes both, vectorised, so our
AP can be compared with published GraspNet numbers. ``benchmarks/
graspnet_crosscheck.py`` runs the official code on the same inputs.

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
  signed distance to the union of convex parts (min over parts; exact
  outside, each part's exact depth inside), values beyond ``SDF_CLAMP_CELLS``
  cells outside clamped (no test reads them: contacts and normals read
  nodes within 4 cells of the surface), stored as float32 like SDFGen.

Rounding is kept where the official code has it (float32 casts in dex-net's
grid transforms, its trilinear sum order, numpy's root finder) so that the two
agree grasp by grasp, not only on average.
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from grare_sim.labels.offline_metrics import MU_LEVELS

# graspnetAPI 1.2.11, eval_utils.collision_detection / graspnet_eval.eval_scene
GN_HEIGHT = 0.02
GN_DEPTH_BASE = 0.02
GN_FINGER_WIDTH = 0.01
GN_OUTLIER = 0.05
GN_EMPTY_THRESH = 10
GN_MAX_WIDTH = 0.1
GN_VOXEL = 0.008
GN_TABLE_GRID = 0.008
# GraspNet's SDFGen call: 100^3 grid, 5 cells of padding (graspnetAPI's dex-model generation)
SDF_DIM = 100
SDF_PADDING = 5
#: Outside the surface, values beyond this many cells are clamped (never read by a test).
SDF_CLAMP_CELLS = 6.0
# dex-net: Grasp.samples_per_grid, Sdf3D.surface_normal(delta=1.5), find_zero_crossing_quadratic(eps=1.0)
SAMPLES_PER_GRID = 2
NORMAL_DELTA = 1.5
ZC_EPS = 1.0
#: Spacing of the dense surface samples that stand in for GraspNet's model vertices [m].
MODEL_SPACING = 0.0015
_VERSION = b"gn-model-1"

_MODEL_CACHE: "OrderedDict[bytes, GraspnetModel]" = OrderedDict()
_MODEL_CACHE_MAX = 48


# --------------------------------------------------------------------------
# Object models: voxelised points + SDF
# --------------------------------------------------------------------------
@dataclass
class GraspnetModel:
    """What the evaluator knows of one object, in the object frame.

    Attributes:
        dense: (N, 3) dense surface samples (the ``nontextured.ply`` points) [m].
        points: (M, 3) ``dense`` voxelised at 8 mm [m].
        sdf: (D, D, D) float64 signed distances [m] (float32 values).
        origin: (3,) position of node (0, 0, 0) [m].
        res: grid spacing [m].
    """

    dense: np.ndarray
    points: np.ndarray
    sdf: np.ndarray
    origin: np.ndarray
    res: float


def voxel_down_sample(points: np.ndarray, voxel: float = GN_VOXEL) -> np.ndarray:
    """open3d's ``voxel_down_sample`` at the GraspNet models' voxel (:func:`grare_sim.geometry.pointcloud.voxel_down_sample_open3d`)."""
    from grare_sim.geometry.pointcloud import voxel_down_sample_open3d

    return voxel_down_sample_open3d(points, voxel)


def _parts(mesh):
    """Convex parts of a concatenated collision mesh: (vertices, triangles (F, 3, 3), normals, offsets)."""
    import trimesh

    comps = trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(mesh.faces)), min_len=1)
    out = []
    for faces in sorted(comps, key=lambda f: int(np.min(f))):
        sub = mesh.submesh([np.sort(faces)], append=True)
        tri = np.asarray(sub.triangles, dtype=np.float64)
        nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        ln = np.linalg.norm(nrm, axis=1)
        keep = ln > 1e-15
        tri, nrm = tri[keep], nrm[keep] / ln[keep, None]
        off = np.einsum("fj,fj->f", nrm, tri[:, 0])
        centre = np.asarray(sub.vertices).mean(axis=0)
        flip = nrm @ centre - off > 0  # keep normals outward whatever the winding
        nrm[flip], off[flip] = -nrm[flip], -off[flip]
        out.append((np.asarray(sub.vertices, dtype=np.float64), tri, nrm, off))
    return out


def _point_triangle_d2(p, a, b, c):
    """Squared distance from points p to triangles (a, b, c), all (n, 3) (Ericson's regions)."""
    ab, ac, ap = b - a, c - a, p - a
    bp, cp = p - b, p - c

    def dot(u, v):
        return np.einsum("nj,nj->n", u, v)

    d1, d2 = dot(ab, ap), dot(ac, ap)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        s_ab = (d1 / (d1 - d3))[:, None]
        s_ac = (d2 / (d2 - d6))[:, None]
        s_bc = ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[:, None]
        den = 1.0 / (va + vb + vc)
        face = a + ab * (vb * den)[:, None] + ac * (vc * den)[:, None]
    conds = [
        (d1 <= 0) & (d2 <= 0),
        (d3 >= 0) & (d4 <= d3),
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),
        (d6 >= 0) & (d5 <= d6),
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),
        (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0),
    ]
    choices = [a, b, a + s_ab * ab, c, a + s_ac * ac, b + s_bc * (c - b)]
    q = np.select([m[:, None] for m in conds], choices, default=face)
    d = p - q
    return dot(d, d)


def _part_sdf(pts, tri, nrm, off, clamp):
    """Signed distance of points to one convex part; outside values above ``clamp`` clamped."""
    plane = np.einsum("nj,fj->nf", pts, nrm) - off  # (n, F); einsum: no BLAS threads
    m = plane.max(axis=1)
    val = np.where(m <= 0, m, clamp)
    near = np.flatnonzero((m > 0) & (m < clamp))
    if len(near) == 0:
        return val
    # m is a lower bound, attained where the point projects into its highest face
    f = plane[near].argmax(axis=1)
    a, b, c = tri[f, 0], tri[f, 1], tri[f, 2]
    q = pts[near] - m[near, None] * nrm[f]
    inside = np.ones(len(near), dtype=bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("nj,nj->n", np.cross(v - u, q - u), nrm[f]) >= 0
    val[near[inside]] = m[near[inside]]
    rest, f = near[~inside], f[~inside]
    if len(rest) == 0:
        return val
    # else the nearest point lies on a face above which the point is, no farther than the highest face
    upper = _point_triangle_d2(pts[rest], tri[f, 0], tri[f, 1], tri[f, 2])
    centre = tri.mean(axis=1)
    radius = np.sqrt(((tri - centre[:, None]) ** 2).sum(axis=2).max(axis=1))
    p = pts[rest]
    dc = np.sqrt(np.maximum((p**2).sum(1)[:, None] - 2 * np.einsum("nj,fj->nf", p, centre) + (centre**2).sum(1), 0))
    r, g = np.nonzero((plane[rest] > 0) & (dc - radius < np.sqrt(upper)[:, None] + 1e-9))
    d2 = _point_triangle_d2(p[r], tri[g, 0], tri[g, 1], tri[g, 2])
    best = upper.copy()
    np.minimum.at(best, r, d2)
    val[rest] = np.minimum(np.sqrt(best), clamp)
    return val


def _build_sdf(parts):
    verts = np.concatenate([p[0] for p in parts])
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    res = float((hi - lo).max()) / (SDF_DIM - 2 * SDF_PADDING)
    origin = 0.5 * (lo + hi) - 0.5 * (SDF_DIM - 1) * res
    clamp = SDF_CLAMP_CELLS * res
    data = np.full((SDF_DIM,) * 3, clamp)
    for pv, tri, nrm, off in parts:
        a = np.clip(np.floor((pv.min(axis=0) - clamp - origin) / res).astype(int), 0, SDF_DIM - 1)
        b = np.clip(np.ceil((pv.max(axis=0) + clamp - origin) / res).astype(int), 0, SDF_DIM - 1) + 1
        ii, jj, kk = np.meshgrid(*[np.arange(a[d], b[d]) for d in range(3)], indexing="ij")
        ijk = np.stack([ii.ravel(), jj.ravel(), kk.ravel()], axis=1)
        pts = origin + ijk * res
        val = np.empty(len(pts))
        step = max(1, 4_000_000 // max(len(tri), 1))
        for s in range(0, len(pts), step):
            val[s : s + step] = _part_sdf(pts[s : s + step], tri, nrm, off, clamp)
        sub = data[a[0] : b[0], a[1] : b[1], a[2] : b[2]]
        np.minimum(sub, val.reshape(sub.shape), out=sub)
    return data.astype(np.float32).astype(np.float64), origin, res


def _dense_points(parts, spacing=MODEL_SPACING):
    """Surface samples of the union of the parts (samples inside another part dropped)."""
    import trimesh

    from grare_sim.labels.labeler import sample_mesh_surface

    out = []
    for i, (pv, tri, _, _) in enumerate(parts):
        m = trimesh.Trimesh(vertices=tri.reshape(-1, 3), faces=np.arange(len(tri) * 3).reshape(-1, 3), process=False)
        p, _, on_face = sample_mesh_surface(m, spacing)
        p = np.concatenate([p[on_face], pv])
        keep = np.ones(len(p), dtype=bool)
        for j, (_, _, nrm, off) in enumerate(parts):
            if j != i:
                keep &= (p @ nrm.T - off).max(axis=1) > -1e-6
        out.append(p[keep])
    return np.concatenate(out)


def _mesh_key(mesh) -> bytes:
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    return hashlib.blake2b(_VERSION + v.tobytes() + f.tobytes(), digest_size=16).digest()


def graspnet_model(mesh, *, disk_cache: bool = True) -> GraspnetModel:
    """The evaluator's model of one object (object-frame mesh of convex parts), cached."""
    key = _mesh_key(mesh)
    hit = _MODEL_CACHE.get(key)
    if hit is not None:
        _MODEL_CACHE.move_to_end(key)
        return hit
    path = None
    model = None
    if disk_cache:
        from grare_sim.paths import cache_dir

        folder = cache_dir() / "graspnet-models"
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{key.hex()}.npz"
        if path.is_file():
            try:
                z = np.load(path)
                model = GraspnetModel(z["dense"], z["points"], z["sdf"].astype(np.float64), z["origin"],
                                      float(z["res"]))
            except Exception:  # a torn file: rebuild it
                model = None
    if model is None:
        parts = _parts(mesh)
        sdf, origin, res = _build_sdf(parts)
        dense = _dense_points(parts)
        model = GraspnetModel(dense, voxel_down_sample(dense), sdf, origin, res)
        if path is not None:
            tmp = path.with_suffix(".tmp.npz")
            np.savez_compressed(tmp, dense=model.dense, points=model.points, sdf=model.sdf.astype(np.float32),
                                origin=model.origin, res=model.res)
            tmp.replace(path)
    _MODEL_CACHE[key] = model
    if len(_MODEL_CACHE) > _MODEL_CACHE_MAX:
        _MODEL_CACHE.popitem(last=False)
    return model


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


# dex-net's Sdf3D trilinear corner order (min/max_coords_x/y/z): bits (x, y, z) of each of the 8 corners
_CORNERS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1], [1, 1, 1]])
_FAR_SDF = 1.0  # stands in for dex-net's out-of-grid value (always far from the surface)


def _to_grid(model: GraspnetModel, x: np.ndarray) -> np.ndarray:
    """dex-net's transform_pt_obj_to_grid: float32 cast, then x / res - origin / res."""
    s = 1.0 / model.res
    return s * x.astype(np.float32).astype(np.float64) + (-s * model.origin)


def _to_obj(model: GraspnetModel, g: np.ndarray) -> np.ndarray:
    """dex-net's transform_pt_grid_to_obj: float32 cast, then res * g + origin."""
    return model.res * g.astype(np.float32).astype(np.float64) + model.origin


def sdf_at(model: GraspnetModel, coords: np.ndarray) -> np.ndarray:
    """Sdf3D._signed_distance at grid coordinates (..., 3), vectorised, same sum order."""
    c = np.asarray(coords, dtype=np.float64)
    dims = np.array(model.sdf.shape)
    oob = np.any(c < 0, axis=-1) | np.any(c >= dims, axis=-1)
    cb = np.clip(c, 0, dims - 1)
    lo = np.floor(cb).astype(np.int64)
    sd = np.zeros(c.shape[:-1])
    flat = model.sdf.reshape(-1)
    for corner in _CORNERS:
        p = lo + corner
        inb = np.all(p < dims, axis=-1)
        pc = np.minimum(p, dims - 1)
        v = np.where(inb, flat[(pc[..., 0] * dims[1] + pc[..., 1]) * dims[2] + pc[..., 2]], 0.0)
        f = -np.abs(p - cb) + 1
        sd = sd + (f[..., 0] * f[..., 1]) * f[..., 2] * v
    return np.where(oob, _FAR_SDF, sd)


def _zero_crossing(x1, y1, x2, y2, x3, y3):
    """Sdf3D.find_zero_crossing_quadratic for n triples; (n, 3) crossing and (n,) found."""
    n = len(x1)
    v = x2 - x1
    v = v / np.linalg.norm(v, axis=1, keepdims=True)
    first = np.argmax(v != 0, axis=1)
    rows = np.arange(n)
    vv = v[rows, first]
    t2 = (x2 - x1)[rows, first] / vv
    t3 = (x3 - x1)[rows, first] / vv
    X = np.zeros((n, 3, 3))
    X[:, 0, 2] = 1.0
    X[:, 1] = np.stack([t2**2, t2, np.ones(n)], axis=1)
    X[:, 2] = np.stack([t3**2, t3, np.ones(n)], axis=1)
    ok = np.isfinite(X).all(axis=(1, 2)) & (np.abs(np.linalg.det(X)) > 0) if n else np.zeros(0, bool)
    w = np.full((n, 3), np.nan)
    if ok.any():
        w[ok] = np.linalg.solve(X[ok], np.stack([y1, y2, y3], axis=1)[ok][..., None])[..., 0]
    a, b, c = w[:, 0], w[:, 1], w[:, 2]
    ok &= np.isfinite(w).all(axis=1) & (np.abs(a) >= 1e-10)
    t_zc = np.full(n, np.nan)
    if ok.any():
        # numpy.roots: eigenvalues of the companion matrix, in its order; the last root in [0, 10] wins
        comp = np.zeros((int(ok.sum()), 2, 2))
        comp[:, 0, 0] = -b[ok] / a[ok]
        comp[:, 0, 1] = -c[ok] / a[ok]
        comp[:, 1, 0] = 1.0
        roots = np.linalg.eigvals(comp).astype(np.complex128)
        pick = np.full(len(comp), np.nan)
        for i in range(2):
            r = roots[:, i]
            good = (r.imag == 0) & (r.real >= 0) & (r.real <= 10)
            pick = np.where(good, r.real, pick)
        vertex = -b[ok] / (2 * a[ok])
        t_zc[ok] = np.where(np.isnan(pick), vertex, pick)
    ok &= (t_zc >= -ZC_EPS) & (t_zc <= ZC_EPS)
    return x1 + t_zc[:, None] * v, ok


def _find_contacts(model: GraspnetModel, start: np.ndarray, direction: np.ndarray, half: np.ndarray, num: np.ndarray):
    """find_contact along each jaw's line of action; contact points (grid coords) and found flags."""
    n = len(start)
    nmax = int(num.max()) if n else 0
    j = np.arange(nmax)
    step = half / np.maximum(num - 1, 1)
    t = j[None, :] * step[:, None]
    t = np.where(j[None, :] == (num - 1)[:, None], half[:, None], t)  # numpy.linspace ends on the stop value
    valid = j[None, :] < num[:, None]
    pts = start[:, None, :] + t[..., None] * direction[:, None, :]
    grid = _to_grid(model, pts)
    S = np.where(valid, sdf_at(model, grid), np.inf)
    thresh = model.res * np.sqrt(2) / 2
    on = valid & (np.abs(S) < thresh)
    li, ji = np.nonzero(on)
    nl = num[li]
    last = ji == nl - 1
    i0 = np.where(ji == 0, 0, np.where(last, ji - 2, ji - 1))
    g = lambda k: grid[li, k]  # noqa: E731
    s = lambda k: S[li, k]  # noqa: E731
    zc, ok = _zero_crossing(g(i0), s(i0), g(i0 + 1), s(i0 + 1), g(i0 + 2), s(i0 + 2))
    after = np.minimum(ji + 1, nmax - 1)
    ok &= last | ~(np.abs(S[li, after]) < np.abs(S[li, ji]))
    found = np.zeros(n, dtype=bool)
    point = np.zeros((n, 3))
    # the march stops at the first sample whose crossing is accepted
    sel = np.flatnonzero(ok)
    first_line, first_at = np.unique(li[sel], return_index=True)
    found[first_line] = True
    point[first_line] = zc[sel[first_at]]
    return point, found


def _stencil():
    d = []
    for dx in (-NORMAL_DELTA, 0.0, NORMAL_DELTA):
        for dy in (-NORMAL_DELTA, 0.0, NORMAL_DELTA):
            for dz in (-NORMAL_DELTA, 0.0, NORMAL_DELTA):
                v = np.array([dx, dy, dz])
                if dx != 0 or dy != 0 or dz != 0:
                    v = NORMAL_DELTA * v / np.linalg.norm(v)
                d.append(v)
    return np.array(d)


_STENCIL = _stencil()


def _surface_normals(model: GraspnetModel, coords: np.ndarray):
    """Sdf3D.surface_normal at grid points (n, 3): plane fitted to the on-surface stencil points."""
    thresh = model.res * np.sqrt(2) / 2
    pts = coords[:, None, :] + _STENCIL[None]
    vals = sdf_at(model, pts)
    out = np.zeros((len(coords), 3))
    for i in range(len(coords)):  # per contact, as dex-net: sort by value, centre, SVD
        m = np.abs(vals[i]) < thresh
        X = sorted(zip(pts[i][m].tolist(), vals[i][m].tolist()), key=lambda r: r[1])
        A = np.array([r[0] for r in X])
        A = A - np.mean(A, axis=0)
        out[i] = np.linalg.svd(A.T)[0][:, 2]
    return out


def force_closure_mu(model: GraspnetModel, centers: np.ndarray, axes: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """dex-net's minimal force-closure mu of parallel-jaw point grasps on one object (object frame).

    Args:
        centers: (n, 3) jaw centres ``t + depth x`` [m]; axes: (n, 3) closing axes; widths: (n,) [m].

    Returns:
        (n,) the smallest of MU_LEVELS passing the antipodal test, inf where none or no contacts.
    """
    n = len(centers)
    mu = np.full(n, np.inf)
    if n == 0:
        return mu
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    half = widths / 2.0
    num = np.maximum((2 * ((1.0 / model.res) * widths) / 2).astype(np.int64), 3)  # samples_per_grid = 2
    g1, g2 = centers - half[:, None] * axes, centers + half[:, None] * axes
    p1, f1 = _find_contacts(model, g1, axes, half - 0.0 / 2, num)
    p2, f2 = _find_contacts(model, g2, -axes, half - 0.0 / 2, num)
    both = np.flatnonzero(f1 & f2)
    if len(both) == 0:
        return mu
    c1, c2 = _to_obj(model, p1[both]), _to_obj(model, p2[both])
    ok = np.ones(len(both), dtype=bool)
    normals = []
    thresh = model.res * np.sqrt(2) / 2
    for c in (c1, c2):  # Contact3D: the normal needs the rounded point back on the surface
        grid = _to_grid(model, c)
        ok &= np.abs(sdf_at(model, grid)) < thresh
        nrm = np.zeros((len(c), 3))
        nrm[ok] = _surface_normals(model, grid[ok])
        normals.append(nrm.astype(np.float32).astype(np.float64))
    ok &= ~np.all(c1 == c2, axis=1)
    alphas = []
    for nrm, p, other in ((normals[0], c1, c2), (normals[1], c2, c1)):
        diff = other - p
        with np.errstate(invalid="ignore", divide="ignore"):
            proj = np.abs(np.einsum("nj,nj->n", nrm, diff)) / np.linalg.norm(nrm, axis=1)
            alphas.append(np.arccos(proj / np.linalg.norm(diff, axis=1)))
    res = np.full(len(both), np.inf)
    for level in sorted(MU_LEVELS, reverse=True):  # get_grasp_score: from 1.2 down; fc is monotone in mu
        lim = np.arctan(np.float64(round(level, 2)))
        fail = (alphas[0] > lim) | (alphas[1] > lim)
        res = np.where(~fail, level, res)
    mu[both[ok]] = res[ok]
    return mu


def label_graspnet(cands, gscene: GraspnetScene):
    """The evaluator's label of every candidate (camera frame).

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
        mu[todo] = force_closure_mu(model, centre, axis, widths[todo])
    mu = np.where(collision | empty, np.inf, mu)
    return GraspLabels(mu=mu, collision=collision, empty=empty, object_id=gscene.object_ids[assigned])
