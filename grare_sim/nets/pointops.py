"""PointNet++ point ops in pure torch, with the semantics of the upstream CUDA kernels.

graspnet-baseline's ``pointnet2/_ext_src`` (shared by Scale-Balanced-Grasp)
defines what each op returns; these are vectorised re-implementations of
that behaviour, float32 arithmetic in the kernels' order so that results
agree bit for bit where the kernels do plain float math:

* :func:`furthest_point_sample`: starts at index 0, distances start at 1e10,
  points with ``|p|^2 <= 1e-3`` are never picked (sampling_gpu.cu); ties go
  where the kernel's block reduction puts them (lowest ``k % block``, then
  lowest ``k``).
* :func:`ball_query`, :func:`cylinder_query`: the first ``nsample`` hits in
  index order, the remaining slots filled with the first hit, zeros when
  there is none (ball_query_gpu.cu, cylinder_query_gpu.cu). Strict ``<``
  tests, as the kernels.
* :func:`three_nn`: the three nearest known points, ties to the lower index,
  returning ``sqrt`` of the squared distances (pointnet2_utils.ThreeNN).
* :func:`gather_points`, :func:`group_points`, :func:`three_interpolate`.

Shapes follow upstream: xyz (B, N, 3), features (B, C, N), indices int64.
"""

from __future__ import annotations

import math

import torch

#: pointnet2 cuda_utils.h TOTAL_THREADS: the largest FPS block.
_TOTAL_THREADS = 512


#: Centres per query group (see _local_chunks); smaller groups test fewer far points.
CHUNK_CENTRES = 32


def _block_size(n: int) -> int:
    """opt_n_threads(n) of cuda_utils.h: the power of two <= n, capped at 512."""
    if n < 1:
        return 1
    pow2 = int(math.log(float(n)) / math.log(2.0))
    return max(min(1 << pow2, _TOTAL_THREADS), 1)


def furthest_point_sample(xyz: torch.Tensor, npoint: int) -> torch.Tensor:
    """(B, npoint) int64 indices of iterative furthest point sampling over (B, N, 3) float32 points."""
    B, n, _ = xyz.shape
    out = torch.zeros(B, npoint, dtype=torch.int64, device=xyz.device)
    if npoint <= 1 or n == 0:
        return out
    # Visit order in which the kernel's reduction prefers equal maxima: thread k % bs, then k.
    bs = _block_size(n)
    k = torch.arange(n, device=xyz.device)
    perm = torch.argsort((k % bs) * n + k)
    pts = xyz[:, perm].float()
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
    valid = ((x * x) + (y * y)) + (z * z) > 1e-3
    temp = torch.full((B, n), 1e10, dtype=torch.float32, device=xyz.device)
    neg = torch.full_like(temp, -1.0)
    rows = torch.arange(B, device=xyz.device)
    old = torch.zeros(B, dtype=torch.int64, device=xyz.device)  # original index 0
    inv = torch.empty_like(perm)
    inv[perm] = k
    cur = inv[old]  # position of index 0 in the visit order
    for j in range(1, npoint):
        p = pts[rows, cur]  # (B, 3)
        dx = x - p[:, :1]
        dy = y - p[:, 1:2]
        dz = z - p[:, 2:3]
        d = ((dx * dx) + (dy * dy)) + (dz * dz)
        temp = torch.where(valid, torch.minimum(d, temp), temp)
        cur = torch.argmax(torch.where(valid, temp, neg), dim=1)  # first maximum in visit order
        out[:, j] = perm[cur]
    return out


