"""6-DoF candidates of the built-in antipodal detector (issue #16).

Frames are ray-cast from the cell's real wrist camera at the observation pose
(its intrinsics and pose, D435 noise), so the candidates can be checked with
the loop's own observed-cloud filter and with mink IK on the UR3 cell.
"""

import math

import numpy as np
import pytest

from grare_sim.detectors import make_detector
from grare_sim.planning.cloud_filter import gripper_collides
from grare_sim.types import RGBDFrame

FLOOR_Z = 0.010  # the grasping tray's floor (sim/cell.py GRASP_BIN)


def _rot_x(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


@pytest.fixture(scope="module")
def loop():
    from grare_sim.loop.pick_loop import PickLoop
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import recipe

    lp = PickLoop(build_scene(recipe("smoke", 1, 0)), make_detector("antipodal"), seed=0, label=False)
    yield lp
    lp.close()


def _frame(loop, boxes) -> RGBDFrame:
    """The observation camera's view of the tray floor plane and oriented boxes
    ``(centre (3,), R (3, 3) box axes as columns, size (3,))`` in the world, with depth noise."""
    from grare_sim.sim.camera import DepthNoise

    ref = loop.camera.render(loop.data, rng=np.random.default_rng(0))
    K, T = ref.intrinsics, ref.T_world_cam
    h, w = ref.depth.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1).reshape(-1, 3)
    d = rays @ T[:3, :3].T
    o = T[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (FLOOR_Z - o[2]) / d[:, 2]
        t = np.where(t > 0, t, np.inf)
        for c, R, size in boxes:
            half = np.asarray(size) / 2
            ob, db = R.T @ (o - np.asarray(c)), d @ R
            t1, t2 = (-half - ob) / db, (half - ob) / db
            near, far = np.nanmax(np.minimum(t1, t2), 1), np.nanmin(np.maximum(t1, t2), 1)
            hit = (near <= far) & (near > 0) & (near < t)
            t = np.where(hit, near, t)
    depth = np.where(np.isfinite(t), t, 0.0).reshape(h, w).astype(np.float32)  # rays have z = 1
    depth = DepthNoise().apply(depth, np.random.default_rng(1))
    return RGBDFrame(rgb=ref.rgb, depth=depth, intrinsics=K, T_world_cam=T, meta=dict(ref.meta))


def _world(frame, cands):
    T = frame.T_world_cam
    return T[:3, :3] @ cands.rotations, cands.tcp_positions() @ T[:3, :3].T + T[:3, 3]


def _tilt_deg(R_world) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(-R_world[:, 2, 0], -1.0, 1.0)))


def _on_box(tcp, c, R, size, margin=0.01) -> np.ndarray:
    local = (tcp - np.asarray(c)) @ R
    return np.all(np.abs(local) <= np.asarray(size) / 2 + margin, axis=1)


# A 120 x 30 x 30 mm bar along x, rolled 40 degrees, resting on a block: closing along x cannot
# fit the 85 mm stroke, and any horizontal closing axis is 40-50 degrees off the bar's face
# normals (it needs mu >= tan 40 = 0.84), so a good grasp must tilt the approach.
BAR = ((0.27, 0.0, 0.061), _rot_x(40.0), (0.12, 0.03, 0.03))
BLOCK = ((0.27, 0.0, FLOOR_Z + 0.015), np.eye(3), (0.03, 0.06, 0.03))


def test_tilted_candidates_where_no_top_down_grasp_exists_are_collision_free_and_reachable(loop):
    frame = _frame(loop, [BAR, BLOCK])
    cands = make_detector("antipodal").detect(frame)
    R, tcp = _world(frame, cands)
    on_bar = _on_box(tcp, *BAR)
    # closing axis against the bar's face normals (its local y and z axes)
    normals = BAR[1][:, 1:]
    off = np.degrees(np.arccos(np.clip(np.abs(R[:, :, 1] @ normals).max(axis=1), 0.0, 1.0)))
    good = on_bar & (off <= 10.0)  # antipodal within mu = tan 10 deg = 0.18
    assert good.sum() >= 3, f"{good.sum()} antipodal candidates on the rolled bar"
    assert np.all(_tilt_deg(R[good]) >= 25.0)  # none of them is a top-down grasp
    assert np.all(_tilt_deg(R) <= 55.0 + 1e-6)  # the detector's cone
    # the loop's filter against the observed cloud keeps them, and the UR3 reaches them
    points, _ = frame.point_cloud(stride=4)
    free = good & ~gripper_collides(points, cands)
    assert free.sum() >= 2
    reached = [loop._grasp_poses(R[i], tcp[i]) is not None for i in np.flatnonzero(free)[:6]]
    assert any(reached), "no collision-free tilted candidate on the bar is reachable by IK"


