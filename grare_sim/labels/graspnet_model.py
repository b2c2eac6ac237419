"""The evaluator's object model for the ``graspnet`` label mode: voxelised surface points and the SDF.

How the model is built and read is described in :mod:`grare_sim.labels.graspnet`.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

# graspnetAPI 1.2.11: the models' voxel (graspnet_eval.eval_scene)
GN_VOXEL = 0.008
# GraspNet's SDFGen call: 100^3 grid, 5 cells of padding (graspnetAPI's dex-model generation)
SDF_DIM = 100
SDF_PADDING = 5
#: Significant digits of the .sdf text file SDFGen writes (C++ ostream's default precision, 6).
SDF_FILE_DIGITS = 6
#: Outside the surface, values beyond this many cells are clamped (never read by a test).
SDF_CLAMP_CELLS = 6.0
#: Spacing of the dense surface samples that stand in for GraspNet's model vertices [m].
MODEL_SPACING = 0.0015
_VERSION = b"gn-model-3"  # 3: inside, the distance to the union's boundary

_MODEL_CACHE: OrderedDict[bytes, GraspnetModel] = OrderedDict()
_MODEL_CACHE_MAX = 48


@dataclass
class GraspnetModel:
    """What the evaluator knows of one object, in the object frame.

    Attributes:
        dense: (N, 3) dense surface samples (the ``nontextured.ply`` points) [m].
        points: (M, 3) ``dense`` voxelised at 8 mm [m].
        sdf: (D, D, D) float64 signed distances [m], as read from SDFGen's text file.
        origin: (3,) position of node (0, 0, 0) [m], as the file states it.
        res: grid spacing [m], as the file states it.
    """

    dense: np.ndarray
    points: np.ndarray
    sdf: np.ndarray
    origin: np.ndarray
    res: float


def voxel_down_sample(points: np.ndarray, voxel: float = GN_VOXEL) -> np.ndarray:
    """open3d's ``voxel_down_sample`` at the GraspNet models' voxel
    (:func:`grare_sim.geometry.pointcloud.voxel_down_sample_open3d`)."""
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


def file_value(x):
    """A float32 as SDFGen's .sdf text file holds it (6 significant digits), read back as dex-net does."""
    v = np.asarray(x, dtype=np.float32).astype(np.float64)
    u, inv = np.unique(v, return_inverse=True)
    r = np.array([float(f"{t:.{SDF_FILE_DIGITS}g}") for t in u.tolist()])
    return r[inv].reshape(v.shape)


def sdfgen_grid(vertices, dim: int = SDF_DIM, padding: int = SDF_PADDING):
    """The grid dex-net's SDFGen (jeffmahler/SDFGen, main.cpp) lays around a mesh, in its float32 arithmetic.

    dx = largest bbox extent / (dim - 2 padding); node (0, 0, 0) at the bbox centre - dim dx / 2: the
    bbox centre is node dim/2, the largest extent spans nodes padding to dim - padding (so the last
    cell of padding lies below the object, one fewer above).

    Returns:
        (axes, origin, res): axes (3, dim) float32 node coordinates as SDFGen computes them
        (i * dx + origin); origin (3,) and res as its text file states them (6 significant digits).
    """
    v = np.asarray(vertices, dtype=np.float32)  # SDFGen reads the OBJ into floats
    lo, hi = v.min(axis=0), v.max(axis=0)
    span = hi - lo
    dx = np.float32(span.max()) / np.float32(dim - 2 * padding)
    origin = (lo + span / np.float32(2)) - (np.float32(dim) * dx) / np.float32(2)
    axes = np.arange(dim, dtype=np.float32)[None, :] * dx + origin[:, None]
    return axes, file_value(origin), float(file_value(dx))


