"""Built-in ``antipodal`` detector: GPG-style grasp sampling on the observed cloud.

No learned weights and no privileged input: only the depth image and the
intrinsics of the frame are used (never segmentation or scene geometry).

Pipeline, per frame:

1. Back-project the depth image with a pixel stride and voxel-downsample it.
2. Find the support (:func:`grare_sim.geometry.support.split_support`): the
   dominant plane facing the camera (MSAC with a 4 mm band, then the densest
   1 mm slice, refitted), then a higher parallel plane when one covers a
   large area (a bin floor above the table). Points up to
   max(``plane_clearance``, 4 x the floor's noise) above the support (about
   3 mm), and every point below it, are background; the rest is the *object
   cloud*. Large steep planes with nothing behind them (bin walls, vertical or
   flared) stay obstacles but give no seeds.
3. PCA normals over k nearest object points, oriented towards the camera.
4. Seeds are drawn from the object cloud. Each seed gets a set of hand
   orientations (rows of ``R_cam_grasp``: approach a, closing y, height z):
   top-down approaches along the support normal with the closing axis along
   the projected surface normal (or the seed patch's narrow direction) and
   rotated about the approach; the same tilted by 25 and 45 degrees (about
   the closing axis, and within the closing plane: a side grasp); approaches
   against the surface normal where it tilts more than 15 degrees (a face on
   a sloped wall or a leaning object), closing at 0 / 45 / 90 / 135 degrees;
   and Darboux frames (closing along the normal, approach in the tangent
   plane, rotated by 0 / +-45 degrees). Approaches more than ``MAX_TILT``
   (55 degrees) off "down" are dropped.
5. Each hypothesis' neighbourhood is projected into its grasp frame and
   reduced to two *profiles* over the closing axis (2.5 mm bins): the
   smallest approach coordinate of the points in the finger-height slab and
   in the palm-height slab. From them, per lateral hand offset (GPG's
   sideways search, hand open at the stroke): how far the fingers and the palm
   can advance before touching the cloud (or the support plane), and the top
   of what lies between the fingers. The middle collision-free offset wins;
   the depth is the largest of (a seeded target in [15, 40] mm, 30, 20,
   10 mm, or down to 4 mm where the support stops the fingertips first: a
   thin object on the floor) that the collision limit allows and at which the points between
   the jaws span at most the stroke minus the margins; the hand is then
   re-centred on that span, the width set to span + 2 * ``width_margin``, and
   fingers and palm re-checked at the new place, and against the wall planes
   extended behind what hides them (:mod:`.antipodal_walls`).
6. Confidence from observed geometry only: antipodality of the normals near
   the two jaws, number of points between the fingers, approach alignment
   with "down", centredness of the enclosed points and depth. It is meant to
   be informative but imperfect: it cannot see occluded sides, friction or
   mass (:mod:`grare_sim.detectors.antipodal_confidence`).
7. Near-duplicates (same 1 cm TCP cell and 15-degree axes) are merged, and the
   ``max_candidates`` best are returned sorted by confidence.

The hand is the detector's ``gripper`` (by default the default robot's 2F-85: 85 mm
stroke, 10 mm fingers, 50 mm palm half-width); its stroke, finger thickness and palm
half-width must be multiples of the 2.5 mm profile bin. All randomness comes from a
Generator seeded with ``(seed, hash of the depth bytes)``: the same frame always gives
the same candidates.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from ..robots.spec import GripperSpec, RobotSpec, get_gripper
from ..geometry.pointcloud import pca_normals, unit, voxel_centroids, workspace_mask
from ..geometry.support import split_support
from ..types import GraspCandidates, RGBDFrame
from .antipodal_confidence import grasp_confidence
from .antipodal_profiles import _BIN, _C0, _OFFSETS, _Y_HALF, closing_profiles, hand_bins, window_min
from .antipodal_walls import clear_of_walls
from .common import DEFAULT_MAX_CANDIDATES, DEPTH_MAX, DEPTH_MIN, GRASP_HEIGHT, frame_rng

#: Shallowest depth [m] where the support, not the cloud, stops the fingers (a thin object lying
#: on the floor: the fingertips close 1 mm above the floor, on its sides).
THIN_DEPTH_MIN = 0.004
#: Fallback depths tried below the seeded target [m].
_DEPTH_LEVELS = (0.03, 0.02, 0.01)
#: Fingertips stay this far above the support [m] (the approach is guarded). Either choice decides a
#: hard scene on paper10 seed 0: at 1 mm the oracle clears 10/10 (MCF 2) and the detector order repeats
#: an empty floor-level scissors grasp (scene 9); at 3 mm the oracle's trajectory leaves scene 10's
#: superquadric where only mu >= 1 grasps exist (MCF 22).
FLOOR_CLEARANCE = 0.001
#: Clearance kept between the hand and the cloud [m].
_SAFETY = 0.002

#: Most an approach may tilt off "down" (towards the support) [deg]. The UR3 reaches 45-60 degree
#: tilts over the whole tray only sideways (benchmarks/bench_detectors.py --reach), and
#: episode.approach_axis_ok allows 78.
MAX_TILT = 55.0

#: Upper bound on max_candidates (GraspNet evaluation keeps at most 1024 per frame).
MAX_CANDIDATES_LIMIT = 1024


class AntipodalDetector:
    """GPG-style antipodal sampler for a parallel-jaw gripper (see the module docstring).

    Args:
        seed: base seed; combined with a hash of each frame's depth bytes.
        max_candidates: most candidates returned per frame (1..1024).
        num_seeds: surface seeds per frame (default ``max(160, 0.9 * max_candidates)``).
        voxel_size: cloud resolution [m] (3-5 mm is sensible).
        stride: pixel stride of the back-projection.
        max_depth: ignore depth beyond this range [m].
        plane_clearance: points this close to the support count as support [m].
        width_margin: free space left on each side of the enclosed points [m].
        neighbours: nearest object points gathered per seed for collision checks.
        normal_k: nearest points per PCA normal.
        gripper: the hand (a spec, or a registered robot's gripper by name, e.g. ``"2f85"``;
            None: the default robot's).
    """

    name = "antipodal"

    def __init__(self, seed: int = 0, max_candidates: int = DEFAULT_MAX_CANDIDATES, *, num_seeds: int | None = None,
                 voxel_size: float = 0.005, stride: int = 2, max_depth: float = 1.5,
                 plane_clearance: float = 0.003, width_margin: float = 0.005,
                 neighbours: int = 512, normal_k: int = 10, gripper: GripperSpec | RobotSpec | str | None = None):
        if not (1 <= int(max_candidates) <= MAX_CANDIDATES_LIMIT):
            raise ConfigError(f"max_candidates must be in [1, {MAX_CANDIDATES_LIMIT}], got {max_candidates!r}")
        if not (0.001 <= voxel_size <= 0.02):
            raise ConfigError(f"voxel_size must be in [0.001, 0.02] m, got {voxel_size!r}")
        if abs(width_margin / _BIN - round(width_margin / _BIN)) > 1e-6 or not (0 <= width_margin <= 0.01):
            raise ConfigError(f"width_margin must be a multiple of {_BIN} m in [0, 0.01], got {width_margin!r}")
        self.seed = int(seed)
        self.max_candidates = int(max_candidates)
        self.num_seeds = int(num_seeds) if num_seeds is not None else max(160, math.ceil(0.9 * self.max_candidates))
        self.voxel_size = float(voxel_size)
        self.stride = int(stride)
        self.max_depth = float(max_depth)
        self.plane_clearance = float(plane_clearance)
        self.width_margin = float(width_margin)
        self.neighbours = int(neighbours)
        self.normal_k = int(normal_k)
        self.gripper = get_gripper(gripper)
        self._hand = hand_bins(self.gripper)

    def __repr__(self) -> str:
        return f"AntipodalDetector(seed={self.seed}, max_candidates={self.max_candidates})"

    # ------------------------------------------------------------------
    def detect(self, frame: RGBDFrame) -> GraspCandidates:
        """Grasp candidates in the camera frame, sorted by descending confidence."""
        from scipy.spatial import cKDTree

        rng = frame_rng(self.seed, frame.depth)
        pts, _ = frame.point_cloud(stride=self.stride, max_depth=self.max_depth)
        if len(pts) < 50:
            return GraspCandidates.empty()
        cloud = voxel_centroids(pts, self.voxel_size)
        scene = split_support(cloud, rng, self.plane_clearance, self.normal_k)
        obj = cloud[scene["object"]]
        if len(obj) < 20:
            return GraspCandidates.empty()
        tree = cKDTree(obj)
        normals, nn_dist = pca_normals(obj, tree, self.normal_k)
        seedable = scene["seedable"][scene["object"]] & workspace_mask(frame, obj)
        # Isolated points (flying pixels, specks) give no seeds.
        seedable &= (nn_dist < 2.1 * self.voxel_size).sum(axis=1) >= min(5, self.normal_k)
        cand = np.flatnonzero(seedable)
        if len(cand) == 0:
            return GraspCandidates.empty()
        seeds = np.sort(rng.choice(cand, size=min(self.num_seeds, len(cand)), replace=False))
        return self._grasps(obj, normals, tree, seeds, scene, rng, frame)

    # ------------------------------------------------------------------
    def _orientations(self, normals: np.ndarray, y0: np.ndarray, v: np.ndarray):
        """(M, O, 3) approach and closing axes per seed, and (M, O) validity."""
        m = len(normals)
        vv = np.broadcast_to(v, (m, 3))
        x0 = np.cross(vv, y0)
        A_l: list = []
        Y_l: list = []
        ok_l: list = []
        ones = np.ones(m, bool)
        for phi in (0.0, math.pi / 6, -math.pi / 6, math.pi / 3, -math.pi / 3, math.pi / 2):
            A_l.append(vv)
            Y_l.append(math.cos(phi) * y0 + math.sin(phi) * x0)
            ok_l.append(ones)
        for tilt in (25.0, 45.0):
            ca, sa = math.cos(math.radians(tilt)), math.sin(math.radians(tilt))
            for sgn in (1.0, -1.0):  # tilt about the closing axis
                A_l.append(ca * vv + sgn * sa * x0)
                Y_l.append(y0)
                ok_l.append(ones)
            for sgn in (1.0, -1.0):  # tilt within the closing plane (a side grasp on a flat object)
                A_l.append(ca * vv + sgn * sa * y0)
                Y_l.append(ca * y0 - sgn * sa * vv)
                ok_l.append(ones)
        # Against the surface normal (a face tilted on a sloped wall or a leaning object), at most
        # MAX_TILT off "down", closing at 0 / 45 / 90 / 135 degrees about the approach.
        an = -normals
        cos_t = an @ v
        side = an - cos_t[:, None] * vv
        side = side / np.maximum(np.linalg.norm(side, axis=1), 1e-12)[:, None]
        cm, sm = math.cos(math.radians(MAX_TILT)), math.sin(math.radians(MAX_TILT))
        an = np.where((cos_t < cm)[:, None], cm * vv + sm * side, an)
        tilted = cos_t < math.cos(math.radians(15.0))  # flatter faces are covered by the top-down set
        yn = unit(y0 - (y0 * an).sum(1, keepdims=True) * an)
        xn = np.cross(an, yn)
        for phi in (0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4):
            A_l.append(an)
            Y_l.append(math.cos(phi) * yn + math.sin(phi) * xn)
            ok_l.append(tilted)
        # Darboux frames: closing along the normal, approach in the tangent plane.
        at = vv - (normals @ v)[:, None] * normals
        at_len = np.linalg.norm(at, axis=1)
        at = at / np.maximum(at_len, 1e-12)[:, None]
        bt = np.cross(normals, at)
        for th in (0.0, math.pi / 4, -math.pi / 4):
            A_l.append(math.cos(th) * at + math.sin(th) * bt)
            Y_l.append(normals)
            ok_l.append(at_len > 0.3)
        A = unit(np.stack(A_l, axis=1))
        Y = np.stack(Y_l, axis=1)
        Y = unit(Y - (Y * A).sum(-1, keepdims=True) * A)
        ok = np.stack(ok_l, axis=1) & ((A @ v) >= math.cos(math.radians(MAX_TILT)) - 1e-9)
        return A, Y, ok

    def _frames(self, obj, normals, tree, seeds, v):
        """Each seed's neighbours (indices (M, P), N = padding), its hand orientations (axes (M, O, 3), validity
        (M, O)) and the neighbours' grasp-frame coordinates under each ((M, O, P) X, Y, Z)."""
        M = len(seeds)
        p_seed = obj[seeds]
        n_seed = normals[seeds]

        # Neighbourhoods (object cloud only: the support is handled as a plane).
        k = min(self.neighbours, len(obj))
        dist, nb = tree.query(p_seed, k=k, distance_upper_bound=0.16)
        nb = nb.reshape(M, k)
        dist = dist.reshape(M, k)
        pad = np.vstack([obj, np.full((1, 3), 1e3)])
        Q = (pad[nb] - p_seed[:, None, :]).astype(np.float32)  # (M, P, 3)

        # Closing direction: projected normal, or the patch's narrow direction on flat tops.
        proj = n_seed - (n_seed @ v)[:, None] * v
        plen = np.linalg.norm(proj, axis=1)
        near = (dist < 0.03).astype(np.float64)
        q = Q.astype(np.float64) * near[..., None]
        q = q - (q @ v)[..., None] * v
        cov = np.einsum("mpi,mpj->mij", q, q) / np.maximum(near.sum(1), 1.0)[:, None, None]
        narrow = np.linalg.eigh(cov)[1][:, :, 1]
        narrow = unit(narrow - (narrow @ v)[:, None] * v)
        y0 = np.where((plen > 0.35)[:, None], proj / np.maximum(plen, 1e-12)[:, None], narrow)
        A, Yax, ok = self._orientations(n_seed, y0, v)
        Zax = np.cross(A, Yax)
        n_or = A.shape[1]

        # Grasp-frame coordinates of every neighbour under every orientation.
        rows = np.stack([A, Yax, Zax], axis=2).astype(np.float32)  # (M, O, 3, 3)
        P = Q.shape[1]
        Gc = np.matmul(rows.reshape(M, n_or * 3, 3), Q.transpose(0, 2, 1)).reshape(M, n_or, 3, P)
        return nb, (A, Yax, Zax, ok), (Gc[:, :, 0], Gc[:, :, 1], Gc[:, :, 2])  # X, Y, Z: (M, O, P) views

    def _place(self, prof_f, prof_p, axes, scene, seeds) -> dict | None:
        """Per hypothesis, the middle collision-free lateral offset of the hand open at max_width (None: none
        anywhere): the hypotheses kept ``hv``, their hand centre bins ``c``, the top of what lies between the
        fingers ``top_v`` and the advance left ``avail_v``, with the windowed profiles and the plane's terms."""
        G, (half_open, finger_t, palm_half) = self.gripper, self._hand
        A, Yax, Zax, ok = axes
        n_or = A.shape[1]
        H = len(seeds) * n_or
        up = scene["up"]
        win_f, win_i = window_min(prof_f, (finger_t, 2 * half_open))
        win_p, win_p1 = window_min(prof_p, (2 * palm_half, 2 * palm_half + 1))

        # Per hypothesis and lateral offset (hand open at max_width).
        cs = _C0 + _OFFSETS
        tcp_max = np.minimum(np.minimum(win_f[:, cs - half_open - finger_t], win_f[:, cs + half_open]),
                             win_p[:, cs - palm_half] + G.finger_length) - _SAFETY
        top = win_i[:, cs - half_open]
        a_f, y_f, z_f = A.reshape(H, 3), Yax.reshape(H, 3), Zax.reshape(H, 3)
        out = {"n_or": n_or, "win_f": win_f, "win_p1": win_p1, "a_f": a_f, "y_f": y_f, "z_f": z_f}
        if scene["offset"] is not None:
            h_seed = np.repeat(scene["height"][scene["object"]][seeds], n_or)
            down = -(a_f @ up)  # > 0.5 by the orientation filter
            yu, zu = y_f @ up, np.abs(z_f @ up)
            offs = _OFFSETS * _BIN
            reach = (h_seed[:, None] + offs[None, :] * yu[:, None]
                     - (G.max_width / 2 + G.finger_thickness) * np.abs(yu)[:, None]
                     - G.finger_height / 2 * zu[:, None] - FLOOR_CLEARANCE) / np.maximum(down, 1e-6)[:, None]
            # a thin object on the support: the fingertips reach the floor before DEPTH_MIN
            depth_min: np.ndarray | float = np.where(reach < tcp_max, THIN_DEPTH_MIN, DEPTH_MIN)
            tcp_max = np.minimum(tcp_max, reach)
            out.update(h_seed=h_seed, down=down)
        else:
            depth_min = DEPTH_MIN
        avail = tcp_max - top
        okc = ok.reshape(H)[:, None] & np.isfinite(top) & (avail >= depth_min)
        kk = np.arange(len(cs))
        cnt = okc.sum(1)
        centre = (okc * kk).sum(1) / np.maximum(cnt, 1)
        kc = np.argmin(np.abs(kk[None, :] - centre[:, None]) + (~okc) * 1e3, axis=1)
        hv = np.flatnonzero(cnt > 0)
        if len(hv) == 0:
            return None
        kc = kc[hv]
        out.update(hv=hv, c=cs[kc], top_v=top[hv, kc].astype(np.float64), avail_v=avail[hv, kc].astype(np.float64))
        return out

    def _size(self, prof_f, pl: dict, rng):
        """Depth and width of each placed hypothesis, the hand re-centred on what lies between the jaws: (keep,
        depth, bins lo and hi of the enclosed span, centre yc, width, TCP advance)."""
        G, half_open = self.gripper, self._hand[0]
        hv, c, top_v, avail_v = pl["hv"], pl["c"], pl["top_v"], pl["avail_v"]
        # Depth: seeded target, else the largest GraspNet level that fits.
        target = rng.uniform(0.015, DEPTH_MAX, size=len(hv))
        dmax = np.minimum(target, avail_v)
        levels = np.stack([dmax] + [np.full(len(hv), d) for d in _DEPTH_LEVELS], axis=1)
        allowed = levels <= dmax[:, None] + 1e-9
        inner = np.take_along_axis(prof_f[hv], (c - half_open)[:, None] + np.arange(2 * half_open)[None, :], 1)
        occ = inner[:, None, :] < (top_v[:, None] + levels)[:, :, None]
        first = np.argmax(occ, axis=2)
        last = occ.shape[2] - 1 - np.argmax(occ[:, :, ::-1], axis=2)
        margin_bins = int(round(self.width_margin / _BIN))
        span_ok = (last - first + 1) <= 2 * (half_open - margin_bins)
        feas = allowed & span_ok & occ.any(axis=2)
        lv = np.argmax(feas, axis=1)
        r = np.arange(len(hv))
        keep = feas[r, lv]
        depth = levels[r, lv]
        lo = c - half_open + first[r, lv]
        hi = c - half_open + last[r, lv]
        y_lo = lo * _BIN - _Y_HALF
        y_hi = (hi + 1) * _BIN - _Y_HALF
        yc = 0.5 * (y_lo + y_hi)
        width = np.minimum(y_hi - y_lo + 2 * self.width_margin, G.max_width)
        return keep, depth, lo, hi, yc, width, top_v + depth

    def _clear(self, pl: dict, lo, hi, yc, width, tcp, scene, p_seed) -> np.ndarray:
        """(h,) bool: fingers and palm clear of the cloud, the support and the walls at the re-centred hand."""
        G, finger_t = self.gripper, self._hand[1]
        hv, win_f, win_p1, y_f, z_f = pl["hv"], pl["win_f"], pl["win_p1"], pl["y_f"], pl["z_f"]
        margin_bins = int(round(self.width_margin / _BIN))
        f_left = win_f[hv, np.clip(lo - margin_bins - finger_t, 0, win_f.shape[1] - 1)]
        f_right = win_f[hv, np.clip(hi + 1 + margin_bins, 0, win_f.shape[1] - 1)]
        p_start = np.clip(np.floor((yc - G.palm_half_y + _Y_HALF) / _BIN + 1e-9).astype(int), 0, win_p1.shape[1] - 1)
        palm = win_p1[hv, p_start] + G.finger_length
        ok = (f_left >= tcp + _SAFETY) & (f_right >= tcp + _SAFETY) & (palm >= tcp + _SAFETY)
        if scene["offset"] is not None:
            up = scene["up"]
            yu_v, zu_v = y_f[hv] @ up, np.abs(z_f[hv] @ up)
            low = (pl["h_seed"][hv] - tcp * pl["down"][hv] + yc * yu_v
                   - (width / 2 + G.finger_thickness) * np.abs(yu_v) - G.finger_height / 2 * zu_v)
            ok &= low >= FLOOR_CLEARANCE - 1e-9
        if scene.get("walls"):
            ok &= clear_of_walls(p_seed[hv // pl["n_or"]], pl["a_f"][hv], y_f[hv], z_f[hv], tcp, yc, width, scene,
                                 FLOOR_CLEARANCE, gripper=G)
        return ok

    def _grasps(self, obj, normals, tree, seeds, scene, rng, frame) -> GraspCandidates:
        v = -scene["up"]  # approach reference: towards the support ("from above")
        p_seed = obj[seeds]
        nb, axes, (X, Y, Z) = self._frames(obj, normals, tree, seeds, v)
        prof_f, prof_p = closing_profiles(X, Y, Z, self.gripper)
        pl = self._place(prof_f, prof_p, axes, scene, seeds)
        if pl is None:
            return GraspCandidates.empty()
        keep, depth, lo, hi, yc, width, tcp = self._size(prof_f, pl, rng)
        # Re-check fingers and palm at the re-centred hand.
        keep &= self._clear(pl, lo, hi, yc, width, tcp, scene, p_seed)
        if not keep.any():
            return GraspCandidates.empty()
        hv, top_v = pl["hv"][keep], pl["top_v"][keep]
        yc, width, tcp, depth = yc[keep], width[keep], tcp[keep], depth[keep]
        a_f, y_f, z_f = pl["a_f"], pl["y_f"], pl["z_f"]

        # Confidence from observed geometry.
        mi = hv // pl["n_or"]
        score = grasp_confidence(frame, X, Y, Z, hv, mi, yc, width, tcp, depth, normals, nb, a_f, y_f, z_f, p_seed,
                                 v, self.width_margin, self.gripper)

        # Poses in the camera frame.
        a_v, y_v, z_v = a_f[hv], y_f[hv], z_f[hv]
        t = p_seed[mi] + top_v[:, None] * a_v + yc[:, None] * y_v
        R = np.stack([a_v, y_v, z_v], axis=2)

        # Merge near-duplicates, keep the best.
        tcp_pt = t + depth[:, None] * a_v
        ysign = np.where((y_v @ np.array([0.577, 0.577, 0.577])) < 0, -1.0, 1.0)[:, None]
        key = np.concatenate([np.round(tcp_pt / 0.01), np.round(a_v / 0.25), np.round(y_v * ysign / 0.25)],
                             axis=1).astype(np.int64)
        order = np.argsort(-score, kind="stable")
        _, first_idx = np.unique(key[order], axis=0, return_index=True)
        best = order[np.sort(first_idx)][: self.max_candidates]
        best = best[np.argsort(-score[best], kind="stable")]
        return GraspCandidates(
            rotations=R[best], translations=t[best], widths=width[best],
            heights=np.full(len(best), GRASP_HEIGHT), depths=depth[best], scores=score[best],
        )