def test_thin_plate_on_the_floor_gets_candidates(loop):
    """An 8 mm plate got no candidate: the support clearance (max(6 mm, 3 x noise), with the noise of
    a plane tilted between the tray floor and the table) hid most of it, and the fingertips reached
    the floor before the 10 mm minimum depth."""
    plate = ((0.27, 0.02, FLOOR_Z + 0.004), np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]]),
             (0.08, 0.03, 0.008))
    frame = _frame(loop, [plate])
    cands = make_detector("antipodal").detect(frame)
    assert len(cands) >= 5
    R, tcp = _world(frame, cands)
    assert np.all(_on_box(tcp, *plate, margin=0.015))
    # fingertips close down at the floor, not through it (1 mm above it, the approach is guarded)
    assert tcp[:, 2].min() >= FLOOR_Z - 0.002
    assert cands.widths.max() <= 0.085
    i = int(np.argmax(cands.scores))
    assert loop._grasp_poses(R[i], tcp[i]) is not None


def test_tilted_candidates_are_seeded(loop):
    frame = _frame(loop, [BAR, BLOCK])
    a = make_detector("antipodal", seed=3).detect(frame)
    b = make_detector("antipodal", seed=3).detect(frame)
    for f in ("rotations", "translations", "widths", "depths", "scores"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    c = make_detector("antipodal", seed=4).detect(frame)
    assert len(c) != len(a) or not np.array_equal(c.translations, a.translations)


def _rot_y(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _finger_corners_world(frame, cands) -> np.ndarray:
    from grare_sim.detectors.antipodal_walls import hand_corners

    R, t = frame.T_world_cam[:3, :3], frame.T_world_cam[:3, 3]
    k = len(cands)
    c = hand_corners(cands.tcp_positions(), cands.rotations[:, :, 0], cands.rotations[:, :, 1],
                      cands.rotations[:, :, 2], np.zeros(k), np.zeros(k), cands.widths)
    return c[:, :16] @ R.T + t  # the fingers' 16 corners


def test_no_finger_behind_a_flared_wall_where_an_object_hides_it(loop, monkeypatch):
    """A plate leaning on the tray's -x flared wall hides the wall under it: a grasp across the
    plate's thickness puts one finger in the wall, though no observed point lies there. The
    detector extends the observed wall planes behind what occludes them."""
    from grare_sim.geometry import support

    walls = [(T[:3, 3], T[:3, :3], 2 * np.asarray(h)) for T, h in loop.scene.geometry(loop.data).boxes
             if abs(T[2, 2]) < 0.9 and 0.1 < T[0, 3] < 0.45]
    assert len(walls) == 4  # the grasping tray's flared walls
    s = math.sqrt(0.5)
    n = np.array([s, 0.0, s])  # the -x wall's inner normal; its inner face: x + z = x0 + FLOOR_Z
    x0 = 0.27 - 0.108  # the tray floor's -x edge (sim/cell.py GRASP_BIN)
    face = np.array([x0 + FLOOR_Z - 0.032, 0.0, 0.032])
    plate = (face + 0.0101 * n, _rot_y(-45.0), (0.05, 0.08, 0.02))  # 20 mm thick, flat on the wall
    frame = _frame(loop, walls + [plate])

    def behind(cands):
        p = _finger_corners_world(frame, cands)
        below_rim = p[..., 2] < 0.050
        return ((p @ n - (x0 + FLOOR_Z) * s < -0.002) & below_rim).any(axis=1)

    cands = make_detector("antipodal").detect(frame)
    assert len(cands) >= 5
    assert not behind(cands).any()
    # without the wall planes the same detector puts fingers into the hidden wall
    split = support.split_support
    monkeypatch.setattr("grare_sim.detectors.antipodal.split_support",
                        lambda *a, **k: {**split(*a, **k), "walls": []})
    assert behind(make_detector("antipodal").detect(frame)).any()
