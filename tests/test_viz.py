"""Rerun episode recorder: write a synthetic episode, read the .rrd back, check the entities."""

import grare_sim  # noqa: F401  (first: headless GL backend before mujoco loads)
import mujoco
import numpy as np
import pytest
import rerun as rr
import trimesh
from grare_sim.episode import AttemptRecord, Observation
from grare_sim.types import GraspCandidates, RGBDFrame
from grare_sim.viz import recorder as rec_mod
from grare_sim.viz.recorder import EpisodeRecorder, NullRecorder, gripper_outlines, make_recorder, view

TINY_XML = """
<mujoco>
  <worldbody>
    <body name="table" pos="0 0 -0.02"><geom type="box" size="0.5 0.5 0.02"/></body>
    <body name="ur3/base" pos="0 0 0">
      <geom type="sphere" size="0.05"/>
      <body name="ur3/link" pos="0 0 0.2"><geom type="sphere" size="0.03"/>
        <site name="ur3/2f85/tcp" pos="0.1 0 0"/></body>
    </body>
    <body name="obj0" pos="0.3 0 0.1"><freejoint/><geom type="box" size="0.02 0.02 0.02"/></body>
  </worldbody>
</mujoco>
"""


class _Asset:
    def visual_mesh(self):
        return trimesh.creation.box((0.04, 0.04, 0.04))


class _Scene:
    def __init__(self, model):
        self.model = model
        self.assets = [_Asset()]
        self.body_ids = np.array([model.body("obj0").id])


def _frame() -> RGBDFrame:
    h, w = 480, 640
    K = np.array([[600.0, 0, w / 2], [0, 600.0, h / 2], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down from 0.6 m
    T[:3, 3] = [0.3, 0.0, 0.6]
    seg = np.full((h, w), -1, np.int32)
    seg[200:280, 280:360] = 0
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[..., 1] = 128
    return RGBDFrame(rgb=rgb, depth=np.full((h, w), 0.6, np.float32), intrinsics=K, T_world_cam=T,
                     segmentation=seg)


def _candidates(k: int = 5) -> GraspCandidates:
    R = np.tile(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]), (k, 1, 1))  # approach +z_cam
    t = np.stack([np.linspace(-0.05, 0.05, k), np.zeros(k), np.full(k, 0.55)], axis=1)
    return GraspCandidates(R, t, np.full(k, 0.05), np.full(k, 0.02), np.full(k, 0.02), np.linspace(0.2, 0.9, k))


@pytest.fixture
def strict():
    before = rr.strict_mode()
    rr.set_strict_mode(True)  # a wrong logging call raises instead of warning
    yield
    rr.set_strict_mode(before)


def _entities(path) -> dict:
    """Entity path -> (is_static, timelines, temporal rows) over every chunk in the file."""
    from rerun.chunk import RrdReader

    out: dict = {}
    for ch in RrdReader(path).stream().to_chunks():
        static, tl, rows = out.get(ch.entity_path, (False, set(), 0))
        out[ch.entity_path] = (static or ch.is_static, tl | set(ch.timeline_names),
                               rows + (0 if ch.is_static else ch.num_rows))
    return out


