"""A second gripper, registered here only: a Robotiq 2F-140-like hand on the UR3.

Its stroke is the 2F-140's and its fingers are longer, on the 2F-85's mechanism: the MJCF is the
2F-85's, edited with ``mujoco.MjSpec`` (fingers moved out and lengthened, the joints' travel and the
TCP moved). Nothing in grare_sim knows it: the labels, the detector, the cloud filter, the executor
and the bench take its geometry from the spec they are handed.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from grare_sim.detectors.base import detect_checked, make_detector, synthetic_tabletop_frame, validate_candidates
from grare_sim.errors import ConfigError
from grare_sim.labels.labeler import label_grasps
from grare_sim.planning.cloud_filter import gripper_collides
from grare_sim.robots import UR3_2F85, GripperSpec, RobotSpec, register_robot
from grare_sim.robots import gripper_boxes as boxes
from grare_sim.robots import robotiq_2f85
from grare_sim.robots import spec as spec_mod
from grare_sim.robots.spec import get_gripper
from grare_sim.types import GraspCandidates, SceneGeometry

STROKE = 0.140  # Robotiq 2F-140 datasheet: stroke 140 mm
FINGER_LENGTH = 0.080  # ours: 20 mm longer than the 2F-85's 60 mm
GRIP_FORCE = 100.0  # within the 2F-140 datasheet's 10-125 N; the 2F-85 model's actuator bound
FLANGE_TO_TCP = robotiq_2f85.COUPLING_LENGTH + robotiq_2f85.PALM_LENGTH + FINGER_LENGTH  # 0.180 m

GRIPPER_2F140 = dataclasses.replace(
    robotiq_2f85.GRIPPER, name="2f140", max_width=STROKE, finger_length=FINGER_LENGTH, grip_force=GRIP_FORCE,
    flange_to_tcp=FLANGE_TO_TCP, camera_back=FLANGE_TO_TCP - 0.045)  # the housing stays 45 mm from the flange


def write_2f140(path: Path) -> Path:
    """The 2F-85 model with the 2F-140's stroke and longer fingers, as MJCF at ``path``."""
    s = mujoco.MjSpec.from_file(str(UR3_2F85.gripper_xml))
    s.modelname = "robotiq_2f140_like"
    out = (STROKE - robotiq_2f85.MAX_WIDTH) / 2  # each finger moves out by this at the open stop
    longer = FINGER_LENGTH - robotiq_2f85.FINGER_LENGTH
    for side, sign in (("left", 1.0), ("right", -1.0)):
        for g in s.body(f"{side}_finger").geoms:
            g.pos[1] += sign * out
            if g.size[2] > robotiq_2f85.PAD_LENGTH / 2 + 1e-9:  # a finger link: lengthened towards the TCP
                g.size[2] += longer / 2
                g.pos[2] += longer / 2
            else:  # a pad: moved with the fingertip
                g.pos[2] += longer
        s.joint(f"{side}_finger_joint").range = [0.0, STROKE / 2]
    s.actuator("fingers").ctrlrange = [0.0, STROKE]
    s.site("tcp").pos = [0.0, 0.0, FLANGE_TO_TCP]  # the gripper body's frame is the flange's
    path.write_text(s.to_xml())
    return path


def _rename(names: tuple, old: str, new: str) -> tuple:
    return tuple(n.replace(old, new, 1) for n in names)


def make_robot(gripper_xml: Path) -> RobotSpec:
    """The UR3 with the 2F-140-like hand, its names under ``ur3/2f140/``."""
    old, new = "ur3/2f85/", "ur3/2f140/"
    r = UR3_2F85
    return dataclasses.replace(
        r, name="ur3_2f140", gripper_xml=gripper_xml, gripper_prefix="2f140/", gripper=GRIPPER_2F140,
        gripper_actuator=r.gripper_actuator.replace(old, new), finger_joints=_rename(r.finger_joints, old, new),
        pad_geoms=_rename(r.pad_geoms, old, new), tcp_site=r.tcp_site.replace(old, new),
        camera=r.camera.replace(old, new), gripper_body=r.gripper_body.replace(old, new))


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    spec = register_robot(make_robot(write_2f140(tmp_path_factory.mktemp("grippers") / "2f140.xml")))
    yield spec
    del spec_mod._ROBOTS[spec.name]