def _build_sdf(parts, shift=None):
    """SDFGen's grid (moved by ``shift`` cells, for the noise floor) filled with the exact signed distance."""
    verts = np.concatenate([p[0] for p in parts])
    axes, origin, res = sdfgen_grid(verts)
    if shift is not None:
        d = np.float32(res) * np.asarray(shift, dtype=np.float32)
        axes = axes + d[:, None]
        origin = file_value(origin + d.astype(np.float64))
    axes = axes.astype(np.float64)
    clamp = SDF_CLAMP_CELLS * res
    data = np.full((SDF_DIM,) * 3, clamp)
    for pv, tri, nrm, off in parts:
        a = np.clip(np.floor((pv.min(axis=0) - clamp - origin) / res).astype(int), 0, SDF_DIM - 1)
        b = np.clip(np.ceil((pv.max(axis=0) + clamp - origin) / res).astype(int), 0, SDF_DIM - 1) + 1
        ii, jj, kk = np.meshgrid(*[np.arange(a[d], b[d]) for d in range(3)], indexing="ij")
        pts = np.stack([axes[0][ii.ravel()], axes[1][jj.ravel()], axes[2][kk.ravel()]], axis=1)
        val = np.empty(len(pts))
        step = max(1, 4_000_000 // max(len(tri), 1))
        for s in range(0, len(pts), step):
            val[s : s + step] = _part_sdf(pts[s : s + step], tri, nrm, off, clamp)
        sub = data[a[0] : b[0], a[1] : b[1], a[2] : b[2]]
        np.minimum(sub, val.reshape(sub.shape), out=sub)
    if len(parts) > 1:  # inside, the minimum is the deepest part's depth: correct it to the union's
        idx = np.nonzero(data < 0)
        pts = np.stack([axes[0][idx[0]], axes[1][idx[1]], axes[2][idx[2]]], axis=1)
        data[idx] = _union_inside(parts, pts, data[idx], res)
    return file_value(data), origin, res


def _union_triangles(parts):
    """Triangles (F, 3, 3) of the boundary of the union of the convex parts (manifold3d's union of their hulls)."""
    import manifold3d

    solids = [manifold3d.Manifold.hull_points(pv) for pv, *_ in parts]
    mesh = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add).to_mesh64()
    v = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    return v[np.asarray(mesh.tri_verts, dtype=np.int64)]


def _lattice(tri, step):
    """Points (P, 3) on triangles (F, 3, 3) and their triangle (P,), each point of a triangle within ``step``
    of one of its own: the vertices of its n^2 copies scaled by 1 / n, longest edge / n <= step."""
    edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    cuts = np.maximum(1, np.ceil(edges / step)).astype(np.int64)
    pts, own = [], []
    for n in np.unique(cuts):
        f = np.flatnonzero(cuts == n)
        i, j = np.nonzero(np.add.outer(np.arange(n + 1), np.arange(n + 1)) <= n)
        w = np.stack([n - i - j, i, j], axis=1) / n
        pts.append(np.einsum("pk,fkj->fpj", w, tri[f]).reshape(-1, 3))
        own.append(np.repeat(f, len(w)))
    return np.concatenate(pts), np.concatenate(own)


def _highest_plane(pts, nrm, off):
    """Per point, the largest signed plane distance of a convex part and its face (chunked)."""
    m, f = np.empty(len(pts)), np.empty(len(pts), dtype=np.int64)
    step = max(1, 4_000_000 // max(len(nrm), 1))
    for s in range(0, len(pts), step):
        plane = np.einsum("nj,fj->nf", pts[s : s + step], nrm) - off
        m[s : s + step], f[s : s + step] = plane.max(axis=1), plane.argmax(axis=1)
    return m, f


def _union_inside(parts, pts, val, res):
    """Minus the distance to the boundary of the union at points inside it, whose deepest part's depth
    is ``val`` (< 0). Where that part's nearest face point lies outside every other part it is on the
    union's boundary and ``val`` is exact; elsewhere (``tol`` from another part or inside it), the
    distance to the union's triangles."""
    best, q, own = np.zeros(len(pts)), np.zeros_like(pts), np.full(len(pts), -1)
    tol = 1e-3 * res  # parts cut along one plane touch there to within their files' float32 rounding
    boxes = [(pv.min(axis=0) - res, pv.max(axis=0) + res) for pv, *_ in parts]  # a cell wider than needed
    for i, ((lo, hi), (_, _, nrm, off)) in enumerate(zip(boxes, parts)):
        rows = np.flatnonzero(np.all((pts >= lo) & (pts <= hi), axis=1))
        m, f = _highest_plane(pts[rows], nrm, off)
        deeper = m < best[rows]
        rows, m, f = rows[deeper], m[deeper], f[deeper]
        best[rows], own[rows] = m, i
        q[rows] = pts[rows] - m[:, None] * nrm[f]
    covered = np.zeros(len(pts), dtype=bool)
    for i, ((lo, hi), (_, _, nrm, off)) in enumerate(zip(boxes, parts)):
        rows = np.flatnonzero((own != i) & np.all((q >= lo) & (q <= hi), axis=1))
        covered[rows[_highest_plane(q[rows], nrm, off)[0] <= tol]] = True
    rows = np.flatnonzero(covered)
    if len(rows) == 0:
        return val
    from scipy.spatial import cKDTree

    tri = _union_triangles(parts)
    samples, owner = _lattice(tri, res)
    tree, out = cKDTree(samples), val.copy()
    for s in range(0, len(rows), 4096):
        r = rows[s : s + 4096]
        p = pts[r]
        upper, _ = tree.query(p)  # a boundary point: no farther than the nearest
        near = tree.query_ball_point(p, upper + res * (1 + 1e-9) + 1e-12)  # holds the nearest triangle's
        node = np.repeat(np.arange(len(r)), [len(x) for x in near])
        pair = np.unique(node * len(tri) + owner[np.concatenate(near).astype(np.int64)])
        node, t = pair // len(tri), pair % len(tri)
        d2 = np.full(len(r), np.inf)
        np.minimum.at(d2, node, _point_triangle_d2(p[node], tri[t, 0], tri[t, 1], tri[t, 2]))
        out[r] = -np.maximum(np.sqrt(d2), -val[r])
    return out


def _face_samples(mesh, spacing, seed):
    """Surface samples as :func:`grare_sim.labels.surface.sample_mesh_surface` lays them (faces by
    cumulative area), positions inside the faces from ``seed`` instead of its fixed one."""
    import math

    areas = np.asarray(mesh.area_faces, dtype=np.float64)
    total = float(areas.sum())
    n = int(math.ceil(total / spacing**2)) if total > 0 else 0
    u = (np.arange(n) + 0.5) * (total / max(n, 1))
    face = np.minimum(np.searchsorted(np.cumsum(areas), u, side="right"), len(areas) - 1)
    rng = np.random.default_rng(seed)
    r1, r2 = np.sqrt(rng.random(n)), rng.random(n)
    bary = np.stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2], axis=1)
    return np.einsum("nk,nkj->nj", bary, np.asarray(mesh.triangles, dtype=np.float64)[face])


