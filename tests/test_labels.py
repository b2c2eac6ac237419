"""Hand-checkable geometry for grare_sim.labels.labeler.

World: table top at z = 0. Grasps are written in the world and handed to the
labeler in a tilted camera frame, so every test also checks the frame change.
Top-down grasp: approach x = -z_world; t on the object's top face; the TCP is
at t + depth * x; fingers span x in (depth - 0.06, depth), i.e. world z from
top - depth up to top - depth + 0.06.
"""

import numpy as np
import pytest
import trimesh

from grare_sim.errors import ConfigError
from grare_sim.labels import surface
from grare_sim.labels.labeler import label_grasps
from grare_sim.labels.pad_geometry import obb_overlap
from grare_sim.types import GraspCandidates, SceneGeometry


def _table():
    T = np.eye(4)
    T[2, 3] = -0.01
    return (T, np.array([0.5, 0.5, 0.01]))  # top face at z = 0


def _box(extents, centre_xy=(0.0, 0.0)):
    m = trimesh.creation.box(extents)
    m.apply_translation([centre_xy[0], centre_xy[1], extents[2] / 2])  # resting on the table
    return m


def _camera():
    """A camera 0.6 m up, looking down, turned 30 deg about the vertical."""
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.2, -0.1, 0.6]
    return T


def _top_down(t, closing=(0, 1, 0), width=0.06, depth=0.02, spin_deg=0.0):
    """(R_world, t, width, depth); spin turns the closing axis about the approach."""
    x = np.array([0.0, 0.0, -1.0])
    y = np.asarray(closing, dtype=float)
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    a = np.deg2rad(spin_deg)
    y, z = np.cos(a) * y + np.sin(a) * z, -np.sin(a) * y + np.cos(a) * z
    return np.stack([x, y, z], axis=1), np.asarray(t, dtype=float), width, depth


def _label(scene, grasps, T_world_cam=None):
    T = _camera() if T_world_cam is None else T_world_cam
    R_w = np.stack([g[0] for g in grasps])
    t_w = np.stack([g[1] for g in grasps])
    cands = GraspCandidates(
        rotations=np.einsum("ji,kjl->kil", T[:3, :3], R_w),
        translations=(t_w - T[:3, 3]) @ T[:3, :3],
        widths=[g[2] for g in grasps],
        heights=np.full(len(grasps), 0.02),
        depths=[g[3] for g in grasps],
        scores=np.zeros(len(grasps)),
    )
    return label_grasps(cands, T, scene)


BOX = (0.05, 0.03, 0.08)  # x, y, height [m]; top face at z = 0.08


def test_centre_grasp_across_thin_axis_is_antipodal():
    # Jaws at y = +-0.03, box sides at y = +-0.015: the fingers (|y| in 0.03..0.04)
    # clear the box; the TCP is at z = 0.06 > 0 (table), the palm face at
    # z = 0.12 > 0.08 (box top). Both contact normals are +-y, parallel to the
    # closing line: angle 0 <= arctan(0.2), so mu = 0.2.
    scene = SceneGeometry({7: _box(BOX)}, [_table()])
    lab = _label(scene, [_top_down([0, 0, 0.08], width=0.06)])
    assert lab.mu[0] == pytest.approx(0.2)
    assert not lab.collision[0] and not lab.empty[0]
    assert lab.object_id[0] == 7
    assert lab.success()[0]


def test_too_wide_axis_is_not_a_success():
    # Box 0.10 along x; jaws along x open at most 0.085 (clipped): the inner
    # finger faces at |x| = 0.0425 lie inside the box (half width 0.05).
    scene = SceneGeometry({1: _box((0.10, 0.03, 0.08))}, [_table()])
    lab = _label(scene, [_top_down([0, 0, 0.08], closing=(1, 0, 0), width=w) for w in (0.085, 0.12)])
    assert lab.collision.all()
    assert np.isinf(lab.mu).all()
    assert not lab.success().any()