@pytest.fixture(scope="module")
def model(robot):
    return robot.cell_mjspec().compile()


# --- the spec and its model ------------------------------------------------------------------------


def _collision_boxes(model, data, robot: RobotSpec) -> list:
    """(lo, hi) grasp-frame bounds of the hand's collision geoms (gripper body and fingers), jaws open."""
    site = model.site(robot.tcp_site).id
    R, t = data.site_xmat[site].reshape(3, 3), data.site_xpos[site]
    bodies = {model.body(robot.gripper_body).id} | {model.geom_bodyid[model.geom(p).id] for p in robot.pad_geoms}
    corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
    out = []
    for g in np.flatnonzero(np.isin(model.geom_bodyid, list(bodies)) & (model.geom_contype > 0)):
        local = (data.geom_xpos[g] + (corners * model.geom_size[g]) @ data.geom_xmat[g].reshape(3, 3).T - t) @ R
        out.append((local.min(axis=0), local.max(axis=0)))
    return out


def _expected_boxes(g: GripperSpec) -> dict:
    """The spec's boxes, jaws open at the stroke, as grasp-frame (lo, hi) bounds: the +y finger's link (behind
    its pad, the whole finger length) and pad, the palm and the camera housing."""
    w, L = g.max_width / 2, g.finger_length
    cam_c = np.array([-g.camera_back, 0.0, -g.camera_side])
    return {
        "finger": ((-L, w + g.pad_thickness, -g.finger_height / 2), (0.0, w + g.finger_thickness, g.finger_height / 2)),
        "pad": ((-g.pad_length, w, -g.pad_height / 2), (0.0, w + g.pad_thickness, g.pad_height / 2)),
        "palm": ((-L - g.palm_length, -g.palm_half_y, -g.palm_half_z), (-L, g.palm_half_y, g.palm_half_z)),
        "camera": (cam_c - g.camera_half, cam_c + g.camera_half),
    }


@pytest.mark.parametrize("which", ["2f85", "2f140"])
def test_the_gripper_spec_agrees_with_its_compiled_model(which, robot, model):
    from grare_sim.planning.executor import Executor
    from grare_sim.sim import cell

    r, m = (UR3_2F85, cell.cell_spec().compile()) if which == "2f85" else (robot, model)
    g = r.gripper
    data = mujoco.MjData(m)
    mujoco.mj_kinematics(m, data)
    found = _collision_boxes(m, data, r)
    for part, (lo, hi) in _expected_boxes(g).items():
        assert any(np.allclose(lo, a, atol=1e-9) and np.allclose(hi, b, atol=1e-9) for a, b in found), part
    assert m.actuator(r.gripper_actuator).ctrlrange[1] == pytest.approx(g.max_width)
    assert sum(m.joint(j).range[1] for j in r.finger_joints) == pytest.approx(g.max_width)
    flange = data.site_xpos[m.site(r.flange_site).id]
    assert np.linalg.norm(data.site_xpos[m.site(r.tcp_site).id] - flange) == pytest.approx(g.flange_to_tcp)
    assert Executor(m, data, spec=r).gap() == pytest.approx(g.max_width)  # the executor opens to the stroke


def test_grippers_by_name_and_their_checks(robot):
    assert get_gripper() is robotiq_2f85.GRIPPER is UR3_2F85.gripper
    assert get_gripper("2f140") is GRIPPER_2F140 and get_gripper(robot) is GRIPPER_2F140
    with pytest.raises(ConfigError, match=r"unknown gripper 'panda'; valid choices: 2f140, 2f85"):
        get_gripper("panda")
    with pytest.raises(ConfigError, match="finger_length must be finite"):
        dataclasses.replace(GRIPPER_2F140, finger_length=-0.01)
    with pytest.raises(ConfigError, match="pads"):
        dataclasses.replace(GRIPPER_2F140, pad_length=0.09)
    assert isinstance(GRIPPER_2F140, GripperSpec) and GRIPPER_2F140 != robotiq_2f85.GRIPPER


