"""Surface samples of the exact collision meshes for the ``pad`` labels, grouped into spatial chunks."""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict

import numpy as np
from scipy.spatial import cKDTree

from grare_sim.types import SceneGeometry

#: Mean spacing of the surface samples [m].
SAMPLE_SPACING = 0.0025
#: Sample chunks: voxel edge [m] and most points per chunk (prefilter granularity).
CHUNK_CELL = 0.015
CHUNK_SIZE = 32

_FAR = 1.0e6  # padding point, outside every box
_SAMPLE_CACHE: OrderedDict[bytes, tuple[np.ndarray, np.ndarray]] = OrderedDict()
_SAMPLE_CACHE_MAX = 128  # ~0.1 MB each: a dozen scenes of objects; 512 added ~50 MB over random scenes


def _sample_layout(mesh, spacing: float):
    """Face index and barycentric weights of the samples of one mesh.

    Depends only on the faces and their areas, so it is shared by every rigid
    pose of the same mesh (cached). Faces are allocated systematically by
    cumulative area; positions inside a face come from a fixed-seed RNG.
    """
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    areas = np.asarray(mesh.area_faces, dtype=np.float64)
    key = hashlib.blake2b(
        faces.tobytes() + np.round(areas, 10).tobytes() + np.float64(spacing).tobytes(),
        digest_size=16,
    ).digest()
    hit = _SAMPLE_CACHE.get(key)
    if hit is not None:
        _SAMPLE_CACHE.move_to_end(key)
        return hit
    total = float(areas.sum())
    n = int(math.ceil(total / spacing**2)) if total > 0 else 0
    cum = np.cumsum(areas)
    u = (np.arange(n) + 0.5) * (total / max(n, 1))
    face = np.minimum(np.searchsorted(cum, u, side="right"), len(faces) - 1)
    rng = np.random.default_rng(0)
    r1 = np.sqrt(rng.random(n))
    r2 = rng.random(n)
    bary = np.stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2], axis=1)
    _SAMPLE_CACHE[key] = (face, bary)
    if len(_SAMPLE_CACHE) > _SAMPLE_CACHE_MAX:
        _SAMPLE_CACHE.popitem(last=False)
    return face, bary


def sample_mesh_surface(mesh, spacing: float = SAMPLE_SPACING):
    """Dense surface samples of a mesh plus its vertices.

    Args:
        mesh: trimesh.Trimesh, posed in the world.
        spacing: mean sample spacing [m]; about area / spacing**2 samples.

    Returns:
        points (N, 3) [m], unit outward normals (N, 3) (face normals for
        surface samples, vertex normals for vertices) and on_face (N,) bool,
        False for the vertices. Vertices count for collision and empty, not
        for contacts: on polygonal curved meshes they are the extreme points
        and their averaged normals would decide every contact.
    """
    if len(mesh.faces) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=bool)
    face, bary = _sample_layout(mesh, spacing)
    tri = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)[face]]
    pts = np.einsum("nk,nkj->nj", bary, tri)
    nrm = np.asarray(mesh.face_normals, dtype=np.float64)[face]
    pts = np.concatenate([pts, np.asarray(mesh.vertices, dtype=np.float64)])
    vn = np.asarray(mesh.vertex_normals, dtype=np.float64)
    on_face = np.r_[np.ones(len(face), dtype=bool), np.zeros(len(vn), dtype=bool)]
    return pts, np.concatenate([nrm, vn]), on_face