def gather_points(features: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(B, C, N) features at (B, M) indices -> (B, C, M)."""
    B, C, _ = features.shape
    return torch.gather(features, 2, idx.long().unsqueeze(1).expand(B, C, idx.shape[1]))


def group_points(features: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(B, C, N) features at (B, M, S) indices -> (B, C, M, S)."""
    B, C, _ = features.shape
    M, S = idx.shape[1:]
    flat = idx.long().reshape(B, 1, M * S).expand(B, C, M * S)
    return torch.gather(features, 2, flat).reshape(B, C, M, S)


def _first_hits(mask: torch.Tensor, nsample: int) -> torch.Tensor:
    """(Q, N) bool hits -> (Q, nsample) first hit indices, padded with the first hit, zeros for none."""
    Q, n = mask.shape
    out = torch.zeros(Q, nsample, dtype=torch.int64, device=mask.device)
    cnt = torch.cumsum(mask, dim=1, dtype=torch.int32)
    sel = mask & (cnt <= nsample)
    q, col = torch.nonzero(sel, as_tuple=True)
    out[q, cnt[q, col].long() - 1] = col
    total = cnt[:, -1].clamp(max=nsample).long() if n else torch.zeros(Q, dtype=torch.int64, device=mask.device)
    slot = torch.arange(nsample, device=mask.device)
    return torch.where(slot[None, :] < total[:, None], out, out[:, :1])


def _mapped(cand: torch.Tensor, local: torch.Tensor, hit: torch.Tensor) -> torch.Tensor:
    """Candidate-local first hits -> point indices; rows without a hit stay 0 (the kernel's zeros)."""
    return torch.where(hit.any(dim=1, keepdim=True), cand[local], torch.zeros_like(local))


def _spread(v: torch.Tensor) -> torch.Tensor:
    """Bits of a 10-bit integer spread three apart (for a Morton code)."""
    v = v & 0x3FF
    v = (v | (v << 16)) & 0x30000FF
    v = (v | (v << 8)) & 0x300F00F
    v = (v | (v << 4)) & 0x30C30C3
    return (v | (v << 2)) & 0x9249249


def _local_chunks(centres: torch.Tensor, points: torch.Tensor, reach: float, size: int = CHUNK_CENTRES):
    """Spatially compact groups of centres and, per group, the points that can be within ``reach``.

    Centres are visited in Morton order of a ``reach`` grid, ``size`` at a
    time; a group's candidates are the points inside its bounding box grown
    by ``reach`` (+ a 1e-4 m guard against rounding), in index order, so the
    first hits among them are the first hits among all points.

    Yields:
        (centre indices (Q,), candidate point indices (W,)).
    """
    m = centres.shape[0]
    if m == 0:
        return
    lo = centres.min(dim=0).values
    cell = torch.clamp(((centres - lo) / max(reach, 1e-6)).floor().long(), 0, 1023)
    code = (_spread(cell[:, 0]) << 2) | (_spread(cell[:, 1]) << 1) | _spread(cell[:, 2])
    order = torch.argsort(code, stable=True)
    grow = reach + 1e-4
    for s in range(0, m, size):
        sel = order[s:s + size]
        c = centres[sel]
        bmin = c.min(dim=0).values - grow
        bmax = c.max(dim=0).values + grow
        inside = ((points >= bmin) & (points <= bmax)).all(dim=1)
        yield sel, torch.nonzero(inside, as_tuple=True)[0]


def ball_query(radius: float, nsample: int, xyz: torch.Tensor, new_xyz: torch.Tensor) -> torch.Tensor:
    """(B, M, nsample) indices of points of ``xyz`` (B, N, 3) with ``d^2 < radius^2`` from each centre."""
    B, m, _ = new_xyz.shape
    r2 = torch.tensor(radius, dtype=torch.float32) * torch.tensor(radius, dtype=torch.float32)
    out = torch.zeros(B, m, nsample, dtype=torch.int64, device=xyz.device)
    for b in range(B):
        for sel, cand in _local_chunks(new_xyz[b], xyz[b], float(radius)):
            if len(cand) == 0:
                continue
            c = new_xyz[b, sel]
            p = xyz[b, cand]
            dx = c[:, :1] - p[None, :, 0]
            dy = c[:, 1:2] - p[None, :, 1]
            dz = c[:, 2:3] - p[None, :, 2]
            d2 = ((dx * dx) + (dy * dy)) + (dz * dz)
            out[b, sel] = _mapped(cand, _first_hits(d2 < r2, nsample), d2 < r2)
    return out


def cylinder_query(radius, hmin: float, hmax, nsample: int, xyz: torch.Tensor, new_xyz: torch.Tensor,
                   rot: torch.Tensor):
    """Indices of points in each oriented cylinder: ``y'^2 + z'^2 < r^2`` and ``hmin < x' < hmax``.

    ``p' = R^T (p - c)`` with ``R = rot`` (B, M, 3, 3) (cylinder to camera frame).
    ``hmax`` may be a list (GraspNet's four crop depths) and ``radius`` too
    (SBG's four crop radii): the queries share the rotated coordinates.

    Returns:
        (B, M, nsample) int64; a list over ``hmax`` when it is a list; a list
        over ``radius`` (of those) when it is a list.
    """
    many_h = isinstance(hmax, (list, tuple))
    many_r = isinstance(radius, (list, tuple))
    hmaxs = list(hmax) if many_h else [hmax]
    radii = list(radius) if many_r else [radius]
    B, m, _ = new_xyz.shape
    f32 = lambda v: torch.tensor(v, dtype=torch.float32)  # noqa: E731  (the kernel's float arguments)
    r2s = [f32(r) * f32(r) for r in radii]
    lo = f32(hmin)
    his = [f32(h) for h in hmaxs]
    reach = math.sqrt(max(radii) ** 2 + max([hmin ** 2] + [h ** 2 for h in hmaxs]))  # bounding ball of every cylinder
    outs = [[torch.zeros(B, m, nsample, dtype=torch.int64, device=xyz.device) for _ in hmaxs] for _ in radii]
    R = rot.reshape(B, m, 9)
    for b in range(B):
        for sel, cand in _local_chunks(new_xyz[b], xyz[b], reach):
            if len(cand) == 0:
                continue
            c = new_xyz[b, sel]
            r = R[b, sel]
            p = xyz[b, cand]
            x = p[None, :, 0] - c[:, :1]
            y = p[None, :, 1] - c[:, 1:2]
            z = p[None, :, 2] - c[:, 2:3]
            x_rot = (r[:, 0:1] * x + r[:, 3:4] * y) + r[:, 6:7] * z
            y_rot = (r[:, 1:2] * x + r[:, 4:5] * y) + r[:, 7:8] * z
            z_rot = (r[:, 2:3] * x + r[:, 5:6] * y) + r[:, 8:9] * z
            d2 = (y_rot * y_rot) + (z_rot * z_rot)
            above = x_rot > lo
            for per_r, r2 in zip(outs, r2s):
                base = (d2 < r2) & above
                for out, hi in zip(per_r, his):
                    hit = base & (x_rot < hi)
                    out[b, sel] = _mapped(cand, _first_hits(hit, nsample), hit)
    res = [per_r if many_h else per_r[0] for per_r in outs]
    return res if many_r else res[0]


def three_nn(unknown: torch.Tensor, known: torch.Tensor):
    """Three nearest ``known`` (B, M, 3) points of each ``unknown`` (B, N, 3) point.

    Returns:
        dist (B, N, 3) float32 = sqrt of the squared distances (inf where
        M < 3), idx (B, N, 3) int64; ties to the lower index.
    """
    B, n, _ = unknown.shape
    m = known.shape[1]
    ux, uy, uz = (unknown[..., i][..., None] for i in range(3))
    kx, ky, kz = (known[..., i][:, None, :] for i in range(3))
    dx, dy, dz = ux - kx, uy - ky, uz - kz
    d = ((dx * dx) + (dy * dy)) + (dz * dz)  # (B, N, M)
    vals, idx = torch.sort(d, dim=2, stable=True)
    vals, idx = vals[..., :3], idx[..., :3]
    if m < 3:  # the kernel leaves best = 1e40 (inf in float) and index 0
        pad = 3 - m
        vals = torch.cat([vals, torch.full((B, n, pad), float("inf"), dtype=vals.dtype, device=vals.device)], 2)
        idx = torch.cat([idx, torch.zeros(B, n, pad, dtype=idx.dtype, device=idx.device)], 2)
    return torch.sqrt(vals), idx


def three_interpolate(features: torch.Tensor, idx: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """(B, C, M) features, (B, N, 3) indices and weights -> (B, C, N) weighted sums (kernel's order)."""
    g = [gather_points(features, idx[..., i]) for i in range(3)]
    w = [weight[..., i].unsqueeze(1) for i in range(3)]
    return (g[0] * w[0] + g[1] * w[1]) + g[2] * w[2]