def test_grasp_beside_the_object_is_empty():
    # Grasp point 5 cm beyond the +y face (y = 0.015 + 0.05), closing along x.
    # The grasp's z axis is world -y, so pads, fingers (|z| < 0.011) and palm
    # (|z| < 0.035) cover y in (0.03, 0.10): nothing of the box (y <= 0.015).
    scene = SceneGeometry({1: _box(BOX)}, [_table()])
    lab = _label(scene, [_top_down([0, 0.065, 0.08], closing=(1, 0, 0))])
    assert lab.empty[0] and not lab.collision[0]
    assert lab.object_id[0] == -1
    assert np.isinf(lab.mu[0])


def test_finger_through_table_collides_and_touching_does_not():
    # A 5 cm tall box, t on its top (z = 0.05). depth 0.07 puts the fingertips
    # at z = -0.02, 2 cm into the table: deeper than GUARD_SLACK (15 mm), so the
    # guarded approach halts too early, a collision. depth 0.0495 leaves them
    # 0.5 mm above it (within tolerance) with the palm face at
    # 0.05 - 0.0495 + 0.06 = 0.0605, above the box. width 0.03 = the box
    # thickness: the finger faces touch the box sides, no collision. depth
    # 0.0795 on the 8 cm box: the palm face at 0.08 - 0.0795 + 0.06 = 0.0605 is
    # inside that box.
    low = SceneGeometry({1: _box((0.05, 0.03, 0.05))}, [_table()])
    lab = _label(
        low,
        [
            _top_down([0, 0, 0.05], depth=0.07),
            _top_down([0, 0, 0.05], depth=0.0495),
            _top_down([0, 0, 0.05], width=0.03),
        ],
    )
    assert lab.collision.tolist() == [True, False, False]
    assert lab.mu[1] == pytest.approx(0.2) and lab.mu[2] == pytest.approx(0.2)
    tall = SceneGeometry({1: _box(BOX)}, [_table()])
    assert _label(tall, [_top_down([0, 0, 0.08], depth=0.0795)]).collision[0]


def test_fingertips_a_few_mm_into_the_floor_halt_the_guarded_approach_and_close_there():
    # depth 0.055 on the 5 cm box: the fingertips would sink 5 mm into the table.
    # The guarded approach halts on the table 5 mm short (< GUARD_SLACK) and closes
    # there (t moved up 5 mm, still on the box sides): not a collision, mu 0.2.
    # With no slack (floor_slack=0) any overlap with the table is a collision.
    from grare_sim.robots.robotiq_2f85 import GUARD_SLACK

    assert GUARD_SLACK > 0.005
    low = SceneGeometry({1: _box((0.05, 0.03, 0.05))}, [_table()])
    grasp = [_top_down([0, 0, 0.05], depth=0.055)]
    lab = _label(low, grasp)
    assert not lab.collision[0] and not lab.empty[0]
    assert lab.mu[0] == pytest.approx(0.2)
    T = _camera()
    R_w, t_w, w, d = grasp[0]
    cands = GraspCandidates(rotations=(T[:3, :3].T @ R_w)[None], translations=((t_w - T[:3, 3]) @ T[:3, :3])[None],
                            widths=[w], heights=[0.02], depths=[d], scores=[0.0])
    assert label_grasps(cands, T, low, floor_slack=0.0).collision[0]
    # the halt is found to GUARD_TOL: a grasp just past the slack collides
    deep = _label(low, [_top_down([0, 0, 0.05], depth=0.05 + GUARD_SLACK + 0.001)])
    assert deep.collision[0]


def test_preshaped_fingers_hit_a_neighbour_the_closing_fingers_clear():
    # Target 3 cm thick along y, grasp width 0.04: the closing fingers span
    # |y| in (0.020, 0.030); pre-shaped to 0.04 + PRESHAPE_MARGIN (10 mm) they
    # span (0.025, 0.035) on the approach. A neighbour (10 cm tall, under the
    # palm face at 0.12) with its -y face at y = 0.032 lies in that pre-shaped
    # sweep only: a collision. At y = 0.037 it clears both.
    from grare_sim.robots.robotiq_2f85 import PRESHAPE_MARGIN

    assert PRESHAPE_MARGIN == pytest.approx(0.01)
    for face, hit in ((0.032, True), (0.037, False)):
        neighbour = _box((0.05, 0.03, 0.10), centre_xy=(0.0, face + 0.015))
        scene = SceneGeometry({1: _box(BOX), 2: neighbour}, [_table()])
        lab = _label(scene, [_top_down([0, 0, 0.08], width=0.04)])
        assert lab.collision[0] == hit, face
        if not hit:
            assert lab.mu[0] == pytest.approx(0.2) and lab.object_id[0] == 1