class _ScenePoints:
    """All object samples of a scene, grouped into small spatial chunks.

    Attributes:
        points: (N + 1, 3) world samples [m]; the last row is a far padding point.
        normals: (N + 1, 3) outward normals (see sample_mesh_surface).
        obj: (N + 1,) index into ``object_ids`` (-1 for the padding point).
        on_face: (N + 1,) bool, False for mesh vertices and the padding point.
        object_ids: (M,) scene object ids, sorted.
        chunk_idx: (C, CHUNK_SIZE) point rows of each chunk (padding = N).
        chunk_pts, chunk_nrm, chunk_obj, chunk_face: the rows' points,
            normals, object indices and on_face flags, (C, CHUNK_SIZE, ...).
        chunk_centre, chunk_radius: (C, 3), (C,) bounding spheres [m].
    """

    def __init__(self, scene: SceneGeometry, spacing: float):
        self.object_ids = np.array(sorted(scene.object_meshes), dtype=np.int64)
        pts, nrm, obj = [np.zeros((0, 3))], [np.zeros((0, 3))], [np.zeros(0, np.int64)]
        face = [np.zeros(0, dtype=bool)]
        for i, oid in enumerate(self.object_ids):
            p, n, f = sample_mesh_surface(scene.object_meshes[int(oid)], spacing)
            pts.append(p)
            nrm.append(n)
            face.append(f)
            obj.append(np.full(len(p), i, dtype=np.int64))
        p = np.concatenate(pts)
        n_real = len(p)
        self.points = np.concatenate([p, [[_FAR, _FAR, _FAR]]])
        self.normals = np.concatenate(nrm + [np.zeros((1, 3))])
        self.obj = np.concatenate(obj + [np.array([-1])])
        self.on_face = np.concatenate(face + [np.array([False])])
        self._build_chunks(n_real)

    def _build_chunks(self, n: int):
        if n == 0:
            self.chunk_idx = np.zeros((0, CHUNK_SIZE), np.int64)
            self.chunk_centre = np.zeros((0, 3))
            self.chunk_radius = np.zeros(0)
            self.chunk_pts = np.zeros((0, CHUNK_SIZE, 3))
            self.chunk_nrm = np.zeros((0, CHUNK_SIZE, 3))
            self.chunk_obj = np.zeros((0, CHUNK_SIZE), np.int64)
            self.chunk_face = np.zeros((0, CHUNK_SIZE), dtype=bool)
            self.tree = None
            return
        p = self.points[:n]
        cell = np.floor(p / CHUNK_CELL).astype(np.int64)
        cell -= cell.min(axis=0)
        dims = cell.max(axis=0) + 1
        key = ((self.obj[:n] * dims[0] + cell[:, 0]) * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
        order = np.argsort(key, kind="stable")
        ks = key[order]
        new_run = np.r_[True, ks[1:] != ks[:-1]]
        run_start = np.flatnonzero(new_run)
        run_id = np.cumsum(new_run) - 1
        rank = np.arange(n) - run_start[run_id]
        # Split runs longer than CHUNK_SIZE into consecutive chunks.
        new_chunk = new_run | (rank % CHUNK_SIZE == 0)
        chunk = np.cumsum(new_chunk) - 1
        n_chunks = int(chunk[-1]) + 1
        idx = np.full((n_chunks, CHUNK_SIZE), n, dtype=np.int64)
        idx[chunk, rank % CHUNK_SIZE] = order
        valid = idx < n
        cnt = valid.sum(axis=1)
        cp = self.points[idx]
        centre = (cp * valid[..., None]).sum(axis=1) / cnt[:, None]
        rad = np.where(valid, np.linalg.norm(cp - centre[:, None], axis=2), 0.0).max(axis=1)
        self.chunk_idx, self.chunk_centre, self.chunk_radius = idx, centre, rad
        # Chunk-major copies: gathering whole chunks is a contiguous copy.
        self.chunk_pts = cp
        self.chunk_nrm = self.normals[idx]
        self.chunk_obj = self.obj[idx]
        self.chunk_face = self.on_face[idx]
        self.tree = cKDTree(centre)

    def pairs_near_boxes(self, centre, rot, half):
        """(candidate, chunk) pairs whose chunk sphere meets the candidate's box.

        Args:
            centre: (K, 3) world box centres [m]; rot: (K, 3, 3) box axes as
                columns; half: (K, 3) half extents [m].

        Returns:
            cand (P,) and chunk (P,) int arrays, sorted by candidate.
        """
        if self.tree is None or len(centre) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        reach = np.linalg.norm(half, axis=1) + self.chunk_radius.max()
        lists = self.tree.query_ball_point(centre, reach, return_sorted=False)
        lens = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
        chunk = np.fromiter((i for x in lists for i in x), dtype=np.int64, count=int(lens.sum()))
        cand = np.repeat(np.arange(len(centre)), lens)
        # Exact sphere-vs-oriented-box test.
        local = np.einsum("pj,pjk->pk", self.chunk_centre[chunk] - centre[cand], rot[cand])
        gap = np.maximum(np.abs(local) - half[cand], 0.0)
        keep = np.einsum("pk,pk->p", gap, gap) <= self.chunk_radius[chunk] ** 2
        return cand[keep], chunk[keep]