def test_the_box_model_follows_the_gripper():
    w, d = np.array([0.12]), np.array([0.02])
    b85 = boxes.gripper_boxes(robotiq_2f85.GRIPPER, np.minimum(w, 0.085), d)
    b140 = boxes.gripper_boxes(GRIPPER_2F140, w, d)
    # fingers beside the 120 mm opening, 80 mm long, the palm behind them widened to the pre-shaped fingers
    c, h = b140["finger_pos"]
    assert c[0] == pytest.approx([0.02 - 0.04, 0.06 + 0.005, 0.0]) and h[0] == pytest.approx([0.04, 0.005, 0.011])
    assert b140["palm"][1][0, 1] == pytest.approx(0.13 / 2 + 0.01) and b85["palm"][1][0, 1] == pytest.approx(0.0525)
    assert b140["palm"][0][0, 0] == pytest.approx(0.02 - 0.08 - (0.09 + 0.10) / 2)
    assert boxes.preshape_width(GRIPPER_2F140, [0.135]) == pytest.approx([0.14])


# --- one labelled frame --------------------------------------------------------------------------

WIDE = (0.05, 0.11, 0.05)  # x, y, height [m]: 110 mm across y, beyond the 2F-85's stroke


def _scene() -> SceneGeometry:
    table = np.eye(4)
    table[2, 3] = -0.01
    mesh = trimesh.creation.box(WIDE)
    mesh.apply_translation([0.0, 0.0, WIDE[2] / 2])
    return SceneGeometry({0: mesh}, [(table, np.array([0.5, 0.5, 0.01]))])


def _across(frame, width: float, depth: float = 0.02) -> GraspCandidates:
    """One top-down grasp across the box's 110 mm, in the camera frame of ``frame``."""
    R_w = np.stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], axis=1)
    T = frame.T_world_cam
    t_cam = (np.array([0.0, 0.0, WIDE[2]]) - T[:3, 3]) @ T[:3, :3]  # the middle of the box's top face
    return GraspCandidates(rotations=(T[:3, :3].T @ R_w)[None], translations=t_cam[None], widths=[width],
                           heights=[0.02], depths=[depth], scores=[1.0])


def test_a_frame_labelled_with_the_wide_gripper(robot):
    frame = synthetic_tabletop_frame(boxes=((0.0, 0.0) + WIDE + (0.0,),))
    scene = _scene()
    cands = _across(frame, 0.12)
    # the 2F-140 holds it; the 2F-85 cannot open that wide (width clipped to its stroke: the fingers hit the box)
    wide = label_grasps(cands, frame.T_world_cam, scene, gripper=robot.gripper)
    assert not wide.collision[0] and not wide.empty[0] and np.isfinite(wide.mu[0]) and wide.object_id[0] == 0
    narrow = label_grasps(cands, frame.T_world_cam, scene)
    assert narrow.collision[0] and not np.isfinite(narrow.mu[0])
    assert label_grasps(cands, frame.T_world_cam, scene, gripper="2f140").mu[0] == wide.mu[0]
    # the width check keeps it for the 2F-140, rejects it for the 2F-85
    assert validate_candidates(cands, gripper="2f140")[1] == {}
    assert validate_candidates(cands)[1] == {"width_out_of_range": 1}
    # the cloud filter: the 2F-140's fingers clear the box's top; the 2F-85's, open at most 85 mm, sit in it
    points, _ = frame.point_cloud(stride=2)
    assert not gripper_collides(points, cands, gripper=robot)[0]
    assert gripper_collides(points, _across(frame, robotiq_2f85.MAX_WIDTH))[0]


