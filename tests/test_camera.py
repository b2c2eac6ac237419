"""The D435-like wrist camera: image types, segmentation, metric point cloud, seeded noise."""

import numpy as np

from conftest import primitive_cell
from grare_sim.sim import robot
from grare_sim.sim.camera import DepthNoise, WristCamera


def _box_frame(noise=None, rng=None):
    model, data, body, geoms = primitive_cell("box", (0.03, 0.02, 0.025), pos=[0.28, 0.02, 0.0355])
    cam = WristCamera(model, robot.CAMERA, geoms, noise=noise)
    frame = cam.render(data, rng=rng)
    cam.close()
    return model, data, body, frame


def test_frame_types_and_shapes():
    _, _, _, f = _box_frame()
    assert f.rgb.shape == (480, 640, 3) and f.rgb.dtype == np.uint8
    assert f.depth.shape == (480, 640) and f.depth.dtype == np.float32
    assert f.segmentation.shape == (480, 640)
    assert set(np.unique(f.segmentation)) == {-1, 0}
    # D435 colour stream at 640x480: fx = fy ~ 615 px
    assert abs(f.intrinsics[0, 0] - 615) < 2 and abs(f.intrinsics[1, 1] - 615) < 2
    # bin floor is ~0.40 m below the camera
    assert 0.38 < np.median(f.depth) < 0.42


def test_point_cloud_lands_on_the_true_surface_within_2mm():
    model, data, body, f = _box_frame()
    pts, rc = f.point_cloud()
    on_box = f.segmentation[rc[:, 0], rc[:, 1]] == 0
    assert on_box.sum() > 500
    p_world = pts[on_box] @ f.T_world_cam[:3, :3].T + f.T_world_cam[:3, 3]
    R = data.xmat[body].reshape(3, 3)
    local = (p_world - data.xpos[body]) @ R
    half = np.array([0.03, 0.02, 0.025])
    # distance to the box surface: the points are outside or on it, so use the box SDF
    q = np.abs(local) - half
    sdf = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    assert np.abs(sdf).max() < 0.002


def test_depth_noise_is_seeded_and_grows_with_distance():
    n = DepthNoise()
    assert n.sigma(np.array(0.8)) > 3.5 * n.sigma(np.array(0.4))
    _, _, _, a = _box_frame(n, np.random.default_rng(3))
    _, _, _, b = _box_frame(n, np.random.default_rng(3))
    _, _, _, c = _box_frame(n, np.random.default_rng(4))
    _, _, _, clean = _box_frame()
    assert np.array_equal(a.depth, b.depth)
    assert not np.array_equal(a.depth, c.depth)
    dropped = (a.depth == 0) & (clean.depth > 0)
    assert dropped.sum() > 0
    both = (a.depth > 0) & (clean.depth > 0)
    assert 0 < np.abs(a.depth[both] - clean.depth[both]).mean() < 0.005
