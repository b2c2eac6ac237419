"""Analytic ground-truth labels (collision, empty, force-closure mu, object).

The check follows the official GraspNet evaluator (see
``shared/reference/graspnet_eval_protocol.md``) with the Robotiq 2F-85's real
dimensions from :mod:`grare_sim.robots.robotiq_2f85`, and with these deliberate changes:

* Geometry is the 2F-85's: fingers are boxes from the TCP (``t + depth * x``)
  back ``FINGER_LENGTH`` along -x at ``|y|`` in (w/2, w/2 + FINGER_THICKNESS),
  ``|z| < FINGER_HEIGHT / 2``; the palm is a box behind them. The candidate's
  ``heights`` column is ignored (the evaluator also ignores it). Widths are
  clipped to [0, MAX_WIDTH] (85 mm, the 2F-85 stroke; the evaluator uses 0.1).
* Collision also covers the approach as the executor runs it
  (:func:`grare_sim.loop.grasp_and_lift`): the jaws are pre-shaped to
  ``w' = min(MAX_WIDTH, w + PRESHAPE_MARGIN)`` and the palm box is swept back
  ``PREGRASP_OFFSET`` along -x (the straight pre-grasp -> grasp motion). The
  pre-shaped fingers at ``|y|`` in (w'/2, w'/2 + FINGER_THICKNESS) are
  collision boxes beside the closing fingers at w; their sweep lies behind
  the palm face, inside the swept palm box, which is widened to
  ``w'/2 + FINGER_THICKNESS`` when that exceeds ``PALM_HALF_Y``.
* The approach is guarded: it halts where the gripper first presses on the
  cell (fingertips on the floor) and closes there if that is within
  ``GUARD_SLACK`` of the grasp pose. So a grasp whose gripper overlaps a
  static box is moved back along -x by the smallest shift that clears it
  (bisection, ``GUARD_TOL``); up to ``GUARD_SLACK`` it is labelled at that
  halted pose (sweep shortened by the shift), beyond it is a collision.
* Object geometry is the exact collision mesh, sampled at ``SAMPLE_SPACING``
  (plus its vertices); static cell boxes (table, bin) are tested analytically
  (separating-axis test), not as point slabs.
* Empty / contacts use the pad region between the jaws: x in
  (depth - PAD_LENGTH, depth), ``|z| < PAD_HEIGHT / 2``, ``|y| <= w/2``.
  ``EMPTY_MIN_POINTS`` is the evaluator's 10 points at 8 mm voxels rescaled
  to the same surface area at our sampling density.
* Contacts: each flat jaw closes along y and stops at the object's outermost
  surface in its pad footprint (sampled face points; mesh vertices are left
  out of contacts). The contact normal is the mean normal of the samples
  within ``TOUCH_TOL`` of that first touch, leaving out faces tilted more
  than ``EDGE_TILT`` from y (a top face beside the touched side). The
  evaluator marches one line through the TCP instead; with 38 mm pads a
  curved object touches where it bulges out within the pad, so an off-centre
  cylinder is judged by its normal at the pad's edge, not at the TCP line.
  The antipodal test is the evaluator's (use_abs_value=True): both contacts
  lie on one line of action along y, and the angle between it and each
  contact normal must be <= arctan(mu). Contacts are taken over all objects
  (the jaw meets whatever is outermost); a grasp whose contact patch
  (within ``PATCH_TOL``) reaches another object than its assigned one fails.
* ``object_id`` is the object with the most samples between the pads; force
  closure is judged on the jaws' first contacts, whichever object they hit.
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict

import numpy as np
from scipy.spatial import cKDTree

from grare_sim.robots import robotiq_2f85 as g
from grare_sim.loop.execution import GUARD_SLACK, PRESHAPE_MARGIN
from grare_sim.errors import ConfigError, unknown
from grare_sim.labels.offline_metrics import MU_LEVELS
from grare_sim.types import GraspCandidates, GraspLabels, SceneGeometry

#: Mean spacing of the surface samples [m].
SAMPLE_SPACING = 0.0025
#: Penetration below which a point or box touching the gripper is not a collision [m].
COLLISION_TOL = 0.001
#: Samples within this of a jaw's first touch form its contact patch [m].
PATCH_TOL = 0.001
#: Sample normals tilted more than this from the closing axis never carry a
#: pad contact (beyond arctan(1.2) = 50.2 deg they would fail anyway) [rad].
EDGE_TILT = np.deg2rad(60.0)
#: Samples within this of a jaw's extreme give its contact normal [m].
TOUCH_TOL = 0.00025
#: Evaluator: fewer than 10 points of an 8 mm voxel grid = empty; same area here.
EMPTY_MIN_POINTS = int(math.ceil(10 * (0.008 / SAMPLE_SPACING) ** 2))
#: Sample chunks: voxel edge [m] and most points per chunk (prefilter granularity).
CHUNK_CELL = 0.015
CHUNK_SIZE = 32
#: Precision of the guarded-approach halt found by bisection [m].
GUARD_TOL = 1.0e-4

_GRIPPERS = ("2f85",)
_FAR = 1.0e6  # padding point, outside every box
_SAMPLE_CACHE: "OrderedDict[bytes, tuple[np.ndarray, np.ndarray]]" = OrderedDict()
_SAMPLE_CACHE_MAX = 128  # ~0.1 MB each: a dozen scenes of objects; 512 added ~50 MB over random scenes


# --------------------------------------------------------------------------
# Surface samples
# --------------------------------------------------------------------------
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


# --------------------------------------------------------------------------
# Gripper boxes (grasp frame, origin at the grasp point t)
# --------------------------------------------------------------------------
def _gripper_boxes(widths, depths, sweep=None):
    """Collision boxes of the 2F-85 in the grasp frame.

    Args:
        widths, depths: (K,) closing width and depth [m].
        sweep: (K,) approach length the palm and camera are swept back over
            [m]; PREGRASP_OFFSET when None (a halted approach is shorter).

    Returns:
        dict name -> (centre (K, 3), half extents (K, 3)) [m] for
        ``finger_pos`` (+y), ``finger_neg`` (-y) at the closing width,
        ``preshape_pos`` / ``preshape_neg`` at the pre-shaped opening of the
        approach, ``palm`` (palm swept back over the approach) and ``camera``
        (the D435 housing, swept too).
    """
    k = len(widths)
    sweep = np.full(k, g.PREGRASP_OFFSET) if sweep is None else np.asarray(sweep, dtype=np.float64)
    open_w = np.minimum(g.MAX_WIDTH, widths + PRESHAPE_MARGIN)
    fx = depths - g.FINGER_LENGTH / 2
    f_half = np.tile([g.FINGER_LENGTH / 2, g.FINGER_THICKNESS / 2, g.FINGER_HEIGHT / 2], (k, 1))
    palm_len = g.PALM_LENGTH + sweep
    palm_half = np.stack(
        [
            palm_len / 2,
            np.maximum(g.PALM_HALF_Y, open_w / 2 + g.FINGER_THICKNESS),
            np.full(k, g.PALM_HALF_Z),
        ],
        axis=1,
    )
    palm_c = np.stack([depths - g.FINGER_LENGTH - palm_len / 2, np.zeros(k), np.zeros(k)], axis=1)
    zero = np.zeros(k)
    # the wrist camera's housing, swept back over the approach like the palm
    cam_half = np.stack([g.CAMERA_HALF[0] + sweep / 2, np.full(k, g.CAMERA_HALF[1]), np.full(k, g.CAMERA_HALF[2])],
                        axis=1)
    cam_c = np.stack([depths - g.CAMERA_BACK - sweep / 2, zero, np.full(k, -g.CAMERA_SIDE)], axis=1)
    out = {}
    for name, w in (("finger", widths), ("preshape", open_w)):
        fy = w / 2 + g.FINGER_THICKNESS / 2
        out[f"{name}_pos"] = (np.stack([fx, fy, zero], axis=1), f_half)
        out[f"{name}_neg"] = (np.stack([fx, -fy, zero], axis=1), f_half)
    out["palm"] = (palm_c, palm_half)
    out["camera"] = (cam_c, cam_half)
    return out


def _guard_shift(rot_w, t_w, widths, depths, static_boxes, slack: float = GUARD_SLACK) -> np.ndarray:
    """(K,) how far back along -x a guarded approach halts on the static cell [m].

    0 where the gripper clears the cell at the grasp pose; the smallest shift
    (to within GUARD_TOL, rounded up) that clears it where that is at most
    ``slack``; inf where even ``slack`` does not (a collision). The swept
    palm and camera keep their back end (the pre-grasp pose): their sweep
    shortens by the shift.
    """
    k = len(t_w)
    shift = np.zeros(k)

    def hits(idx, s):
        boxes = _gripper_boxes(widths[idx], depths[idx], g.PREGRASP_OFFSET - s)
        return _static_collision(rot_w[idx], t_w[idx] - s[:, None] * rot_w[idx, :, 0], boxes, static_boxes)

    idx = np.flatnonzero(hits(np.arange(k), np.zeros(k)))
    if len(idx) == 0:
        return shift
    far = hits(idx, np.full(len(idx), slack))
    shift[idx[far]] = np.inf
    idx = idx[~far]
    lo, hi = np.zeros(len(idx)), np.full(len(idx), slack)
    while len(idx) and (hi - lo).max() > GUARD_TOL:
        mid = (lo + hi) / 2
        h = hits(idx, mid)
        lo, hi = np.where(h, mid, lo), np.where(h, hi, mid)
    shift[idx] = hi
    return shift


def obb_overlap(c_a, r_a, h_a, c_b, r_b, h_b) -> np.ndarray:
    """Separating-axis overlap test of oriented boxes A (batched) and one box B.

    Args:
        c_a: (M, 3) centres, r_a: (M, 3, 3) axes as columns, h_a: (M, 3) half
            extents of boxes A [m].
        c_b: (3,), r_b: (3, 3), h_b: (3,) the same for box B.

    Returns:
        (M,) bool, True where the boxes overlap (touching counts as overlap).
    """
    rot = np.einsum("mji,jk->mik", r_a, r_b)  # B axes in A's frame
    t = np.einsum("mji,mj->mi", r_a, c_b - c_a)
    ab = np.abs(rot) + 1e-12
    sep = np.zeros(len(c_a), dtype=bool)
    for i in range(3):  # A's face axes
        sep |= np.abs(t[:, i]) > h_a[:, i] + ab[:, i, :] @ h_b
    for j in range(3):  # B's face axes
        ra = np.einsum("mi,mi->m", h_a, ab[:, :, j])
        sep |= np.abs(np.einsum("mi,mi->m", t, rot[:, :, j])) > ra + h_b[j]
    for i in range(3):  # edge-edge cross axes
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            ra = h_a[:, i1] * ab[:, i2, j] + h_a[:, i2] * ab[:, i1, j]
            rb = h_b[j1] * ab[:, i, j2] + h_b[j2] * ab[:, i, j1]
            sep |= np.abs(t[:, i2] * rot[:, i1, j] - t[:, i1] * rot[:, i2, j]) > ra + rb
    return ~sep


def _static_collision(rot_w, t_w, boxes, static_boxes) -> np.ndarray:
    """(K,) bool: any gripper box overlaps a static cell box by more than the tolerance."""
    k = len(t_w)
    hit = np.zeros(k, dtype=bool)
    for c_loc, half in boxes.values():
        c_w = t_w + np.einsum("kij,kj->ki", rot_w, c_loc)
        h = np.maximum(half - COLLISION_TOL, 0.0)
        for T_world_box, h_b in static_boxes:
            T_world_box = np.asarray(T_world_box, dtype=np.float64)
            hit |= obb_overlap(c_w, rot_w, h, T_world_box[:3, 3], T_world_box[:3, :3], np.asarray(h_b, float))
    return hit


# --------------------------------------------------------------------------
# Point tests
# --------------------------------------------------------------------------
def _local_points(sp: _ScenePoints, cand, chunk, rot_w, t_w):
    """Samples of each (candidate, chunk) pair in that candidate's grasp frame.

    Returns:
        q (P, G, 3) local coordinates [m] (padding rows land far outside).
    """
    return (sp.chunk_pts[chunk] - t_w[cand, None, :]) @ rot_w[cand]


def _in_box(q, lo, hi):
    """(P, G) bool: strictly inside the per-pair axis-aligned box [lo, hi] (P, 3)."""
    m = (q[..., 0] > lo[:, None, 0]) & (q[..., 0] < hi[:, None, 0])
    for i in (1, 2):
        m &= (q[..., i] > lo[:, None, i]) & (q[..., i] < hi[:, None, i])
    return m


def _mu_from_angle(angle: np.ndarray) -> np.ndarray:
    """Smallest level in MU_LEVELS with arctan(mu) >= angle [rad]; inf if none."""
    levels = np.asarray(MU_LEVELS)
    ok = np.arctan(levels)[None, :] >= angle[:, None] - 1e-9
    first = np.argmax(ok, axis=1)
    return np.where(ok.any(axis=1), levels[first], np.inf)


def _group_sum(k, c, vals):
    """(K, D) per-candidate sums of (E, D) values."""
    return np.stack([np.bincount(c, vals[:, i], minlength=k) for i in range(vals.shape[1])], axis=1)


def _contact_normal(k, c, n_loc, sets):
    """(K, 3) unit contact normal, oriented along +y.

    The mean of the pad-facing sample normals of the first mask in ``sets``
    that has any. Normals more than EDGE_TILT from the closing axis are left
    out: such a face (a top face next to a side, say) can only meet the pad
    at an edge, where the neighbouring side face decides.

    Args:
        k: number of candidates.
        c: (E,) candidate of each sample; n_loc: (E, 3) local normals.
        sets: (E,) bool masks tried in turn (first touch, then the patch).
    """
    pad_facing = np.abs(n_loc[:, 1]) >= np.cos(EDGE_TILT)
    nor = np.zeros((k, 3))
    for sel in sets:
        m = sel & pad_facing
        add = _group_sum(k, c[m], n_loc[m] * np.sign(n_loc[m, 1:2]))
        todo = np.linalg.norm(nor, axis=1) == 0
        nor[todo] = add[todo]
    return nor / np.maximum(np.linalg.norm(nor, axis=1), 1e-12)[:, None]


def _contacts_mu(k, c, q, n_loc, obj, assigned, widths):
    """Two-point antipodal mu from where the closing jaws first touch.

    Each jaw stops at the object's extreme |y| in its pad footprint; the
    contact normal is the mean pad-facing normal within TOUCH_TOL of that
    extreme (:func:`_contact_normal`). As in the evaluator, both contacts lie
    on one line of action along the closing axis y, and the angle between
    that line and each contact normal (sign ignored) must be <= arctan(mu).

    Args:
        k: number of candidates.
        c: (E,) candidate of each footprint sample; q: (E, 3) local coordinates;
            n_loc: (E, 3) local outward normals; obj: (E,) object index.
        assigned: (K,) object index each candidate is assigned to (-1 none).
        widths: (K,) jaw opening [m].

    Returns:
        (K,) mu; inf where a contact is missing, both jaws meet the same thin
        sliver (< PATCH_TOL apart), or a contact patch (samples within
        PATCH_TOL of the first touch) reaches another object.
    """
    out = np.full(k, np.inf)
    if len(c) == 0:
        return out
    y = q[:, 1]
    ymax = np.full(k, -np.inf)
    ymin = np.full(k, np.inf)
    np.maximum.at(ymax, c, y)
    np.minimum.at(ymin, c, y)
    ok = np.isfinite(ymax) & (ymax - ymin > PATCH_TOL)
    ok &= (ymax <= widths / 2 + COLLISION_TOL) & (ymin >= -widths / 2 - COLLISION_TOL)
    cos_a = np.ones(k)
    for sign, ext in ((1.0, ymax), (-1.0, ymin)):
        depth_in = sign * (ext[c] - y)  # how far inside the first touch [m]
        patch = depth_in <= PATCH_TOL
        normal = _contact_normal(k, c, n_loc, (depth_in <= TOUCH_TOL, patch))
        ok &= np.linalg.norm(normal, axis=1) > 0.5
        ok[c[patch & (obj != assigned[c])]] = False
        cos_a = np.minimum(cos_a, np.abs(normal[:, 1]))
    angle = np.arccos(np.clip(cos_a, 0.0, 1.0))
    out[ok] = _mu_from_angle(angle[ok])
    return out


def _to_world(cands: GraspCandidates, T_world_cam: np.ndarray):
    """World grasp axes (K, 3, 3) and grasp points (K, 3) [m]; checks orthonormality."""
    T_world_cam = np.asarray(T_world_cam, dtype=np.float64)
    rot_w = T_world_cam[:3, :3] @ cands.rotations
    err = np.abs(np.swapaxes(rot_w, 1, 2) @ rot_w - np.eye(3)).max()
    if err > 1e-4:
        raise ConfigError(f"grasp rotations must be orthonormal (max |R^T R - I| = {err:.2e})")
    t_w = cands.translations @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
    return rot_w, t_w


def _palm_collision(sp: _ScenePoints, rot_w, t_w, palm, skip) -> np.ndarray:
    """(K,) bool: an object sample inside the swept palm box (rows in ``skip`` untested)."""
    k = len(t_w)
    hit_k = np.zeros(k, dtype=bool)
    todo = np.flatnonzero(~skip)
    pc, ph = palm[0][todo], palm[1][todo]
    cand, chunk = sp.pairs_near_boxes(t_w[todo] + (rot_w[todo] @ pc[:, :, None])[..., 0], rot_w[todo], ph)
    if len(cand):
        q = _local_points(sp, cand, chunk, rot_w[todo], t_w[todo])
        tol = COLLISION_TOL
        hit = _in_box(q, pc[cand] - ph[cand] + tol, pc[cand] + ph[cand] - tol).any(axis=1)
        hit_k[todo[cand[hit]]] = True
    return hit_k


def _closing_region(sp: _ScenePoints, rot_w, t_w, widths, depths, boxes):
    """Finger collisions, samples between the pads, and the contact mu.

    Returns:
        finger_hit (K,) bool; counts (K, M) samples of each object in the
        closing region; mu (K,) from :func:`_contacts_mu` (inf where none).
    """
    k, n_obj, tol = len(t_w), len(sp.object_ids), COLLISION_TOL
    finger_hit = np.zeros(k, dtype=bool)
    counts = np.zeros((k, max(n_obj, 1)), dtype=np.int64)
    mu = np.full(k, np.inf)
    # One box enclosing both fingers and the closing region.
    near_c = np.stack([depths - g.FINGER_LENGTH / 2, np.zeros(k), np.zeros(k)], axis=1)
    near_h = np.stack(
        [
            np.full(k, g.FINGER_LENGTH / 2),
            np.minimum(g.MAX_WIDTH, widths + PRESHAPE_MARGIN) / 2 + g.FINGER_THICKNESS,
            np.full(k, max(g.FINGER_HEIGHT, g.PAD_HEIGHT) / 2),
        ],
        axis=1,
    )
    cand, chunk = sp.pairs_near_boxes(t_w + (rot_w @ near_c[:, :, None])[..., 0], rot_w, near_h)
    if len(cand) == 0:
        return finger_hit, counts, mu
    q = _local_points(sp, cand, chunk, rot_w, t_w)
    for key in ("finger_pos", "finger_neg", "preshape_pos", "preshape_neg"):
        fc, fh = boxes[key]
        hit = _in_box(q, fc[cand] - fh[cand] + tol, fc[cand] + fh[cand] - tol).any(axis=1)
        finger_hit[cand[hit]] = True
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    dep, wh = depths[cand, None], widths[cand, None] / 2
    foot = (x > dep - g.PAD_LENGTH) & (x < dep) & (np.abs(z) < g.PAD_HEIGHT / 2)
    # Contact candidates may touch the open jaw faces (within tol); inner ones lie between them.
    pi, gi = np.nonzero(foot & (np.abs(y) <= wh + tol))
    ct, qt = cand[pi], q[pi, gi]
    obj = sp.chunk_obj[chunk[pi], gi]
    inner = np.abs(qt[:, 1]) <= widths[ct] / 2
    counts = np.bincount(ct[inner] * n_obj + obj[inner], minlength=k * n_obj).reshape(k, n_obj)
    assigned = np.where(counts.sum(axis=1) > 0, counts.argmax(axis=1), -1)
    f = sp.chunk_face[chunk[pi], gi]
    n_loc = (sp.chunk_nrm[chunk[pi[f]], gi[f]][:, None, :] @ rot_w[ct[f]])[:, 0, :]
    mu = _contacts_mu(k, ct[f], qt[f], n_loc, obj[f], assigned, widths)
    return finger_hit, counts, mu


# --------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------
def label_grasps(
    cands: GraspCandidates,
    T_world_cam: np.ndarray,
    scene: SceneGeometry,
    *,
    gripper: str = "2f85",
    spacing: float = SAMPLE_SPACING,
    floor_slack: float = GUARD_SLACK,
) -> GraspLabels:
    """Analytic ground truth of every candidate against the exact scene.

    Args:
        cands: K candidates in the camera frame.
        T_world_cam: (4, 4) camera pose in the world.
        scene: object meshes and static cell boxes, world frame.
        gripper: gripper model; only ``"2f85"``.
        spacing: surface sample spacing [m]. ``EMPTY_MIN_POINTS`` assumes the
            default; other spacings rescale it to the same surface area.
        floor_slack: how far short of the grasp pose a guarded approach that
            halts on the cell still closes [m] (the executor's GUARD_SLACK;
            0 makes any overlap with the cell a collision).

    Returns:
        GraspLabels with (K,) ``mu`` (smallest of MU_LEVELS in force closure,
        inf for none / collision / empty), ``collision``, ``empty`` and
        ``object_id`` (object with the most samples between the pads, -1 when
        empty).
    """
    if gripper not in _GRIPPERS:
        raise unknown("gripper", gripper, _GRIPPERS)
    k = len(cands)
    if k == 0:
        z = np.zeros(0)
        return GraspLabels(z, z.astype(bool), z.astype(bool), z.astype(np.int64))
    rot_w, t_w = _to_world(cands, T_world_cam)
    widths = np.clip(cands.widths, 0.0, g.MAX_WIDTH)
    depths = cands.depths
    # the guarded approach halts on the cell: label each grasp where it would close
    shift = _guard_shift(rot_w, t_w, widths, depths, scene.boxes, floor_slack)
    collision = ~np.isfinite(shift)
    shift[collision] = 0.0
    t_w = t_w - shift[:, None] * rot_w[:, :, 0]
    boxes = _gripper_boxes(widths, depths, g.PREGRASP_OFFSET - shift)
    sp = _ScenePoints(scene, spacing)

    collision |= _palm_collision(sp, rot_w, t_w, boxes["palm"], skip=collision)
    collision |= _palm_collision(sp, rot_w, t_w, boxes["camera"], skip=collision)
    finger_hit, counts, mu = _closing_region(sp, rot_w, t_w, widths, depths, boxes)
    collision |= finger_hit

    empty = counts.sum(axis=1) < EMPTY_MIN_POINTS * (SAMPLE_SPACING / spacing) ** 2
    object_id = np.full(k, -1, dtype=np.int64)
    if len(sp.object_ids):
        object_id = np.where(empty, -1, sp.object_ids[counts.argmax(axis=1)])
    mu = np.where(collision | empty, np.inf, mu)
    return GraspLabels(mu=mu, collision=collision, empty=empty, object_id=object_id.astype(np.int64))
