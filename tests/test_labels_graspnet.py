"""The ``graspnet`` label mode: where it must part from the ``pad`` mode, and agreement with the
official evaluator on figures recorded from graspnetAPI 1.2.11 by ``benchmarks/graspnet_crosscheck.py``
(``tests/fixtures/graspnet_official.json``; no graspnetAPI needed here)."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from grare_sim.errors import ConfigError
from grare_sim.grasps import grasp_nms
from grare_sim.labels import check_label_mode
from grare_sim.labels import graspnet as G
from grare_sim.labels import graspnet_contacts as C
from grare_sim.labels import graspnet_model as GM
from grare_sim.metrics import offline as M
from grare_sim.labels.labeler import label_grasps
from grare_sim.types import GraspCandidates, SceneGeometry

FIXTURE = Path(__file__).parent / "fixtures" / "graspnet_official.json"


def top_down(t, depth, width, yaw=0.0):
    """One grasp approaching along -z, closing along (cos yaw, sin yaw, 0)."""
    a = np.array([0.0, 0.0, -1.0])
    y = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    R = np.stack([a, y, np.cross(a, y)], axis=1)
    return GraspCandidates(R[None], np.array([t], float), [width], [0.02], [depth], [1.0])


def both_modes(mesh, cands):
    """(graspnet labels, pad labels) of grasps on one object at the origin, camera = world."""
    gs = G.GraspnetScene(np.array([0]), [GM.graspnet_model(mesh, disk_cache=False)], np.eye(4)[None],
                         np.zeros((0, 3)))
    return G.label_graspnet(cands, gs), label_grasps(cands, np.eye(4), SceneGeometry({0: mesh}, []))


# --------------------------------------------------------------------------- fingertip line vs pads
def test_wing_the_pads_hold_what_the_fingertip_line_passes_under():
    # a 12 mm wing; the fingertips reach 18 mm past it: the evaluator's jaws close on nothing
    wing = trimesh.creation.box(extents=[0.03, 0.04, 0.012])
    gn, pad = both_modes(wing, top_down([0.001, 0.002, 0.006], 0.03, 0.05, 0.05))
    assert not gn.collision[0] and not gn.empty[0] and np.isinf(gn.mu[0])
    assert not pad.collision[0] and pad.mu[0] == pytest.approx(0.2)
    assert gn.graspnet_score()[0] == -1.0 and pad.graspnet_score()[0] == pytest.approx(0.2)


def test_handle_the_body_behind_the_palm_hits_only_the_long_2f85_fingers():
    # a mug-handle bar; the body 34 mm behind the grasp point is past the evaluator's palm
    # (x in -0.03..-0.02) but within the 2F-85's 60 mm fingers
    r = 0.013
    bar = trimesh.creation.cylinder(radius=r, height=0.05, sections=64)
    bar.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    body = trimesh.creation.box(extents=[0.09, 0.04, 0.01])
    body.apply_translation([0, 0, r + 0.0395])
    gn, pad = both_modes(trimesh.util.concatenate([bar, body]), top_down([0.0003, 0.0012, r], r + 0.0003, 0.045, 0.03))
    assert not gn.collision[0] and not gn.empty[0] and gn.mu[0] == pytest.approx(0.2)
    assert pad.collision[0]


def test_rim_the_fingertip_line_meets_the_curve_below_its_widest_point():
    # a 20 mm ball, fingertip line 12 mm below its equator: the line's contact normals lean ~37 deg,
    # the pads (38 mm long) touch the equator
    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.02)
    gn, pad = both_modes(ball, top_down([0.0004, 0.0011, 0.02], 0.032, 0.05, 0.04))
    assert gn.mu[0] == pytest.approx(0.8)  # arctan(0.6) = 31 deg < 37 deg <= arctan(0.8) = 38.7 deg
    assert pad.mu[0] == pytest.approx(0.2)


# --------------------------------------------------------------------------- NMS and grouping
def _rot(axis, angle):
    return trimesh.transformations.rotation_matrix(angle, axis)[:3, :3]


def nms_pairs():
    """Pairs (R1, R2 = R1 Rz(30 deg)) from seeded rotations, same translation: exactly 30 deg apart."""
    rng = np.random.default_rng(5)
    out = []
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R1 = trimesh.transformations.quaternion_matrix(q)[:3, :3]
        out.append((R1, R1 @ _rot(rng.normal(size=3), np.deg2rad(30.0))))
    return out


def test_nms_at_exactly_30_degrees_is_one_rule_on_every_cpu():
    """Pairs exactly 30 deg apart keep both grasps (the tie band), whatever the last bit of acos says;
    the official C++ decides them by that bit (its recorded outputs on one CPU are a mix of 1 and 2)."""
    fx = json.loads(FIXTURE.read_text())["nms_30deg_kept"]  # graspnms.nms_grasp on the CPU that recorded it
    kept = []
    for R1, R2 in nms_pairs():
        c = GraspCandidates(np.stack([R1, R2]), np.zeros((2, 3)), [0.05] * 2, [0.02] * 2, [0.02] * 2, [1.0, 0.5])
        kept.append(len(grasp_nms(c, c.scores)))
    assert kept == [2] * len(kept)
    assert 1 in fx and 2 in fx  # the C++ at the threshold: decided by rounding


@pytest.mark.parametrize("off,kept", [(-1e-7, 1), (-2e-9, 1), (-1e-12, 2), (0.0, 2), (1e-12, 2), (1e-7, 2)])
def test_nms_tie_band_around_30_degrees(off, kept):
    """Off the band the C++'s strict rule holds: a pair a hair inside 30 deg is suppressed, outside kept."""
    R1 = _rot([0.3, -0.5, 0.8], 0.7)
    R2 = R1 @ _rot([0.0, 0.0, 1.0], np.deg2rad(30.0) + off)
    c = GraspCandidates(np.stack([R1, R2]), np.zeros((2, 3)), [0.05] * 2, [0.02] * 2, [0.02] * 2, [1.0, 0.5])
    assert len(grasp_nms(c, c.scores)) == kept
    t = np.array([[0.0, 0.0, 0.0], [0.03 + off, 0.0, 0.0]])  # the same for the 3 cm translation threshold
    c = GraspCandidates(np.stack([R1, R1]), t, [0.05] * 2, [0.02] * 2, [0.02] * 2, [1.0, 0.5])
    assert len(grasp_nms(c, c.scores)) == (1 if off < -1e-11 else 2)


