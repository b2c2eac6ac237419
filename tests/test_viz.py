"""Rerun recordings: write episodes (synthetic and a real smoke bench), read the .rrd back and check the
meshes, the pinhole, the blueprint and the per-order entities; the view command; records unchanged by it."""

import grare_sim  # noqa: F401  (first: headless GL backend before mujoco loads)
import mujoco
import numpy as np
import pytest
import rerun as rr
import trimesh
from grare_sim.bench.config import BenchConfig
from grare_sim.bench.run import run_bench
from grare_sim.cli import main
from grare_sim.loop.records import AttemptRecord, Observation
from grare_sim.types import GraspCandidates, RGBDFrame
from grare_sim.viz import viewer as viewer_mod
from grare_sim.viz.geometry import body_visual_mesh
from grare_sim.viz.geometry import gripper_outlines
from grare_sim.viz.recorder import EpisodeRecorder, NullRecorder, make_recorder
from grare_sim.viz.viewer import combine_scene, view

TINY_XML = """
<mujoco>
  <worldbody>
    <body name="table" pos="0 0 -0.02"><geom type="box" size="0.5 0.5 0.02" group="2" rgba="0.8 0.7 0.6 1"/>
      <geom type="box" size="0.5 0.5 0.02" group="3"/></body>
    <body name="ur3/base" pos="0 0 0">
      <geom type="cylinder" size="0.05 0.02" group="2" rgba="0.4 0.6 0.8 1"/>
      <geom type="sphere" size="0.05" group="3"/>
      <body name="ur3/2f85/link" pos="0 0 0.2"><joint axis="0 1 0"/>
        <geom type="capsule" size="0.03 0.05" group="2" rgba="0.7 0.7 0.7 1"/>
        <geom type="box" size="0.01 0.02 0.03" pos="0 0 0.08" group="2" rgba="0.1 0.1 0.1 1"/>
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
    """Entity path -> (is_static, timelines, temporal rows, component columns) over the recording's chunks."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    out: dict = {}
    for ch in reader.stream(store=reader.recordings()[0]).to_chunks():
        static, tl, rows, cols = out.get(ch.entity_path, (False, set(), 0, set()))
        out[ch.entity_path] = (static or ch.is_static, tl | set(ch.timeline_names),
                               rows + (0 if ch.is_static else ch.num_rows),
                               cols | {c for c in ch.to_record_batch().schema.names if ":" in c})
    return out