def _dense_points(parts, spacing=MODEL_SPACING, seed=None):
    """Surface samples of the union of the parts (samples inside another part dropped); ``seed``
    re-draws the positions inside the faces (None: the labels' fixed draw)."""
    import trimesh

    from grare_sim.labels.surface import sample_mesh_surface

    out = []
    for i, (pv, tri, _, _) in enumerate(parts):
        m = trimesh.Trimesh(vertices=tri.reshape(-1, 3), faces=np.arange(len(tri) * 3).reshape(-1, 3), process=False)
        if seed is None:
            p, _, on_face = sample_mesh_surface(m, spacing)
            p = p[on_face]
        else:
            p = _face_samples(m, spacing, seed)
        p = np.concatenate([p, pv])
        keep = np.ones(len(p), dtype=bool)
        for j, (_, _, nrm, off) in enumerate(parts):
            if j != i:
                keep &= (p @ nrm.T - off).max(axis=1) > -1e-6
        out.append(p[keep])
    return np.concatenate(out)


def _mesh_key(mesh, shift=None, seed=None) -> bytes:
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    variant = b"" if shift is None and seed is None else repr((None if shift is None else [float(x) for x in shift],
                                                               seed)).encode()
    return hashlib.blake2b(_VERSION + v.tobytes() + f.tobytes() + variant, digest_size=16).digest()


def graspnet_model(mesh, *, disk_cache: bool = True, shift=None, seed=None) -> GraspnetModel:
    """The evaluator's model of one object (object-frame mesh of convex parts), cached.

    Args:
        shift: (3,) SDF grid moved by this many cells (the noise floor's perturbation; None: SDFGen's grid).
        seed: dense samples re-drawn with this seed (None: the labels' fixed draw).
    """
    key = _mesh_key(mesh, shift, seed)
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
                model = GraspnetModel(z["dense"], z["points"], z["sdf"], z["origin"], float(z["res"]))
            except Exception:  # a torn file: rebuild it
                model = None
    if model is None:
        parts = _parts(mesh)
        sdf, origin, res = _build_sdf(parts, shift)
        dense = _dense_points(parts, seed=seed)
        model = GraspnetModel(dense, voxel_down_sample(dense), sdf, origin, res)
        if path is not None:
            tmp = path.with_suffix(".tmp.npz")
            np.savez_compressed(tmp, dense=model.dense, points=model.points, sdf=model.sdf, origin=model.origin,
                                res=model.res)
            tmp.replace(path)
    _MODEL_CACHE[key] = model
    if len(_MODEL_CACHE) > _MODEL_CACHE_MAX:
        _MODEL_CACHE.popitem(last=False)
    return model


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
