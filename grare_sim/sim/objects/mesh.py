"""Mesh processing of the build: a solid (manifold3d), simplification, capped hulls, coacd parts."""

from __future__ import annotations

import numpy as np
import trimesh

from grare_sim.sim.objects.library import RECIPE


def _to_manifold(mesh: trimesh.Trimesh):
    import manifold3d as mf

    return mf.Manifold(mf.Mesh(vert_properties=np.asarray(mesh.vertices, np.float32),
                               tri_verts=np.asarray(mesh.faces, np.uint32)))


def _manifold_to_trimesh(solid) -> trimesh.Trimesh:
    m = solid.to_mesh()
    return trimesh.Trimesh(np.asarray(m.vert_properties, np.float64)[:, :3], np.asarray(m.tri_verts), process=False)


def _solid(mesh: trimesh.Trimesh):
    """A manifold3d solid of ``mesh`` (repairing a few bad edges), or None."""
    import manifold3d as mf

    solid = _to_manifold(mesh)
    if solid.status() != mf.Error.NoError:
        solid = _to_manifold(_cut_nonmanifold(mesh))
    if solid.status() != mf.Error.NoError or solid.volume() <= 0:
        return None
    return solid


def _cut_nonmanifold(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Remove faces on edges shared by more than two faces, then fill the holes."""
    m = mesh.copy()
    m.update_faces(m.unique_faces())
    m.update_faces(m.nondegenerate_faces())
    _, inverse, counts = np.unique(m.edges_sorted, axis=0, return_inverse=True, return_counts=True)
    bad = (counts[inverse.ravel()] > 2).reshape(-1, 3).any(axis=1)
    m.update_faces(~bad)
    m.remove_unreferenced_vertices()
    trimesh.repair.fill_holes(m)
    return m


def _simplify(solid, target: int) -> trimesh.Trimesh:
    """Simplify to <= ``target`` faces where a bounded tolerance allows it.

    manifold3d's simplify is not monotone past a few mm on thin walls (they
    fold and the volume turns negative), so the tolerance is capped and a
    step that changes the volume by more than 3 % is rejected.
    """
    if solid.num_tri() <= target:
        return _manifold_to_trimesh(solid)
    volume, best, tol = solid.volume(), solid, 2e-4
    while tol <= RECIPE["simplify_max_tol"]:
        s = solid.simplify(tol)
        if abs(s.volume() - volume) <= 0.03 * volume and s.num_tri() < best.num_tri():
            best = s
        if best.num_tri() <= target:
            break
        tol *= 1.4
    return _manifold_to_trimesh(best)


def _capped_hull(points: np.ndarray) -> trimesh.Trimesh:
    """Convex hull of ``points`` with at most ``hull_max_verts`` vertices.

    Over the cap, the hull is rebuilt from a farthest-point sample of its
    vertices (deterministic; moves the surface inward by under a millimetre
    on round objects).
    """
    hull = trimesh.convex.convex_hull(points)
    cap = RECIPE["hull_max_verts"]
    if len(hull.vertices) <= cap:
        return hull
    return trimesh.convex.convex_hull(_farthest_points(np.asarray(hull.vertices), cap))


def _farthest_points(points: np.ndarray, k: int) -> np.ndarray:
    """Greedy farthest-point sample of ``k`` rows, starting from the farthest from the centroid."""
    chosen = [int(np.argmax(((points - points.mean(0)) ** 2).sum(1)))]
    dist = ((points - points[chosen[0]]) ** 2).sum(1)
    for _ in range(k - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, ((points - points[chosen[-1]]) ** 2).sum(1))
    return points[chosen]


def _coacd(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """Approximate convex decomposition, merged down to ``max_parts`` exactly convex parts."""
    import coacd

    coacd.set_log_level("error")
    raw = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), **RECIPE["coacd"])
    clouds = [np.asarray(v, dtype=np.float64) for v, _ in raw if len(v) >= 4]
    parts = [_capped_hull(p) for p in _merge_parts(clouds, RECIPE["max_parts"])]
    parts = [p for p in parts if p.volume > 1e-9]  # drop slivers under 1 mm^3
    return parts or [_capped_hull(mesh.vertices)]


def _merge_parts(clouds: list[np.ndarray], max_parts: int) -> list[np.ndarray]:
    """Greedily merge convex parts until ``max_parts`` remain.

    Each step merges the pair whose joint hull adds the least volume (the
    V-HACD criterion), so adjacent pieces of a wall merge before a merge
    would fill a cavity. Deterministic: ties go to the first pair found.
    All pairs are scored (coacd at threshold 0.08 gives at most ~60 pieces,
    so this stays well under a second).

    Args:
        clouds: vertex arrays of convex parts [m].
        max_parts: upper bound on the parts returned.

    Returns:
        Hull vertex arrays of the merged parts.
    """
    from scipy.spatial import ConvexHull, QhullError

    def hull(points):
        try:
            h = ConvexHull(points)
        except QhullError:  # flat or degenerate part
            return points, 0.0
        return points[h.vertices], h.volume

    pts, vol = [], []
    for c in clouds:
        p, v = hull(c)
        pts.append(p)
        vol.append(v)
    alive = list(range(len(pts)))
    cost = {}  # (i, j) -> (added volume, merged hull vertices, merged volume)

    def pair(i, j):
        p, v = hull(np.vstack([pts[i], pts[j]]))
        cost[(i, j)] = (v - vol[i] - vol[j], p, v)

    for a, i in enumerate(alive):
        for j in alive[a + 1:]:
            pair(i, j)
    while len(alive) > max_parts:
        i, j = min(cost, key=lambda k: cost[k][0])
        _, p, v = cost[(i, j)]
        pts.append(p)
        vol.append(v)
        alive = [k for k in alive if k not in (i, j)]
        cost = {k: c for k, c in cost.items() if i not in k and j not in k}
        new = len(pts) - 1
        for k in alive:
            pair(k, new)
        alive.append(new)
    return [pts[k] for k in alive]