def test_grasps_grouped_by_the_nearest_model_point():
    # two balls 60 mm apart; every grasp closes on ball A but sits nearer ball B's model points
    a = trimesh.creation.icosphere(subdivisions=3, radius=0.02)
    models = [GM.graspnet_model(a, disk_cache=False)] * 2
    poses = np.stack([np.eye(4), np.eye(4)])
    poses[1, :3, 3] = [0.06, 0, 0]
    gs = G.GraspnetScene(np.array([3, 7]), models, poses, np.zeros((0, 3)))
    k = 12  # two rows 42 mm apart, six yaws 60 deg apart each: NMS keeps all
    rot = np.concatenate([top_down([0, 0, 0], 0.02, 0.05, yaw).rotations for yaw in np.deg2rad(np.arange(0, 360, 60))] * 2)
    trans = np.stack([np.full(k, 0.045), np.repeat([-0.021, 0.021], 6), np.full(k, 0.0)], axis=1)
    c = GraspCandidates(rot, trans, np.full(k, 0.05), np.full(k, 0.02), np.full(k, 0.02), np.linspace(1, 0.5, k))
    lab = G.label_graspnet(c, gs)
    near = np.argmin(np.linalg.norm(trans[:, None] - np.concatenate(gs.model_points())[None], axis=2), axis=1)
    owner = np.repeat([3, 7], [len(m.points) for m in models])[near]
    assert (lab.object_id == owner).all() and (owner == 7).all()
    # one group: the evaluator keeps its 10 best
    assert len(M.graspnet_ap_frame(c, c.scores, lab)["ranked"]) == 10


def test_label_mode_checked():
    assert check_label_mode("pad") == "pad"
    with pytest.raises(ConfigError, match="valid choices: graspnet, pad"):
        check_label_mode("pads")


# --------------------------------------------------------------------------- against the official code
_CAM = trimesh.transformations.rotation_matrix(2.6, [1, 0.2, 0])
_CAM[:3, 3] = [0.02, -0.05, 0.45]
#: (mesh, position of its centre on the table, half height) of the synthetic objects
_OBJECTS = ((lambda: trimesh.creation.cylinder(radius=0.022, height=0.07, sections=40), (0.0, 0.0), 0.035),
            (lambda: trimesh.creation.icosphere(subdivisions=3, radius=0.025), (0.07, 0.01), 0.025),
            (lambda: trimesh.creation.box(extents=[0.05, 0.035, 0.03]), (-0.03, 0.07), 0.015))


