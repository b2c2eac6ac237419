"""The default pipeline sees only the observation: GraRe's default masks, the "objects in the bin" test
of the stopping rule, and the segmentation's share of the recorded latency."""

import dataclasses

import mujoco
import numpy as np
import pytest

from grare_sim.perception.bin_contents import observed_objects
from grare_sim.sim import cell as cellmod
from grare_sim.sim import robot


class _Trap:
    """Ground truth that fails any read (as an array, by index, by attribute)."""

    def __array__(self, *a, **k):
        raise AssertionError("ground truth was read")

    def __getitem__(self, key):
        raise AssertionError("ground truth was read")

    def __getattr__(self, name):
        raise AssertionError(f"ground truth was read (.{name})")


@pytest.fixture(scope="module")
def smoke_frame():
    from grare_sim.detectors import make_detector
    from grare_sim.labelled_frames import FrameSource

    src = FrameSource("smoke", 0, make_detector("antipodal"), depth_noise=True)
    try:
        lf = src.get(1, 0)
    finally:
        src.close()
    return lf


def _poisons(seg: np.ndarray):
    rng = np.random.default_rng(0)
    ids = np.unique(seg[seg >= 0])
    perm = seg.copy()
    perm[seg >= 0] = rng.permutation(ids)[np.searchsorted(ids, seg[seg >= 0])]  # ids swapped between objects
    garbage = rng.integers(-1, len(ids) + 2, seg.shape).astype(seg.dtype)
    return {"none": None, "garbage": garbage, "permuted": perm, "trap": _Trap()}


def test_default_grare_order_never_reads_the_segmentation_or_the_labels(smoke_frame):
    from grare_sim.orders import make_order

    lf = smoke_frame
    frame, cands = lf.frame, lf.candidates
    grare = make_order("grare")  # default masks: own
    ref = grare.score(frame, cands)
    assert len(ref) == len(cands) > 50
    for name, poison in _poisons(np.asarray(frame.segmentation)).items():
        fresh = make_order("grare")  # no state carried from the clean frame
        got = fresh.score(dataclasses.replace(frame, segmentation=poison), cands, _Trap())
        np.testing.assert_array_equal(np.argsort(-got, kind="stable"), np.argsort(-ref, kind="stable"), err_msg=name)
        np.testing.assert_array_equal(got, ref, err_msg=name)
    # The poison bites where the truth is read: the upper-bound provider's order changes.
    truth = make_order("grare", masks="truth")
    clean = truth.score(frame, cands)
    bad = truth.score(dataclasses.replace(frame, segmentation=_poisons(np.asarray(frame.segmentation))["garbage"]),
                      cands)
    assert not np.array_equal(clean, bad)


def test_grare_order_time_includes_its_segmentation(smoke_frame):
    import time

    from grare_sim.orders import make_order

    grare = make_order("grare")
    t = time.perf_counter()
    grare.score(dataclasses.replace(smoke_frame.frame), smoke_frame.candidates)
    total = time.perf_counter() - t
    assert 0.0 < grare.timings["segment"] < total
    grare.score(smoke_frame.frame, smoke_frame.candidates.subset(np.zeros(0, dtype=np.int64)))
    assert grare.timings["segment"] == 0.0  # nothing to segment for an empty set


def test_bench_records_the_segmentation_inside_the_order_latency(tmp_path):
    from grare_sim.bench.config import BenchConfig
    from grare_sim.bench.run import EpisodeTask
    from grare_sim.bench.worker import run_episode
    from grare_sim.metrics.closed_loop import summarize
    from grare_sim.bench.report import format_tables, summarize_run

    cfg = BenchConfig(suite="smoke", orders=("grare",), scenes=(1,), max_cycles=1, max_candidates=100)
    assert cfg.masks == "own"
    ep = run_episode(cfg, EpisodeTask("grare", 1, 0))
    att = ep["attempts"][0]
    assert 0.0 < att["timings"]["segment"] < att["timings"]["order"]
    s = summarize([ep])
    if s["attempts"]:  # LAT = detect + order: the segmentation is inside it
        assert s["LAT"] == pytest.approx(att["timings"]["detect"] + att["timings"]["order"])
    summary = summarize_run(cfg.to_dict(), [ep])
    text = format_tables(summary)
    assert "GraRe masks own" in text and "includes its object segmentation" in text
    if s["attempts"]:
        assert summary["orders"]["grare"]["latency"]["segment"]["n"] == 1 and "segment " in text


def test_masks_are_part_of_the_run_config(tmp_path):
    from grare_sim.bench.config import BenchConfig
    from grare_sim.errors import ConfigError
    from grare_sim.rundir import RunDir, config_hash

    own, truth = BenchConfig(suite="smoke"), BenchConfig(suite="smoke", masks="truth")
    assert own.to_dict()["masks"] == "own" and config_hash(own.to_dict()) != config_hash(truth.to_dict())
    rd = RunDir(tmp_path / "run")
    rd.check_or_write_config(truth.to_dict())
    with pytest.raises(ConfigError, match=r"masks: 'truth' there, 'own' now"):
        rd.check_or_write_config(own.to_dict())  # a truth-mask run is not resumed as own


