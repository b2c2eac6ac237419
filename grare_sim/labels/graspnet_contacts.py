"""dex-net's point-contact force-closure test on the evaluator's SDF (``graspnet`` label mode).

Jaw contacts by marching the SDF, surface normals by a stencil plane fit, and the
smallest friction coefficient passing the antipodal test (see :mod:`grare_sim.labels.graspnet`).
"""

from __future__ import annotations

import numpy as np

from grare_sim.labels.graspnet_model import GraspnetModel, _to_grid, _to_obj, sdf_at
from grare_sim.grasps import MU_LEVELS

# dex-net: Grasp.samples_per_grid, Sdf3D.surface_normal(delta=1.5), find_zero_crossing_quadratic(eps=1.0)
SAMPLES_PER_GRID = 2
NORMAL_DELTA = 1.5
ZC_EPS = 1.0
#: find_zero_crossing_quadratic rejects a crossing whose fitted quadratic has |a| below this [m per cell^2]
ZC_MIN_A = 1e-10


def _zero_crossing(x1, y1, x2, y2, x3, y3, min_a=ZC_MIN_A):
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
    ok &= np.isfinite(w).all(axis=1) & (np.abs(a) >= min_a) & (a != 0)  # a = 0: no quadratic at all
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


def _find_contacts(model: GraspnetModel, start: np.ndarray, direction: np.ndarray, half: np.ndarray, num: np.ndarray,
                   min_a: float = ZC_MIN_A):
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
    zc, ok = _zero_crossing(g(i0), s(i0), g(i0 + 1), s(i0 + 1), g(i0 + 2), s(i0 + 2), min_a)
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


def force_closure_mu(model: GraspnetModel, centers: np.ndarray, axes: np.ndarray, widths: np.ndarray,
                     min_a: float = ZC_MIN_A) -> np.ndarray:
    """dex-net's minimal force-closure mu of parallel-jaw point grasps on one object (object frame).

    Args:
        centers: (n, 3) jaw centres ``t + depth x`` [m]; axes: (n, 3) closing axes; widths: (n,) [m].
        min_a: dex-net's degenerate-quadratic threshold (0 turns the rule off, to count what it decides;
            an exactly zero a is still no crossing).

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
    p1, f1 = _find_contacts(model, g1, axes, half - 0.0 / 2, num, min_a)
    p2, f2 = _find_contacts(model, g2, -axes, half - 0.0 / 2, num, min_a)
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
