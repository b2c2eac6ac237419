"""The common adapter of the upstream GraspNet-family detectors (grare_sim.detectors.upstream)."""

import numpy as np
import pytest
import torch

from grare_sim.detectors import upstream as U
from grare_sim.detectors import upstream_io as IO
from grare_sim.detectors import upstream_weights as W

from grare_sim.detectors import upstream_io as UI

from grare_sim.detectors import upstream_weights as UW
from grare_sim.detectors.base import synthetic_tabletop_frame
from grare_sim.errors import CheckpointError, ConfigError, DetectorError

WEIGHTS = W.PublishedWeights("gn", {"realsense": "checkpoint-rs.tar", "kinect": "checkpoint-kn.tar"},
                             "https://github.com/graspnet/graspnet-baseline")


def _row(score, width, t, R=np.eye(3), depth=0.02):
    return np.r_[score, width, 0.02, depth, R.reshape(9), t, -1.0]


def test_missing_weights_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("GRARE_SIM_CACHE", str(tmp_path))
    with pytest.raises(DetectorError) as e:
        W.resolve_checkpoint(WEIGHTS)
    msg = str(e.value)
    assert "\n" not in msg and "checkpoint-rs.tar" in msg and "graspnet-baseline" in msg
    assert str(tmp_path / "weights" / "gn" / "checkpoint-rs.tar") in msg and "checkpoint=PATH" in msg
    with pytest.raises(DetectorError, match="checkpoint-kn.tar"):
        W.resolve_checkpoint(WEIGHTS, variant="kinect")
    with pytest.raises(DetectorError, match="does not exist"):
        W.resolve_checkpoint(WEIGHTS, checkpoint=tmp_path / "nope.tar")
    with pytest.raises(ConfigError, match="kinect, realsense"):
        W.resolve_checkpoint(WEIGHTS, variant="zed")
    (tmp_path / "weights" / "gn").mkdir(parents=True)
    (tmp_path / "weights" / "gn" / "checkpoint-rs.tar").write_bytes(b"x")
    assert W.resolve_checkpoint(WEIGHTS) == tmp_path / "weights" / "gn" / "checkpoint-rs.tar"


def test_load_published_and_strict_conversion(tmp_path):
    model = torch.nn.Sequential(torch.nn.Conv1d(3, 4, 1), torch.nn.BatchNorm1d(4))
    src = {"module.conv.weight": torch.randn(4, 3), "module.conv.bias": torch.randn(4)}
    src.update({f"module.bn.{k}": v.clone() + 1 for k, v in model[1].state_dict().items()})
    path = tmp_path / "c.tar"
    torch.save({"epoch": 3, "model_state_dict": src}, path)
    state = W.load_published(path)
    assert set(state) == {k[7:] for k in src}
    rename = lambda k: k.replace("conv.", "0.").replace("bn.", "1.")  # noqa: E731
    relayout = lambda name, t, shape: t.reshape(shape)  # noqa: E731
    W.load_into(model, state, rename, relayout)
    assert torch.equal(model[0].weight[:, :, 0], src["module.conv.weight"])
    assert torch.equal(model[1].running_var, src["module.bn.running_var"])
    # one clear error, listing the offenders of each kind
    bad = dict(state)
    bad["extra.weight"] = torch.zeros(1)
    del bad["bn.running_mean"]
    with pytest.raises(CheckpointError) as e:
        W.load_into(model, bad, rename, relayout)
    msg = str(e.value)
    assert "1 unused source tensors: extra.weight" in msg and "1 unfilled targets: 1.running_mean" in msg
    with pytest.raises(CheckpointError, match="shape mismatches: conv.weight"):
        W.load_into(model, state, rename)  # no relayout: (4, 3) vs (4, 3, 1)
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a torch checkpoint"):
        W.load_published(path)