def test_a_wall_between_the_pads_is_a_collision_though_no_finger_touches_it():
    # Object 2 cm thick along y (y in (-0.02, 0)); a thin wall 8 mm thick stands beside it
    # up to z = 0.10 (under the palm face at 0.12). The jaws (width 0.06, pre-shaped to 0.07)
    # clear both, but the wall lies between the pads: they would close on the wall. The same
    # wall outside the pre-shaped fingers (|y| > 0.045) leaves the grasp antipodal.
    for wall_y, hit in ((0.009, True), (0.054, False)):
        T = np.eye(4)
        T[:3, 3] = [0.0, wall_y, 0.05]
        wall = (T, np.array([0.05, 0.004, 0.05]))
        obj = _box((0.05, 0.02, 0.08), centre_xy=(0.0, -0.01))
        lab = _label(SceneGeometry({3: obj}, [_table(), wall]), [_top_down([0, 0, 0.08], width=0.06)])
        assert lab.collision[0] == hit, wall_y
        assert np.isfinite(lab.mu[0]) != hit


def test_turned_closing_axis_needs_tan_of_the_turn():
    # Closing axis turned 30 deg about the approach: the box faces' normals make
    # 30 deg with it; tan 30 = 0.577 -> smallest level 0.6. 45 deg -> 1.0.
    # Width 0.085 so the fingers clear the turned box (half diagonal 0.029).
    scene = SceneGeometry({1: _box(BOX)}, [_table()])
    lab = _label(scene, [_top_down([0, 0, 0.08], width=0.085, spin_deg=a) for a in (0, 30, 45)])
    assert lab.mu.tolist() == pytest.approx([0.2, 0.6, 1.0])
    assert not lab.collision.any()


def test_off_centre_grasp_on_cylinder_needs_more_friction():
    # Upright cylinder r = 0.03. The grasp's z axis is world x; offset 0.0235
    # along it puts the pad edge (|z| < 0.011) at x = 0.0125 from the axis, where
    # the side normal makes asin(0.0125 / 0.03) = 24.6 deg with y (25.3 deg on
    # the 64-gon's facet): tan in (0.4, 0.6] -> 0.6. Through the axis: 0.2.
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.08, sections=64)
    cyl.apply_translation([0, 0, 0.04])
    scene = SceneGeometry({1: cyl}, [_table()])
    lab = _label(scene, [_top_down([0, 0, 0.08], width=0.07), _top_down([0.0235, 0, 0.08], width=0.07)])
    assert lab.mu[0] == pytest.approx(0.2)
    assert lab.mu[1] == pytest.approx(0.6)
    assert lab.mu[1] > lab.mu[0]
    assert not lab.collision.any() and not lab.empty.any()


def test_palm_sweep_hits_a_tall_neighbour():
    # Target box closed along x (w = 0.07); grasp z = world -y, so the palm
    # covers |y| < 0.035 from z = 0.12 (palm face) upwards. A neighbour whose
    # -y face is at y = 0.03 reaches into it if taller than 0.12; at 0.10 it
    # stays below the palm and beside the fingers (|y| < 0.011).
    for height, hit in ((0.20, True), (0.10, False)):
        tall = _box((0.05, 0.03, height), centre_xy=(0.0, 0.045))
        scene = SceneGeometry({1: _box(BOX), 2: tall}, [_table()])
        lab = _label(scene, [_top_down([0, 0, 0.08], closing=(1, 0, 0), width=0.07)])
        assert lab.collision[0] == hit
        assert lab.object_id[0] == 1


def test_pinching_two_objects_is_not_force_closure():
    # Two 15 mm slabs at y = +-0.0125 (gap 1 cm), jaws open 0.08 along y: the
    # +y jaw meets object 2, the -y jaw object 1.
    a = _box((0.05, 0.015, 0.08), centre_xy=(0, -0.0125))
    b = _box((0.05, 0.015, 0.08), centre_xy=(0, 0.0125))
    scene = SceneGeometry({1: a, 2: b}, [_table()])
    lab = _label(scene, [_top_down([0, 0, 0.08], width=0.08)])
    assert not lab.collision[0] and not lab.empty[0]
    assert np.isinf(lab.mu[0])
    assert lab.object_id[0] in (1, 2)