def synthetic_scene():
    """A cylinder, a ball and a box on a table, posed, seen from a tilted camera."""
    rng = np.random.default_rng(11)
    T_cw = np.linalg.inv(_CAM)
    poses, models = [], []
    for make, (x, y), h in _OBJECTS:
        T = trimesh.transformations.rotation_matrix(rng.uniform(0, 2 * np.pi), [0, 0, 1])
        T[:3, 3] = [x, y, h]
        poses.append(T_cw @ T)
        models.append(GM.graspnet_model(make(), disk_cache=False))
    table_pose = np.eye(4)
    table_pose[2, 3] = -0.01
    table = G.box_points(T_cw @ table_pose, [0.2, 0.2, 0.01])
    return G.GraspnetScene(np.arange(3), models, np.stack(poses), table)


def synthetic_grasps(k=120):
    """Seeded grasps from above (tilted up to ~35 deg) onto the synthetic objects, camera frame."""
    rng = np.random.default_rng(12)
    rot, trans, depth = [], [], []
    for i in range(k):
        _, (x, y), h = _OBJECTS[i % 3]
        a = np.array([0.0, 0.0, -1.0]) + np.r_[rng.normal(0, 0.35, 2), 0.0]
        a /= np.linalg.norm(a)
        yaw = rng.uniform(0, np.pi)
        yv = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        yv -= a * (a @ yv)
        yv /= np.linalg.norm(yv)
        rot.append(_CAM[:3, :3].T @ np.stack([a, yv, np.cross(a, yv)], axis=1))
        t = np.array([x, y, 2 * h]) + rng.normal(0, 0.006, 3)
        trans.append(_CAM[:3, :3].T @ (t - _CAM[:3, 3]))
        depth.append(h * rng.uniform(0.3, 1.4))
    return GraspCandidates(np.stack(rot), np.stack(trans), rng.uniform(0.04, 0.1, k), np.full(k, 0.02),
                           np.array(depth), rng.random(k))


def test_labels_and_ap_match_the_official_evaluator():
    fx = json.loads(FIXTURE.read_text())["synthetic"]
    gs, c = synthetic_scene(), synthetic_grasps()
    lab = G.label_graspnet(c, gs)
    score = lab.graspnet_score()
    rows = {tuple(np.round(r, 12)): i for i, r in enumerate(c.translations.tolist())}
    official = [(rows[tuple(np.round(r[:3], 12))], r[4]) for r in fx["graspnet_score"]]
    assert len(official) >= 25
    assert [score[i] for i, _ in official] == pytest.approx([s for _, s in official], abs=1e-12)
    assert len({s for _, s in official}) >= 3  # the figures are not all -1
    assert M.graspnet_ap_frame(c, c.scores, lab)["AP"] == pytest.approx(fx["AP"], abs=1e-9)


def test_force_closure_matches_dexnet_on_a_cylinder():
    fx = json.loads(FIXTURE.read_text())["cylinder"]
    model = GM.graspnet_model(trimesh.creation.cylinder(radius=0.025, height=0.08, sections=48), disk_cache=False)
    mu = C.force_closure_mu(model, np.array(fx["centres"]), np.array(fx["axes"]), np.array(fx["widths"]))
    assert np.where(np.isfinite(mu), mu, -1).tolist() == pytest.approx(fx["official"], abs=1e-12)
    assert 0 < np.isfinite(mu).mean() < 1


def test_voxel_down_sample_is_open3ds():
    fx = json.loads(FIXTURE.read_text())["voxel"]
    pts = np.random.default_rng(fx["seed"]).uniform(-0.05, 0.05, (fx["n"], 3))
    ours = GM.voxel_down_sample(pts, 0.008)
    theirs = np.array(fx["open3d"])
    assert ours.shape == theirs.shape
    key = lambda a: a[np.lexsort(a.T[::-1])]  # noqa: E731
    assert np.array_equal(key(ours), key(theirs))


def test_nms_angle_is_libm_acos():
    # acos(0.5 (trace - 1)) compared with 30 / 180 * pi, as graspnms.cpp
    R1, R2 = nms_pairs()[0]
    tr = np.clip(np.sum(R1 * R2), -1, 3)
    assert abs(math.acos(0.5 * (tr - 1.0)) - np.deg2rad(30.0)) < 1e-12