def test_grasp_array_mapping_nms_and_rank():
    rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 deg apart from eye
    arr = np.stack([
        _row(0.5, 0.09, [0.0, 0.0, 0.5]),          # widest: clipped to 85 mm
        _row(0.9, 0.04, [0.01, 0.0, 0.5]),         # best; suppresses row 0 (1 cm, same rotation)
        _row(0.7, 0.05, [0.01, 0.0, 0.5], R=rz),   # same place, 90 deg: kept
        _row(0.8, 0.06, [0.2, 0.0, 0.5], depth=0.03),
        _row(np.nan, 0.05, [0.3, 0.0, 0.5]),       # no score: dropped
    ])
    c = IO.candidates_from_grasp_array(arr, 10)
    assert np.allclose(c.scores, [0.9, 0.8, 0.7]) and list(c.detector_rank) == [0, 1, 2]
    assert np.allclose(c.depths, [0.02, 0.03, 0.02]) and np.allclose(c.rotations[2], rz)
    assert np.allclose(c.tcp_positions()[1], [0.2 + 0.03, 0.0, 0.5])  # fingertips at t + depth * approach
    c = IO.candidates_from_grasp_array(arr, 2, nms=False)
    assert np.allclose(c.scores, [0.9, 0.8])
    c = IO.candidates_from_grasp_array(arr[[0]], 5)
    assert np.isclose(c.widths[0], 0.085)
    assert len(IO.candidates_from_grasp_array(np.zeros((0, 17)))) == 0
    with pytest.raises(DetectorError, match=r"\(K, 17\)"):
        IO.candidates_from_grasp_array(np.zeros((3, 16)))


def test_input_cloud_crop_count_and_seed():
    frame = synthetic_tabletop_frame(width=160, height=120, fx=154.0, fy=154.0)
    a = UI.upstream_cloud(frame, IO.sampling_rng(1, frame), 5000)
    b = UI.upstream_cloud(frame, IO.sampling_rng(1, frame), 5000)
    c = UI.upstream_cloud(frame, IO.sampling_rng(2, frame), 5000)
    assert a.shape == (5000, 3) and a.dtype == np.float32
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    full = IO.crop_cloud(frame)
    big = UI.upstream_cloud(frame, IO.sampling_rng(1, frame), len(full) + 100)  # all points + 100 repeats
    assert np.allclose(big[: len(full)], full) and len(np.unique(big, axis=0)) == len(full)
    T = frame.T_world_cam
    frame.meta["workspace"] = (np.array([-0.05, -0.05, -0.01]), np.array([0.05, 0.05, 0.2]))
    crop = IO.crop_cloud(frame)
    w = crop @ T[:3, :3].T + T[:3, 3]
    assert 0 < len(crop) < len(full) and np.all(np.abs(w[:, :2]) <= 0.05 + 1e-9)
    frame.meta["workspace"] = (np.array([5.0, 5.0, 5.0]), np.array([6.0, 6.0, 6.0]))
    assert UI.upstream_cloud(frame, IO.sampling_rng(1, frame), 100) is None
    assert np.array_equal(UI.voxel_coords(np.array([[0.012, -0.001, 0.0]]), 0.005), [[2, -1, 0]])


def test_random_state_dict_is_seeded_and_scaled():
    layout = {"a.conv.weight": (8, 4, 1, 1), "a.bn.weight": (8,), "a.bn.bias": (8,), "a.bn.running_mean": (8,),
              "a.bn.running_var": (8,), "a.bn.num_batches_tracked": ()}
    s1, s2, s3 = UW.random_state_dict(layout, 0), UW.random_state_dict(layout, 0), UW.random_state_dict(layout, 1)
    assert all(torch.equal(s1[k], s2[k]) for k in layout) and not torch.equal(s1["a.conv.weight"], s3["a.conv.weight"])
    assert {k: tuple(v.shape) for k, v in s1.items()} == layout
    assert (s1["a.bn.running_var"] >= 0.5).all() and s1["a.bn.num_batches_tracked"].dtype == torch.int64


def test_collision_mask_counts_points_in_the_fingers_not_between_them():
    # one grasp at the origin, approach +x, width 4 cm, depth 2 cm: fingers at |y| in (2, 3) cm, x in (-4, 2) cm
    g = _row(1.0, 0.04, [0.0, 0.0, 0.0])[None]
    between = np.array([[0.0, 0.0, 0.0], [0.01, 0.005, 0.0]])
    in_finger = np.array([[0.0, 0.025, 0.0]])
    assert not IO.collision_mask(between, g)[0]
    assert IO.collision_mask(np.vstack([between, in_finger]), g)[0]  # 1 point / 96 voxels of parts > 0.01
    behind = np.array([[-0.08, 0.0, 0.0]])  # on the approach path (5 cm behind the 1 cm bottom)
    assert IO.collision_mask(behind, g)[0] and not IO.collision_mask(behind, g, approach_dist=0.01)[0]
    assert len(IO.collision_mask(between, np.zeros((0, 17)))) == 0
    with pytest.raises(ConfigError, match="collision_thresh"):
        U.UpstreamDetector(collision_thresh=-1)