def test_the_detector_proposes_wide_grasps_for_the_wide_gripper(robot):
    frame = synthetic_tabletop_frame(boxes=((0.0, 0.0) + WIDE + (0.0,),))
    det = make_detector("antipodal", seed=0, max_candidates=200, gripper="2f140")
    cands, rejected, _ = detect_checked(det, frame)  # validated for the detector's own gripper
    assert det.gripper is GRIPPER_2F140 and rejected == {}
    assert cands.widths.max() > robotiq_2f85.MAX_WIDTH and cands.widths.max() <= STROKE
    narrow, _, _ = detect_checked(make_detector("antipodal", seed=0, max_candidates=200), frame)
    assert narrow.widths.max() <= robotiq_2f85.MAX_WIDTH
    across = cands.subset(np.flatnonzero(cands.widths > 0.11))
    labels = label_grasps(across, frame.T_world_cam, _scene(), gripper=robot)
    assert np.isfinite(labels.mu).any()  # some grasps across the 110 mm are good ones for the 2F-140


# --- one short episode ---------------------------------------------------------------------------


def test_a_smoke_episode_with_the_wide_gripper(robot, tmp_path):
    from grare_sim.bench.config import BenchConfig
    from grare_sim.bench.run import run_bench

    # the detector plans for the robot's gripper without being told (detector_kwargs empty)
    cfg = BenchConfig(suite="smoke", robot=robot.name, orders=("detector",), scenes=(1,), max_cycles=2,
                      max_candidates=60)
    (ep,) = run_bench(cfg, tmp_path, workers=1, progress=False)
    assert ep.get("error") is None and ep["attempts"], ep
    assert all(a["outcome"] != "physics" for a in ep["attempts"])


def test_detectors_that_plan_for_a_gripper_get_the_robots(robot):
    from grare_sim.bench.config import BenchConfig
    from grare_sim.bench.worker import _WORKER_CACHE, _components, _detector_key
    from grare_sim.detectors.base import for_robot
    from grare_sim.gym_env.pick_env import GraRePickEnv

    assert for_robot("antipodal", {}, robot.name)["gripper"] is robot.gripper
    assert for_robot("antipodal", {"gripper": "robotiq_2f85"}, robot.name) == {"gripper": "robotiq_2f85"}
    assert for_robot("gn", {"threads": 1}, robot.name) == {"threads": 1}  # no gripper option: widths are checked
    cfg = BenchConfig(suite="smoke", robot=robot.name, orders=("detector",), max_candidates=60)
    _components(cfg)
    assert _WORKER_CACHE[_detector_key(cfg)].gripper is robot.gripper
    assert _detector_key(cfg) != _detector_key(BenchConfig(suite="smoke", orders=("detector",), max_candidates=60))
    env = GraRePickEnv(suite="smoke", robot=robot.name, max_candidates=60)
    assert env.detector.gripper is robot.gripper
    env.close()


def _same_labels(a, b) -> bool:
    return bool(np.array_equal(a.collision, b.collision) and np.array_equal(a.mu, b.mu))


def test_the_loop_labels_with_its_robots_gripper(robot):
    from grare_sim.bench.worker import scene_seed
    from grare_sim.loop.pick_loop import PickLoop
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import recipe

    det = make_detector("antipodal", seed=0, max_candidates=60, gripper=robot.gripper)
    loop = PickLoop(build_scene(recipe("smoke", 1, scene_seed(0, 1, 0)), robot=robot), det, seed=0)  # the bench's
    try:
        obs = loop.observe()
        assert obs.candidates.widths.max() > robotiq_2f85.MAX_WIDTH  # the case where the two grippers differ
        geometry = loop.scene.geometry(loop.data, objects=sorted(loop.remaining()))
        ref = label_grasps(obs.candidates, obs.frame.T_world_cam, geometry, gripper=robot)
        assert _same_labels(obs.labels, ref)
    finally:
        loop.close()


def test_labelled_frames_label_with_their_robots_gripper(robot):
    from grare_sim.labelled_frames import FrameSource

    src = FrameSource("smoke", 0, make_detector("antipodal", seed=0, max_candidates=60, gripper=robot.gripper),
                      spec=robot)
    lf = src.get(1, 0)
    assert lf.candidates.widths.max() > robotiq_2f85.MAX_WIDTH
    ref = label_grasps(lf.candidates, lf.frame.T_world_cam, src.scene.geometry(src._data), gripper=robot)
    assert _same_labels(lf.labels, ref)
