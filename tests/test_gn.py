"""GraspNet-baseline port: parity with the upstream code on recorded fixtures, the loader, the detector end to end.

The fixtures come from benchmarks/parity_graspnet_family.py (the upstream
model code on random weights in the official layout, numpy stand-ins for its
CUDA ops); nothing here needs the upstream code.
"""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from grare_sim.detectors import upstream_io as IO
from grare_sim.detectors import upstream_weights as W

from grare_sim.detectors import upstream_weights as UW
from grare_sim.errors import CheckpointError, DetectorError
from grare_sim.nets.graspnet import GraspNet, pred_decode

FIX = Path(__file__).parent / "fixtures" / "gn"
LAYOUT = {k: tuple(v) for k, v in json.loads((FIX / "layout.json").read_text()).items()}
META = json.loads((FIX / "meta.json").read_text())
ATOL = 1e-5


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _parity_state() -> dict:
    """The harness's random weights: seeded, with the objectness shift that splits the seeds."""
    state = UW.random_state_dict(LAYOUT, META["weight_seed"])
    state["view_estimator.vpmodule.conv3.bias"][1] -= META["objectness_bias_shift"]
    return state


def _parity_net() -> GraspNet:
    return W.load_into(GraspNet(), _parity_state()).eval()


def _slices(ep, keep):
    out = {f"sa{i}_inds": ep[f"sa{i}_inds"][0] for i in (1, 2)}
    out["sa1_features"] = ep["sa1_features"][0, :, :keep]
    out["sa4_features"] = ep["sa4_features"][0, :, :keep]
    out["fp2_features"] = ep["fp2_features"][0, :, :keep]
    out["objectness_score"] = ep["objectness_score"][0]
    out["view_score"] = ep["view_score"][0, :keep]
    out["grasp_top_view_inds"] = ep["grasp_top_view_inds"][0]
    out["grasp_top_view_xyz"] = ep["grasp_top_view_xyz"][0, :keep]
    out["vp_features"] = ep["vp_features"][0, :64, :keep]
    for k in ("grasp_score_pred", "grasp_angle_cls_pred", "grasp_width_pred", "grasp_tolerance_pred"):
        out[k] = ep[k][0, :, :keep]
    return {k: v.numpy() for k, v in out.items()}


def test_module_tree_is_the_official_layout():
    ours = {k: tuple(v.shape) for k, v in GraspNet().state_dict().items()}
    assert ours == LAYOUT and len(LAYOUT) == 162
    assert sum(p.numel() for p in GraspNet().parameters()) == 1025964  # upstream GraspNet's parameter count


@pytest.mark.parametrize("frame", [0, 1])
def test_every_stage_matches_upstream(frame):
    rec = np.load(FIX / f"frame{frame}.npz")
    net = _parity_net()
    with torch.no_grad():
        ep = net(torch.from_numpy(rec["point_clouds"])[None])
        grasps = pred_decode(ep)[0].numpy()
    ours = _slices(ep, META["keep"])
    for name, got in ours.items():
        want = rec[name]
        assert got.shape == want.shape, name
        if want.dtype.kind in "iu":
            assert np.array_equal(got, want), name
        else:
            assert np.abs(got - want).max() <= ATOL, (name, np.abs(got - want).max())
    assert grasps.shape == rec["grasps"].shape and len(grasps) == META["frames"][frame]["grasps"]
    assert np.abs(grasps - rec["grasps"]).max() <= ATOL
    assert 0 < len(grasps) < 1024  # the objectness mask cut some seeds, not all


def _write_checkpoint(path, state):
    torch.save({"epoch": 7, "model_state_dict": state, "optimizer_state_dict": {"state": {}, "param_groups": []}},
               path)
    return path


def test_published_layout_round_trips_through_the_detector(tmp_path):
    from grare_sim.detectors.gn import GNDetector

    state = UW.random_state_dict(LAYOUT, 11)
    det = GNDetector(checkpoint=str(_write_checkpoint(tmp_path / "checkpoint-rs.tar", state)))
    loaded = det.net.state_dict()
    assert set(loaded) == set(state) and all(torch.equal(loaded[k], state[k]) for k in state)
    bad = dict(state)
    bad.pop("grasp_generator.tolerance.conv3.bias")
    bad["grasp_generator.tolerance.conv4.bias"] = torch.zeros(12)
    with pytest.raises(CheckpointError) as e:
        GNDetector(checkpoint=str(_write_checkpoint(tmp_path / "bad.tar", bad)))
    msg = str(e.value)
    assert "unused source tensors: grasp_generator.tolerance.conv4.bias" in msg
    assert "unfilled targets: grasp_generator.tolerance.conv3.bias" in msg and "\n" not in msg


