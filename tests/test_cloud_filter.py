"""The observed-cloud collision filter: its reach test never decides a point, and it answers as the
plain per-candidate box test does."""

import numpy as np
import pytest

from grare_sim.planning.cloud_filter import TOLERANCE, gripper_collides
from grare_sim.robots.gripper_boxes import hand_reach, points_in_hand
from grare_sim.robots.spec import get_gripper
from grare_sim.types import GraspCandidates


def _random_rotations(rng, k):
    q = rng.normal(size=(k, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], 1)


@pytest.mark.parametrize("changes", [{}, {"camera_back": 0.18, "palm_half_y": 0.07, "max_width": 0.14,
                                      "finger_length": 0.08}])
def test_every_point_in_a_box_is_within_the_hands_reach(changes):
    import dataclasses

    g = dataclasses.replace(get_gripper(None), **changes)
    rng = np.random.default_rng(0)
    widths = rng.uniform(0.0, g.max_width, 200)
    depths = rng.uniform(0.0, 0.04, 200)
    local = rng.uniform(-0.2, 0.2, (200, 5000, 3))
    inside = points_in_hand(g, local, depths[:, None], widths[:, None], 0.0)
    back, side = hand_reach(g, widths)
    x, y = local[..., 0], np.abs(local[..., 1])
    assert inside.any()  # not vacuous
    assert np.all(~inside | ((x <= depths[:, None]) & (x >= depths[:, None] - back) & (y <= side[:, None])))


def test_the_filter_answers_as_the_plain_box_test():
    rng = np.random.default_rng(1)
    g = get_gripper(None)
    # a cloud of a bin floor with a few boxes on it, seen from 0.5 m
    floor = np.c_[rng.uniform(-0.2, 0.2, (6000, 2)), np.full(6000, 0.5)]
    blocks = np.c_[rng.uniform(-0.1, 0.1, (3000, 2)), rng.uniform(0.42, 0.5, 3000)]
    points = np.vstack([floor, blocks])
    k = 300
    R = _random_rotations(rng, k)
    t = np.c_[rng.uniform(-0.15, 0.15, (k, 2)), rng.uniform(0.40, 0.52, k)]
    cands = GraspCandidates(rotations=R, translations=t, widths=rng.uniform(0.01, 0.085, k),
                            heights=np.full(k, 0.02), depths=rng.uniform(0.0, 0.04, k), scores=rng.uniform(size=k))
    got = gripper_collides(points, cands)
    from grare_sim.geometry.pointcloud import voxel_grid

    _, first, _ = voxel_grid(points, 0.004)
    pts = points[np.sort(first)]
    local = np.matmul(pts[None] - t[:, None], R)
    want = points_in_hand(g, local, cands.depths[:, None], cands.widths[:, None], TOLERANCE).any(axis=1)
    assert 0 < want.sum() < k  # both answers occur
    assert np.array_equal(got, want)
