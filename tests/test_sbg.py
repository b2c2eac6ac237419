"""Scale-Balanced-Grasp port: parity with the upstream code on recorded fixtures, the loader, the detector.

Fixtures from benchmarks/parity_graspnet_family.py --sbg (upstream GraspNet_MSCQ on
random weights in the official layout, numpy stand-ins for its CUDA ops).
"""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from grare_sim.detectors import upstream_weights as W

from grare_sim.detectors import upstream_weights as UW
from grare_sim.errors import CheckpointError, DetectorError
from grare_sim.nets.sbg import SBG, pred_decode

FIX = Path(__file__).parent / "fixtures" / "sbg"
LAYOUT = {k: tuple(v) for k, v in json.loads((FIX / "layout.json").read_text()).items()}
META = json.loads((FIX / "meta.json").read_text())
ATOL = 1e-5


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _parity_state() -> dict:
    state = UW.random_state_dict(LAYOUT, META["weight_seed"])
    state["view_estimator.vpmodule.conv3.bias"][1] -= META["objectness_bias_shift"]
    return state


def _slices(ep, keep):
    out = {"sa1_inds": ep["sa1_inds"][0], "fp2_inds": ep["fp2_inds"][0]}
    out["sa1_features"] = ep["sa1_features"][0, :, :keep]
    for i, crop in enumerate(ep["crop_features"], start=1):
        out[f"crop{i}_features"] = crop[0, :64, :keep]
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
    assert {k: tuple(v.shape) for k, v in SBG().state_dict().items()} == LAYOUT


@pytest.mark.parametrize("frame", [0, 1])
def test_every_stage_matches_upstream(frame):
    rec = np.load(FIX / f"frame{frame}.npz")
    net = W.load_into(SBG(), _parity_state()).eval()
    with torch.no_grad():
        ep = net(torch.from_numpy(rec["point_clouds"])[None])
        grasps = pred_decode(ep)[0].numpy()
    for name, got in _slices(ep, META["keep"]).items():
        want = rec[name]
        assert got.shape == want.shape, name
        if want.dtype.kind in "iu":
            assert np.array_equal(got, want), name
        else:
            assert np.abs(got - want).max() <= ATOL, (name, np.abs(got - want).max())
    assert grasps.shape == rec["grasps"].shape and 0 < len(grasps) < 1024
    assert np.abs(grasps - rec["grasps"]).max() <= ATOL


def _write(path, state):
    torch.save({"epoch": 1, "model_state_dict": state}, path)
    return str(path)


def test_loader_round_trip_and_strictness(tmp_path):
    from grare_sim.detectors.sbg import SBGDetector

    state = UW.random_state_dict(LAYOUT, 4)
    det = SBGDetector(checkpoint=_write(tmp_path / "checkpoint-rs.tar", state))
    got = det.net.state_dict()
    assert set(got) == set(state) and all(torch.equal(got[k], state[k]) for k in state)
    bad = dict(state)
    bad["grasp_generator.gate_fusion.0.weight"] = torch.zeros(256, 128, 1)
    with pytest.raises(CheckpointError, match="shape mismatches: grasp_generator.gate_fusion.0.weight"):
        SBGDetector(checkpoint=_write(tmp_path / "bad.tar", bad))


def test_missing_weights_name_the_file_and_the_page(tmp_path, monkeypatch):
    from grare_sim.detectors.base import make_detector

    monkeypatch.setenv("GRARE_SIM_CACHE", str(tmp_path))
    with pytest.raises(DetectorError) as e:
        make_detector("sbg")
    msg = str(e.value)
    assert "checkpoint-rs.tar" in msg and "Scale-Balanced-Grasp" in msg and "\n" not in msg
    assert str(tmp_path / "weights" / "sbg" / "checkpoint-rs.tar") in msg


def test_detector_and_eval_end_to_end(tmp_path, monkeypatch):
    from grare_sim import cli
    from grare_sim.detectors.base import detect_checked, make_detector, synthetic_tabletop_frame
    from grare_sim.paths import cache_dir

    real = cache_dir()
    cache = tmp_path / "cache"
    (cache / "weights" / "sbg").mkdir(parents=True)
    for entry in real.iterdir():
        if entry.name != "weights":
            (cache / entry.name).symlink_to(entry)
    _write(cache / "weights" / "sbg" / "checkpoint-rs.tar", _parity_state())
    monkeypatch.setenv("GRARE_SIM_CACHE", str(cache))
    frame = synthetic_tabletop_frame(width=320, height=240, fx=308.0, fy=308.0)
    cands, rejected, _ = detect_checked(make_detector("sbg", max_candidates=40), frame)
    assert 0 < len(cands) <= 40 and not rejected and cands.widths.max() <= 0.085
    assert list(cands.detector_rank) == list(range(len(cands)))
    assert cli.main(["eval", "--detector", "sbg", "--suite", "smoke", "--frames", "1", "--orders", "detector",
                     "--labels", "pad", "--max-candidates", "40", "--json", str(tmp_path / "e.json"), "--quiet"]) == 0
    assert json.loads((tmp_path / "e.json").read_text())["suites"][0]["frames"] == 1