def test_labels_do_not_depend_on_the_camera_and_are_deterministic():
    scene = SceneGeometry({1: _box(BOX)}, [_table()])
    grasps = [_top_down([0, 0, 0.08], spin_deg=a, width=0.085) for a in (0, 10, 20, 40)]
    lab_a = _label(scene, grasps)
    lab_b = _label(scene, grasps, T_world_cam=np.eye(4))
    surface._SAMPLE_CACHE.clear()
    lab_c = _label(scene, grasps)
    for other in (lab_b, lab_c):
        assert np.array_equal(lab_a.mu, other.mu)
        assert np.array_equal(lab_a.collision, other.collision)
        assert np.array_equal(lab_a.empty, other.empty)
        assert np.array_equal(lab_a.object_id, other.object_id)


def test_labels_are_invariant_to_moving_the_whole_scene():
    # Shift objects, table and grasps by the same offset: same labels (the
    # sample layout is cached per mesh shape, so it follows the mesh).
    shift = np.array([0.3, -0.2, 0.05])
    grasps = [_top_down([0, 0, 0.08], spin_deg=a, width=0.085) for a in (0, 25, 40)]
    grasps += [_top_down([0.0, 0.065, 0.08], closing=(1, 0, 0)), _top_down([0, 0, 0.08], depth=0.09)]
    base = SceneGeometry({1: _box(BOX)}, [_table()])
    moved_box = _box(BOX)
    moved_box.apply_translation(shift)
    T_table = _table()[0].copy()
    T_table[:3, 3] += shift
    moved = SceneGeometry({1: moved_box}, [(T_table, _table()[1])])
    lab_a = _label(base, grasps)
    lab_b = _label(moved, [(r, t + shift, w, d) for r, t, w, d in grasps])
    assert np.array_equal(lab_a.mu, lab_b.mu)
    assert np.array_equal(lab_a.collision, lab_b.collision)
    assert np.array_equal(lab_a.empty, lab_b.empty)


def test_surface_samples_follow_the_area():
    # Box area 2 (0.05*0.03 + 0.05*0.08 + 0.03*0.08) = 0.0158 m^2; at 2.5 mm
    # spacing ceil(0.0158 / 0.0025^2) = 2528 samples, plus its 8 vertices.
    pts, nrm, on_face = surface.sample_mesh_surface(_box(BOX))
    assert len(pts) == 2528 + 8 and on_face.sum() == 2528
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    np.testing.assert_allclose(hi - lo, BOX, atol=1e-9)


def test_no_candidates_and_unknown_gripper():
    scene = SceneGeometry({1: _box(BOX)}, [_table()])
    lab = label_grasps(GraspCandidates.empty(), np.eye(4), scene)
    assert len(lab.mu) == 0
    with pytest.raises(ConfigError, match="2f85"):
        label_grasps(GraspCandidates.empty(), np.eye(4), scene, gripper="panda")


def test_obb_overlap_separating_axis():
    # Unit cubes (half 0.5); B turned 45 deg about z, centred at (d, d, 0). On
    # B's face axis (1, 1)/sqrt2 the centres are d*sqrt2 apart; the radii are
    # 0.5 (B) + 0.5*sqrt2 = 0.707 (A), total 1.207. d = 0.9: 1.273 > 1.207 ->
    # separated although the axis-aligned bounds overlap (B's reach 0.707 on x
    # from 0.9 gets to 0.193 < 0.5); d = 0.8: 1.131 < 1.207 -> overlap.
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    r_b = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    c_a, r_a, h_a = np.zeros((1, 3)), np.eye(3)[None], np.full((1, 3), 0.5)
    for d, expect in ((0.9, False), (0.8, True)):
        hit = obb_overlap(c_a, r_a, h_a, np.array([d, d, 0.0]), r_b, np.full(3, 0.5))
        assert hit.tolist() == [expect]