# --- objects in the bin, from the observation -------------------------------------------------
def _tray_frame(object_ids, away=False, seed=0):
    """A rendered observation of a scene holding ``object_ids`` (``away``: every object moved off the
    cell, leaving the tray empty)."""
    from grare_sim.sim.camera import DepthNoise, WristCamera
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import SceneRecipe

    recipe = SceneRecipe(suite="smoke", index=1, seed=seed, difficulty="easy", mode="packed", split="seen",
                         object_ids=tuple(object_ids))
    scene = build_scene(recipe)
    data = scene.make_data()
    if away:
        m = scene.model
        for k, b in enumerate(scene.body_ids):
            adr = m.jnt_qposadr[m.body_jntadr[b]]
            data.qpos[adr:adr + 3] = [2.0 + 0.3 * k, 2.0, 0.5]  # far outside the camera's view
        mujoco.mj_forward(m, data)
    cam = WristCamera(scene.model, robot.CAMERA, scene.geom_to_object, noise=DepthNoise(),
                      workspace=cellmod.grasp_workspace())
    try:
        frame = cam.render(data, rng=np.random.default_rng(seed))
    finally:
        cam.close()
    return frame


def _blind(frame):
    return dataclasses.replace(frame, segmentation=_Trap())


def test_empty_tray_shows_no_objects():
    frame = _tray_frame(["ycb/025_mug"], away=True)
    assert not np.any(np.asarray(frame.segmentation) >= 0)  # the truth agrees: nothing in view
    assert observed_objects(_blind(frame)) == []
    # without the workspace in its meta the cell's tray is used
    assert observed_objects(dataclasses.replace(_blind(frame), meta={})) == []


@pytest.mark.parametrize("obj", ["ycb/025_mug", "ycb/037_scissors"])  # one object; a thin flat one
def test_one_object_in_the_tray_is_seen(obj):
    frame = _tray_frame([obj])
    truth = np.asarray(frame.segmentation) >= 0
    assert truth.sum() > 1000
    seen = observed_objects(_blind(frame))
    assert seen, obj
    # every segment lies on the object (no floor, wall or noise segment)
    from grare_sim.perception.segmenter import GeometricSegmenter

    labels = GeometricSegmenter().segment(frame)
    for lab in seen:
        m = labels == lab
        assert np.count_nonzero(m & truth) >= 0.9 * np.count_nonzero(m), (obj, lab)


def test_min_pixels_drops_small_segments():
    frame = _blind(_tray_frame(["ycb/037_scissors"]))
    assert observed_objects(frame, min_pixels=10**7) == []
    from grare_sim.errors import ConfigError

    with pytest.raises(ConfigError, match="depth image"):
        observed_objects(dataclasses.replace(frame, depth=frame.depth.reshape(-1)))


@pytest.mark.parametrize("away", [True, False])
def test_stopping_rule_on_the_observed_tray(away):
    """The loop's rule fed by observed_objects: an observed empty tray twice ends the episode as
    'bin empty'; a tray where the thin scissors are seen does not count as empty."""
    from grare_sim.detectors import make_detector
    from grare_sim.loop.records import Observation
    from grare_sim.loop.pick_loop import PickLoop
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import SceneRecipe
    from grare_sim.types import GraspCandidates

    scene = build_scene(SceneRecipe(suite="smoke", index=1, seed=0, difficulty="easy", mode="packed", split="seen",
                                    object_ids=("ycb/037_scissors",)))
    loop = PickLoop(scene, make_detector("antipodal"), seed=0, label=False)
    try:
        if away:
            m = scene.model
            adr = m.jnt_qposadr[m.body_jntadr[scene.body_ids[0]]]
            loop.data.qpos[adr:adr + 3] = [2.0, 2.0, 0.5]
            mujoco.mj_forward(m, loop.data)
        for cycle in (1, 2):
            frame = _blind(loop.camera.render(loop.data, rng=np.random.default_rng(cycle)))
            seen = observed_objects(frame)
            assert bool(seen) is not away
            # no candidates: nothing is tried, only the rule decides how the episode goes on
            rec = loop.attempt(Observation(frame, GraspCandidates.empty(), None, seen, {}), np.zeros(0))
            assert rec.outcome == "no_candidate"
            if not away:
                break
            assert loop.done is (cycle == 2)  # the paper's rule: two consecutive empty observations
        assert loop.done
        assert loop.end_reason == ("bin empty" if away else "no candidate remains")
    finally:
        loop.close()
