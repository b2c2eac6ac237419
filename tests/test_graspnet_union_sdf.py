"""The ``graspnet`` SDF of an object made of several convex parts: inside, minus the distance to the
boundary of their union (as SDFGen computes it on the union mesh), not to the nearest face of one
part; a face shared by two parts is not surface."""

import numpy as np
import pytest
import trimesh

from grare_sim.labels import graspnet_model as GM

H = 0.02  # the L's thickness (z) [m]
# the L's outline in x-y: two 20 mm arms, 60 mm long
OUTLINE = np.array([(0.0, 0.0), (0.06, 0.0), (0.06, 0.02), (0.02, 0.02), (0.02, 0.06), (0.0, 0.06)])


def _box(lo, hi):
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def _l_shape(overlap: bool):
    """The L as two boxes: touching along y = 20 mm (as a convex decomposition cuts), or overlapping."""
    arm = _box([0.0, 0.0, 0.0], [0.06, 0.02, H])
    leg = _box([0.0, 0.0 if overlap else 0.02, 0.0], [0.02, 0.06, H])
    return trimesh.util.concatenate([arm, leg])


def _inside_distance(p):
    """Exact distance from points inside the L to its boundary: the 2-D outline's edges, top and bottom."""
    a, b = OUTLINE, np.roll(OUTLINE, -1, axis=0)
    xy = p[:, None, :2]
    t = np.clip(np.einsum("nej,ej->ne", xy - a, b - a) / np.einsum("ej,ej->e", b - a, b - a), 0.0, 1.0)
    d2d = np.linalg.norm(xy - (a + t[..., None] * (b - a)), axis=2).min(axis=1)
    return np.minimum(d2d, np.minimum(p[:, 2], H - p[:, 2]))


@pytest.mark.parametrize("overlap", [False, True])
def test_inside_distance_is_to_the_union_surface(overlap):
    mesh = _l_shape(overlap)
    model = GM.graspnet_model(mesh, disk_cache=False)
    axes, _, _ = GM.sdfgen_grid(mesh.vertices)
    axes = axes.astype(np.float64)
    idx = np.nonzero(model.sdf < 0)
    pts = np.stack([axes[0][idx[0]], axes[1][idx[1]], axes[2][idx[2]]], axis=1)
    want = _inside_distance(pts)
    inside = want > 1e-7  # nodes on a face (to rounding) may read either sign
    got = -model.sdf[idx]
    assert inside.sum() > 10_000
    assert np.allclose(got[inside], want[inside], rtol=1e-5, atol=1e-9)  # the file's 6 digits
    # every node inside the L is inside the model
    k = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    assert np.all(model.sdf.reshape(-1)[_inside_distance_mask(k)] < 0)


def _inside_distance_mask(p, margin=1e-6):
    """Points strictly inside the L (by ``margin``)."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    in_z = (z > margin) & (z < H - margin)
    arm = (x > margin) & (x < 0.06 - margin) & (y > margin) & (y < 0.02 - margin)
    leg = (x > margin) & (x < 0.02 - margin) & (y > margin) & (y < 0.06 - margin)
    return in_z & (arm | leg)


def test_a_face_between_parts_is_not_surface():
    """Next to the face the two touching boxes share, the node is 10 mm deep, not 1 mm."""
    mesh = _l_shape(overlap=False)
    model = GM.graspnet_model(mesh, disk_cache=False)
    axes, _, _ = GM.sdfgen_grid(mesh.vertices)
    axes = axes.astype(np.float64)
    i = [int(np.argmin(np.abs(axes[d] - c))) for d, c in enumerate((0.01, 0.021, 0.01))]
    p = np.array([[axes[d][i[d]] for d in range(3)]])
    assert abs(p[0, 1] - 0.02) < 0.002 and _inside_distance(p)[0] > 0.009
    assert model.sdf[tuple(i)] == pytest.approx(-_inside_distance(p)[0], rel=1e-5)
    # outside, the distance to the nearer part, as before: 2 mm above the arm's top face (under the 6-cell clamp)
    j = [int(np.argmin(np.abs(axes[d] - c))) for d, c in enumerate((0.04, 0.01, H + 0.002))]
    q = np.array([axes[d][j[d]] for d in range(3)])
    assert model.sdf[tuple(j)] == pytest.approx(q[2] - H, rel=1e-5)