def test_episode_round_trip(tmp_path, strict, monkeypatch):
    monkeypatch.setattr(rec_mod, "PHYSICS_BATCH", 2)  # exercise the batch flush as well as the final one
    model = mujoco.MjModel.from_xml_string(TINY_XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    frame, cands = _frame(), _candidates()
    obs = Observation(frame, cands, None, [0], {"render": 0.01, "detect": 0.1})
    path = tmp_path / "ep.rrd"
    rec = EpisodeRecorder(path, scene=_Scene(model))
    rec.log_observation(1, obs, {"detector": cands.scores, "grare": cands.scores[::-1].copy()})
    rec.log_selected(1, obs, slot=2, order="grare")
    for _ in range(5):
        mujoco.mj_step(model, data)
        rec.log_physics(data, data.time)
    record = AttemptRecord(cycle=1, outcome="success", executed_slot=2, rank_detector=2, rank_order=2, object=0,
                           num_candidates=len(cands), timings={"detect": 0.1, "order": 0.02})
    rec.log_attempt(1, record)
    # a cycle without candidates (clears the outlines) and without a pick
    empty = Observation(frame, GraspCandidates.empty(), None, [], {})
    rec.log_observation(2, empty, {"detector": np.zeros(0), "grare": np.zeros(0)})
    rec.log_selected(2, empty, slot=-1)
    rec.log_attempt(2, AttemptRecord(cycle=2, outcome="no_candidate"))
    rec.close()
    rec.close()  # idempotent

    ents = _entities(path)
    expected = ["/world/cell/table", "/world/objects/obj0", "/camera/rgb", "/camera/depth", "/camera/segmentation",
                "/world/camera", "/world/cloud", "/world/candidates/detector", "/world/candidates/grare",
                "/world/selected", "/world/robot/bodies", "/world/robot/links", "/world/robot/tcp",
                "/log/observation", "/log/attempt", "/metrics/success", "/metrics/gsr_running", "/metrics/latency"]
    missing = [e for e in expected if e not in ents]
    assert not missing, f"missing {missing}; file has {sorted(ents)}"
    assert ents["/world/cell/table"][0]  # static
    assert ents["/world/objects/obj0"][0] and "sim_time" in ents["/world/objects/obj0"][1]  # static mesh, moving pose
    assert ents["/world/objects/obj0"][2] == 5 and ents["/world/robot/links"][2] == 5  # every physics sample
    assert "cycle" in ents["/world/candidates/grare"][1]


def test_gripper_outline_geometry():
    cands = _candidates(1)
    T = np.eye(4)
    strip = gripper_outlines(cands, T)[0]
    tcp = cands.tcp_positions()[0]
    # fingertips at tcp +- width/2 along the closing axis (camera x here)
    np.testing.assert_allclose(strip[3], tcp + [0.025, 0, 0], atol=1e-6)
    np.testing.assert_allclose(strip[6], tcp - [0.025, 0, 0], atol=1e-6)
    # palm line FINGER_LENGTH behind the tips along -approach (camera -z here)
    assert strip[1][2] == pytest.approx(tcp[2] - grare_sim.gripper.FINGER_LENGTH)


def test_null_recorder_accepts_same_calls():
    rec = make_recorder(None)
    assert isinstance(rec, NullRecorder)
    rec.log_static(None, None)
    rec.log_observation(1, None, {})
    rec.log_selected(1, None, 0, "x")
    rec.log_physics(None, 0.0)
    rec.log_attempt(1, AttemptRecord(cycle=1, outcome="ik"))
    rec.close()


def test_view_headless_prints_hint(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(rec_mod.subprocess, "Popen", lambda *a, **k: pytest.fail("viewer started headless"))
    view(tmp_path / "ep.rrd")
    out = capsys.readouterr().out
    assert "rerun" in out and "--serve-web" in out and out.count("\n") == 1


def test_recorders_are_independent(tmp_path, strict):
    a, b = EpisodeRecorder(tmp_path / "a.rrd"), EpisodeRecorder(tmp_path / "b.rrd")
    a.log_attempt(1, AttemptRecord(cycle=1, outcome="success", executed_slot=0))
    b.log_attempt(1, AttemptRecord(cycle=1, outcome="ik"))
    a.close()
    b.log_attempt(2, AttemptRecord(cycle=2, outcome="ik"))  # b still records after a is closed
    b.close()
    assert "/metrics/gsr_running" in _entities(tmp_path / "a.rrd")
    assert "/metrics/gsr_running" not in _entities(tmp_path / "b.rrd")  # b never executed a grasp
    assert _entities(tmp_path / "b.rrd")["/log/attempt"][2] == 2
    assert rr.get_global_data_recording() is None  # the global stream stays untouched


def test_view_with_display_starts_viewer(tmp_path, monkeypatch):
    monkeypatch.setenv("DISPLAY", ":0")
    calls = []
    monkeypatch.setattr(rec_mod.subprocess, "Popen", lambda cmd, **k: calls.append(cmd))
    view(tmp_path / "ep.rrd")
    assert calls and calls[0][-1] == str(tmp_path / "ep.rrd")
