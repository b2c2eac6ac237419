"""grare_sim.geometry.pointcloud: voxel grids, FPS, projection, normals, plane fit, workspace mask, vote."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from grare_sim.geometry import pointcloud as P


def _cloud(n=3000, seed=0):
    return np.random.default_rng(seed).uniform([-0.2, -0.15, 0.3], [0.2, 0.15, 0.6], size=(n, 3))


@pytest.mark.parametrize("spread", [1.0, 200.0])  # a dense box (counting) and a sparse one (sorting)
def test_voxel_grid_centroids_first_and_inverse(spread):
    pts = _cloud() * spread
    voxel = 0.02 * spread
    cent, first, inv = P.voxel_grid(pts, voxel)
    assert len(cent) == len(first) and inv.shape == (len(pts),) and inv.max() == len(cent) - 1
    for v in (0, len(cent) // 2, len(cent) - 1):
        members = np.flatnonzero(inv == v)
        assert first[v] == members.min()
        np.testing.assert_allclose(cent[v], pts[members].mean(0), rtol=0, atol=1e-12 * spread)
    # every member lies in one cell of edge `voxel`
    cell = np.floor(pts / voxel)
    assert all(len(np.unique(cell[inv == v], axis=0)) == 1 for v in range(0, len(cent), 7))


def test_voxel_grid_sparse_and_dense_paths_agree_on_the_partition():
    pts = _cloud(2000)
    far = np.vstack([pts, [[50.0, 50.0, 50.0]]])  # one far point makes the box sparse
    _, _, inv_dense = P.voxel_grid(pts, 0.01)
    _, _, inv_sparse = P.voxel_grid(far, 0.01)
    assert np.array_equal(inv_dense, inv_sparse[:-1])


def test_voxel_centroids_is_the_same_grid_on_a_camera_cloud():
    pts = _cloud()
    a = P.voxel_centroids(pts, 0.01)
    b, _, _ = P.voxel_grid(pts, 0.01)
    assert a.shape == b.shape
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)
    assert P.voxel_centroids(np.zeros((0, 3)), 0.01).shape == (0, 3)
    assert [len(x) for x in P.voxel_grid(np.zeros((0, 3)), 0.01)] == [0, 0, 0]


def test_the_two_cell_rules_differ_exactly_on_cell_boundaries():
    # Why both grids exist: floor(x / v) and floor(x * (1 / v)) disagree for some x on a boundary.
    v = 0.005
    xs = np.arange(-300, 300) * v
    x = float(xs[np.floor(xs / v) != np.floor(xs * (1 / v))][0])
    pts = np.array([[0.0, 0, 0], [x, 0, 0], [x + 0.4 * v, 0, 0]])
    assert len(P.voxel_centroids(pts, v)) != len(P.voxel_grid(pts, v)[0])


def test_the_open3d_grid_starts_half_a_voxel_below_the_minimum():
    # open3d's grid (the GraspNet tools' models): cells from min - v/2, so 0.0 and 0.04 share a cell
    # at v = 0.1 while 0.0 and 0.06 do not; the labeller's models use it at GN_VOXEL
    from grare_sim.labels.graspnet_model import GN_VOXEL, voxel_down_sample

    pts = np.array([[0.0, 0, 0], [0.04, 0, 0], [0.06, 0, 0]])
    out = P.voxel_down_sample_open3d(pts, 0.1)
    assert np.allclose(out, [[0.02, 0, 0], [0.06, 0, 0]])
    cloud = _cloud(5000, seed=4)
    assert np.array_equal(voxel_down_sample(cloud), P.voxel_down_sample_open3d(cloud, GN_VOXEL))
    assert P.voxel_down_sample_open3d(np.zeros((0, 3)), 0.008).shape == (0, 3)


def test_fps_starts_at_row_0_takes_the_farthest_and_ignores_padding():
    pts = np.zeros((2, 6, 3), np.float32)
    pts[0, :4] = [[0, 0, 0], [1, 0, 0], [3, 0, 0], [2, 0, 0]]
    pts[0, 4:] = 100.0  # padding rows (n_valid = 4) are never picked
    pts[1, :6] = np.arange(6)[:, None] * [0, 1, 0]
    idx = P.fps_batched(pts, np.array([4, 6]), 3)
    assert idx[0].tolist() == [0, 2, 1]
    assert idx[1].tolist() == [0, 5, 2]  # 2 and 3 tie: the first row wins
    assert P.fps_batched(pts[:0], np.zeros(0, int), 3).shape == (0, 3)


def test_project_and_back_project_round_trip():
    K = np.array([[400.0, 0, 160], [0, 400.0, 120], [0, 0, 1]])
    depth = np.full((240, 320), 0.5)
    p = np.array([[0.05, -0.02, 0.5], [0.0, 0.0, -0.1], [2.0, 0.0, 0.5]])
    uv, ok = P.project_points(p, K, depth.shape)
    assert ok.tolist() == [True, False, False]
    q = P.back_project_pixel(depth, K, uv[0])
    np.testing.assert_allclose(q, p[0], atol=0.5 * 0.5 / 400)  # within half a pixel
    assert P.back_project_pixel(depth, K, (-3, 10)) is None
    depth[120, 160] = 0.0
    assert P.back_project_pixel(depth, K, (160.2, 119.8)) is None  # no depth at the nearest pixel


def test_normals_face_the_camera_and_the_plane_fit_finds_a_tilted_floor():
    rng = np.random.default_rng(3)
    xy = rng.uniform(-0.1, 0.1, size=(2000, 2))
    n_true = np.array([0.1, -0.2, -1.0])
    n_true /= np.linalg.norm(n_true)
    z = 0.5 + (n_true[0] * xy[:, 0] + n_true[1] * xy[:, 1]) / -n_true[2]
    pts = np.column_stack([xy, z + rng.normal(0, 0.0005, len(z))])
    normals, dist = P.pca_normals(pts, cKDTree(pts), 10)
    assert normals.shape == pts.shape and dist.shape == (len(pts), 10)
    assert np.all((normals * pts).sum(1) <= 0)  # towards the origin
    assert np.median(np.abs(normals @ n_true)) > 0.99
    normal, offset, inliers, noise = P.ransac_plane(pts, np.random.default_rng(0), 64, 0.004)
    assert abs(normal @ n_true) > 0.999 and offset >= 0 and inliers.mean() > 0.99
    assert 0.0002 < noise < 0.001
    assert P.ransac_plane(pts[:2], np.random.default_rng(0), 8, 0.004) is None


def test_workspace_mask_box_and_half_spaces():
    T = np.eye(4)
    T[:3, 3] = [0, 0, 1]  # camera 1 m above the world origin, looking along world +z
    frame = SimpleNamespace(meta={"workspace": ([-1, -1, 1.2], [1, 1, 2.0])}, T_world_cam=T)
    pts = np.array([[0, 0, 0.5], [0, 0, 0.1], [0.5, 0, 0.5]])
    assert P.workspace_mask(frame, pts).tolist() == [True, False, True]
    frame.meta["workspace"] = ([-1, -1, 1.2], [1, 1, 2.0], [[-1.0, 0, 0, 0.2]])  # x <= 0.2
    assert P.workspace_mask(frame, pts).tolist() == [True, False, False]
    assert P.workspace_mask(SimpleNamespace(meta={}, T_world_cam=T), pts).all()


def test_vote_object_ids_majority_ties_and_none():
    pts = np.array([[0, 0, 0], [0.001, 0, 0], [0.002, 0, 0], [1, 1, 1], [1.001, 1, 1]], float)
    ids = np.array([4, 4, 2, 7, 3])
    centers = np.array([[0, 0, 0], [1, 1, 1], [5, 5, 5]], float)
    assert P.vote_object_ids(pts, ids, centers, 0.01).tolist() == [4, 3, -1]  # tie 7 / 3 -> smaller id
    assert P.vote_object_ids(pts, -np.ones(5, int), centers, 0.01).tolist() == [-1, -1, -1]


def test_split_support_finds_the_floor_objects_and_walls():
    from grare_sim.geometry.support import split_support

    g = np.arange(-0.2, 0.2, 0.004)
    fx, fy = np.meshgrid(g, g)
    floor = np.column_stack([fx.ravel(), fy.ravel(), np.full(fx.size, 0.5)])
    b = np.arange(-0.03, 0.03, 0.004)
    bx, by = np.meshgrid(b, b)
    box = np.column_stack([bx.ravel(), by.ravel(), np.full(bx.size, 0.45)])  # a 5 cm high top
    wy, wz = np.meshgrid(g, np.arange(0.35, 0.496, 0.004))
    wall = np.column_stack([np.full(wy.size, 0.2), wy.ravel(), wz.ravel()])
    cloud = np.vstack([floor, box, wall])
    s = split_support(cloud, np.random.default_rng(0), 0.003, 10)
    assert s["offset"] is not None and s["up"] @ [0, 0, -1] > 0.999  # towards the camera
    nf, nb = len(floor), len(box)
    assert not s["object"][:nf].any() and s["object"][nf:nf + nb].all()
    inner = np.abs(wall[:, 1]) < 0.17  # the wall's ends lie outside its 5-95 % extent
    assert s["object"][nf + nb:].all() and s["seedable"][nf:nf + nb].all() and not s["seedable"][nf + nb:][inner].any()
    np.testing.assert_allclose(s["height"][nf:nf + nb], 0.05, atol=1e-6)


def test_split_support_returns_flared_walls_and_not_a_plane_across_the_pile():
    from grare_sim.geometry.support import split_support

    g = np.arange(-0.2, 0.2, 0.004)
    fx, fy = np.meshgrid(g, g)
    floor = np.column_stack([fx.ravel(), fy.ravel(), np.full(fx.size, 0.5)])  # camera frame: up is -z
    # a 45-degree wall rising from the floor at x = 0.2 to 4 cm above it, over 30 cm
    s, wy = np.meshgrid(np.arange(0.0, 0.04, 0.003), np.arange(-0.15, 0.15, 0.004))
    wall = np.column_stack([0.2 + s.ravel(), wy.ravel(), 0.5 - s.ravel()])
    # a 30-degree slab of pile tops 25 cm long with as many pile points behind it (below it)
    r, ry = np.meshgrid(np.arange(0.0, 0.12, 0.004), np.arange(-0.12, 0.13, 0.004))
    slab = np.column_stack([-0.15 + r.ravel(), ry.ravel(), 0.44 - 0.577 * r.ravel()])
    below = slab + [0.0, 0.0, 0.02]
    cloud = np.vstack([floor, wall, slab, below])
    out = split_support(cloud, np.random.default_rng(0), 0.003, 10)
    nf, nw = len(floor), len(wall)
    assert len(out["walls"]) == 1
    normal, offset, top = out["walls"][0]
    np.testing.assert_allclose(np.abs(normal), [np.sqrt(0.5), 0.0, np.sqrt(0.5)], atol=0.02)
    assert offset > 0 and 0.04 <= top <= 0.05  # the camera on its positive side; 4 cm high + 5 mm
    mid = np.abs(wall[:, 1]) < 0.13
    assert not out["seedable"][nf:nf + nw][mid].any()
    assert out["seedable"][nf + nw:].mean() > 0.9  # the pile stays seedable