def test_missing_weights_name_the_file_and_the_page(tmp_path, monkeypatch):
    from grare_sim.detectors.base import make_detector

    monkeypatch.setenv("GRARE_SIM_CACHE", str(tmp_path))
    with pytest.raises(DetectorError) as e:
        make_detector("gn")
    msg = str(e.value)
    assert "checkpoint-rs.tar" in msg and "github.com/graspnet/graspnet-baseline" in msg and "\n" not in msg
    assert str(tmp_path / "weights" / "gn" / "checkpoint-rs.tar") in msg
    with pytest.raises(DetectorError, match="checkpoint-kn.tar"):
        make_detector("gn", camera="kinect")


@pytest.fixture
def gn_cache(tmp_path, monkeypatch):
    """A user cache with the real built assets and a random-weight checkpoint-rs.tar in the weights folder."""
    from grare_sim.paths import cache_dir

    real = cache_dir()
    cache = tmp_path / "cache"
    (cache / "weights" / "gn").mkdir(parents=True)
    for entry in real.iterdir():
        if entry.name != "weights":
            (cache / entry.name).symlink_to(entry)
    _write_checkpoint(cache / "weights" / "gn" / "checkpoint-rs.tar", _parity_state())
    monkeypatch.setenv("GRARE_SIM_CACHE", str(cache))
    return cache


def test_detector_on_a_frame(gn_cache):
    from grare_sim.detectors.base import detect_checked, make_detector, synthetic_tabletop_frame

    det = make_detector("gn", seed=0, max_candidates=50)
    frame = synthetic_tabletop_frame(width=320, height=240, fx=308.0, fy=308.0)
    cands, rejected, _ = detect_checked(det, frame)
    assert 0 < len(cands) <= 50 and not rejected
    assert list(cands.detector_rank) == list(range(len(cands))) and np.all(np.diff(cands.scores) <= 0)
    assert cands.widths.max() <= 0.085 and set(np.round(cands.depths, 6)) <= {0.01, 0.02, 0.03, 0.04}
    again, _, _ = detect_checked(make_detector("gn", seed=0, max_candidates=50), frame)
    assert np.array_equal(again.translations, cands.translations)  # same seed, same draw


def test_eval_and_bench_end_to_end(gn_cache, tmp_path, capsys):
    from grare_sim import cli

    assert cli.main(["eval", "--detector", "gn", "--suite", "smoke", "--frames", "1", "--orders", "detector",
                     "--labels", "pad", "--max-candidates", "50", "--json", str(tmp_path / "e.json"), "--quiet"]) == 0
    res = json.loads((tmp_path / "e.json").read_text())["suites"][0]
    assert res["frames"] == 1 and res["candidates_per_frame"] > 0
    assert cli.main(["bench", "--detector", "gn", "--suite", "smoke", "--scenes", "1", "--max-cycles", "1",
                     "--orders", "detector", "--workers", "1", "--max-candidates", "50",
                     "--out", str(tmp_path / "run"), "--json", str(tmp_path / "b.json"), "--quiet"]) == 0
    assert (tmp_path / "b.json").exists()


def test_demo_post_processing_matches_upstream():
    """collision_detector.py + graspnetAPI's nms() / sort_by_score() on frame 0's grasps (recorded in their venv)."""
    rec, post = np.load(FIX / "frame0.npz"), np.load(FIX / "postprocess.npz")
    arr = rec["grasps"].astype(np.float64)
    mask = IO.collision_mask(rec["point_clouds"].astype(np.float64), arr)
    assert np.array_equal(mask, post["collision"]) and 0 < mask.sum() < len(mask)
    for kept_arr, want in ((arr[~mask], post["kept"]), (arr, post["nms_all"])):
        ours = IO.candidates_from_grasp_array(kept_arr, 1024).to_graspnet_array()
        assert ours.shape == want.shape and len(want) > 0
        want = want.copy()
        want[:, 1] = np.minimum(want[:, 1], 0.085)  # our widths are the 2F-85's
        assert np.abs(ours - want).max() <= 1e-6