def _views(path) -> dict:
    """View name -> (kind, origin) of the blueprint stored in the file."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    stores = reader.blueprints()
    assert len(stores) == 1, stores
    out = {}
    for ch in reader.stream(store=stores[0]).to_chunks():
        rb = ch.to_record_batch()
        if "ViewBlueprint:display_name" in rb.schema.names:
            for name, kind, origin in zip(rb.column("ViewBlueprint:display_name").to_pylist(),
                                          rb.column("ViewBlueprint:class_identifier").to_pylist(),
                                          rb.column("ViewBlueprint:space_origin").to_pylist()):
                out[name[0]] = (kind[0], origin[0])
    return out


def test_episode_round_trip(tmp_path, strict, monkeypatch):
    from grare_sim.viz import recorder as rec_mod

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
    expected = ["/world/cell/table", "/world/objects/obj0", "/world/camera", "/world/camera/rgb",
                "/world/camera/depth", "/world/camera/segmentation", "/world/cloud", "/world/candidates/detector",
                "/world/candidates/grare", "/world/selected", "/world/robot/base", "/world/robot/2f85_link",
                "/log/observation", "/log/attempt", "/metrics/success", "/metrics/gsr_running", "/metrics/latency"]
    missing = [e for e in expected if e not in ents]
    assert not missing, f"missing {missing}; file has {sorted(ents)}"
    assert ents["/world/cell/table"][0] and "Mesh3D:vertex_positions" in ents["/world/cell/table"][3]
    assert ents["/world/objects/obj0"][0] and "sim_time" in ents["/world/objects/obj0"][1]  # static mesh, moving pose
    link = ents["/world/robot/2f85_link"]
    assert link[0] and {"Mesh3D:vertex_positions", "Mesh3D:vertex_colors", "Transform3D:mat3x3"} <= link[3]
    # the initial pose (from a fresh MjData) and every physics sample
    assert ents["/world/objects/obj0"][2] == 6 and link[2] == 6 and {"sim_time", "cycle"} <= link[1]
    cam = ents["/world/camera"]
    assert {"Pinhole:image_from_camera", "Pinhole:resolution", "Transform3D:translation"} <= cam[3]
    assert "cycle" in ents["/world/candidates/grare"][1]
    views = _views(path)
    assert views["3-D scene"] == ("3D", "/world") and views["wrist camera"] == ("2D", "/world/camera")
    assert {"top-50 candidates by score", "attempt log", "running GSR (%)"} <= set(views)


def test_link_meshes_follow_the_mujoco_geoms():
    model = mujoco.MjModel.from_xml_string(TINY_XML)
    link = model.body("ur3/2f85/link").id
    mesh = body_visual_mesh(model, link)
    assert mesh["triangles"].max() == len(mesh["positions"]) - 1
    # capsule (radius 0.03, half-length 0.05) + box at z = 0.08 (half-height 0.03): z spans -0.08 .. 0.11
    assert mesh["positions"][:, 2].min() == pytest.approx(-0.08, abs=1e-6)
    assert mesh["positions"][:, 2].max() == pytest.approx(0.11, abs=1e-6)
    assert np.allclose(np.linalg.norm(mesh["normals"], axis=1), 1.0, atol=1e-5)
    # colours per geom: the box's dark vertices and the capsule's grey ones
    assert {tuple(c) for c in mesh["colors"][:, :3].tolist()} == {(178, 178, 178), (25, 25, 25)}
    assert body_visual_mesh(model, model.body("obj0").id) is None  # no group-2 geom


def test_gripper_outline_geometry():
    cands = _candidates(1)
    T = np.eye(4)
    strip = gripper_outlines(cands, T)[0]
    tcp = cands.tcp_positions()[0]
    # fingertips at tcp +- width/2 along the closing axis (camera x here)
    np.testing.assert_allclose(strip[3], tcp + [0.025, 0, 0], atol=1e-6)
    np.testing.assert_allclose(strip[6], tcp - [0.025, 0, 0], atol=1e-6)
    # palm line FINGER_LENGTH behind the tips along -approach (camera -z here)
    assert strip[1][2] == pytest.approx(tcp[2] - grare_sim.robots.robotiq_2f85.FINGER_LENGTH)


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
    monkeypatch.setattr(viewer_mod.subprocess, "Popen", lambda *a, **k: pytest.fail("viewer started headless"))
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
    monkeypatch.setattr(viewer_mod.subprocess, "Popen", lambda cmd, **k: calls.append(cmd))
    view(tmp_path / "ep.rrd")
    assert calls and calls[0][-1] == str(tmp_path / "ep.rrd")


# --- a real smoke bench with --rerun ---------------------------------------------------------
SMOKE = BenchConfig(suite="smoke", scenes=(1,), orders=("detector", "grare"), max_cycles=1, max_candidates=120)


@pytest.fixture(scope="module")
def smoke_runs(tmp_path_factory):
    """The same two episodes recorded and not recorded."""
    rec_dir, plain_dir = tmp_path_factory.mktemp("rec"), tmp_path_factory.mktemp("plain")
    recorded = run_bench(BenchConfig(**{**SMOKE.to_dict(), "orders": SMOKE.orders, "scenes": SMOKE.scenes,
                                        "rerun": True}), rec_dir, workers=1, progress=False)
    plain = run_bench(SMOKE, plain_dir, workers=1, progress=False)
    return rec_dir, recorded, plain


def _results(episodes):
    # wall-clock fields, the recording's path and the config hash ('run': --rerun is part of the config) differ
    keep = []
    for e in sorted(episodes, key=lambda e: e["key"]):
        e = {k: v for k, v in e.items() if k not in ("wall_seconds", "rerun", "run")}
        e["attempts"] = [{k: v for k, v in a.items() if k not in ("timings", "run")} for a in e["attempts"]]
        keep.append(e)
    return keep


def test_recording_does_not_change_the_records(smoke_runs):
    _, recorded, plain = smoke_runs
    assert len(recorded) == 2 and all(e["rerun"] for e in recorded)
    assert _results(recorded) == _results(plain)


def test_combined_scene_has_both_orders_side_by_side(smoke_runs, tmp_path):
    run_dir, _, _ = smoke_runs
    path = combine_scene(run_dir, 1, out=tmp_path / "s1.rrd")
    ents = _entities(path)
    for order in ("detector", "grare"):
        for sub in ("world/robot/2f85_gripper", "world/robot/shoulder_link", "world/cell/grasp_bin",
                    "world/objects/obj0", "world/camera", "world/camera/rgb", "world/cloud", "log/attempt"):
            assert f"/{order}/{sub}" in ents, (order, sub, sorted(ents))
        assert "Pinhole:image_from_camera" in ents[f"/{order}/world/camera"][3]
        assert "Mesh3D:vertex_positions" in ents[f"/{order}/world/robot/2f85_left_finger"][3]
        assert "Points3D:colors" in ents[f"/{order}/world/cloud"][3]
    # the detector episode draws only its own layer; the GraRe episode draws both orders' top 50
    assert "/grare/world/candidates/grare" in ents and "/grare/world/candidates/detector" in ents
    assert "/detector/world/candidates/grare" not in ents
    views = _views(path)
    for order in ("detector", "grare"):
        assert views[f"3-D scene ({order} order)"] == ("3D", f"/{order}/world")
        assert views[f"wrist camera ({order} order)"] == ("2D", f"/{order}/world/camera")
        assert f"top-50 candidates by score ({order} order)" in views
    assert views["attempt log"][0] == "TextLog" and views["running GSR (%)"][0] == "TimeSeries"
    # the episode files carry their own single-order layout
    single = _views(run_dir / "rerun" / "antipodal-grare-s1-e0.rrd")
    assert single["3-D scene"] == ("3D", "/world")


def test_view_command_on_a_run_dir(smoke_runs, monkeypatch, capsys):
    run_dir, _, _ = smoke_runs
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", str(run_dir), "--scene", "1"]) == 0
    out = capsys.readouterr().out
    assert "antipodal-s1-e0-orders.rrd" in out and "no display" in out
    assert (run_dir / "rerun" / "antipodal-s1-e0-orders.rrd").is_file()
    assert main(["view", str(run_dir)]) == 2
    assert "--scene N" in capsys.readouterr().err
    assert main(["view", str(run_dir), "--scene", "2"]) == 2
    err = capsys.readouterr().err
    assert "no finished episode 0 of scene 2" in err and "finished scenes: 1" in err and err.count("\n") == 1
    assert main(["view", str(run_dir / "missing.rrd")]) == 2
    assert "no such recording" in capsys.readouterr().err


def test_view_needs_recordings(smoke_runs, tmp_path, capsys):
    import shutil

    run_dir, _, _ = smoke_runs
    bare = tmp_path / "bare"
    shutil.copytree(run_dir, bare, ignore=shutil.ignore_patterns("rerun"))
    assert main(["view", str(bare), "--scene", "1"]) == 2
    assert "--rerun" in capsys.readouterr().err
