"""The own mask provider (grare_sim.perception): blind to the truth, accurate on a simple scene, same interface."""

import dataclasses

import numpy as np
import pytest

from grare_sim.errors import ConfigError
from grare_sim.perception import MASK_PROVIDERS, make_mask_provider
from grare_sim.perception.segmenter import GeometricMaskProvider, GeometricSegmenter, SegmenterParams
from grare_sim.rerank.config import GraReConfig
from grare_sim.geometry.pointcloud import project_points, voxel_grid
from grare_sim.rerank.inputs import FrameInputs, prepare_frame
from grare_sim.perception.masks import MaskProvider, SegmentationMaskProvider, mask_area_ok

# Smoke scene 1 (three objects apart on the floor): measured mean prompt IoU 0.97, lowest
# object 0.95 (seed 0, depth noise on); the thresholds leave a margin for other renderers.
MIN_MEAN_IOU = 0.85
MIN_OBJECT_IOU = 0.75


@pytest.fixture(scope="module")
def smoke():
    from grare_sim.detectors import make_detector
    from grare_sim.labelled_frames import FrameSource

    src = FrameSource("smoke", 0, make_detector("antipodal"), depth_noise=True)
    try:
        lf = src.get(1, 0)
    finally:
        src.close()
    cfg = GraReConfig()
    frame, cands = lf.frame, lf.candidates
    points, rc = frame.point_cloud(stride=cfg.cloud_stride, max_depth=cfg.max_depth)
    scene, first, _ = voxel_grid(points, cfg.voxel_size)
    uv, ok = project_points(cands.translations, frame.intrinsics, frame.depth.shape)
    assert ok.sum() > 50
    return {"frame": frame, "cands": cands, "cfg": cfg, "uv": uv[ok], "centers": cands.translations[ok],
            "cloud": (scene, rc[first])}


def _assign(frame, s, provider=None):
    provider = provider or GeometricMaskProvider(s["cfg"])
    return provider.assign(frame, s["uv"], s["centers"], cloud=s["cloud"])


class _Trap:
    """A segmentation that fails any read (as an array, by index, by attribute)."""

    def __array__(self, *a, **k):
        raise AssertionError("the own provider read frame.segmentation")

    def __getitem__(self, key):
        raise AssertionError("the own provider read frame.segmentation")

    def __getattr__(self, name):
        raise AssertionError(f"the own provider read frame.segmentation.{name}")


def test_never_reads_the_segmentation(smoke):
    frame = smoke["frame"]
    ref_masks, ref_index = _assign(frame, smoke)
    garbage = np.random.default_rng(0).integers(-1, 5, frame.depth.shape).astype(np.int32)
    for poison in (None, garbage, _Trap()):
        masks, index = _assign(dataclasses.replace(frame, segmentation=poison), smoke)
        np.testing.assert_array_equal(index, ref_index)
        assert len(masks) == len(ref_masks)
        for a, b in zip(masks, ref_masks):
            np.testing.assert_array_equal(a, b)
    # ... and the whole feature step runs on a frame without one.
    inputs = prepare_frame(dataclasses.replace(frame, segmentation=_Trap()), smoke["cands"], smoke["cfg"],
                           GeometricMaskProvider(smoke["cfg"]))
    assert isinstance(inputs, FrameInputs) and np.any(inputs.object_index >= 0)


def test_masks_cover_the_prompted_objects(smoke):
    frame = smoke["frame"]
    seg = np.asarray(frame.segmentation)
    masks, index = _assign(dataclasses.replace(frame, segmentation=None), smoke)
    uv = np.rint(smoke["uv"]).astype(int)
    truth_id = seg[uv[:, 1], uv[:, 0]]
    on_object = truth_id >= 0
    assert on_object.sum() > 50
    # Every prompt on an object gets a non-empty mask that contains its own pixel.
    assert np.all(index[on_object] >= 0)
    for k in np.flatnonzero(on_object):
        m = masks[index[k]]
        assert m.any() and m[uv[k, 1], uv[k, 0]]
    ious, per_object = [], {}
    for k in np.flatnonzero(on_object):
        t = seg == truth_id[k]
        m = masks[index[k]]
        iou = np.count_nonzero(m & t) / np.count_nonzero(m | t)
        ious.append(iou)
        per_object.setdefault(int(truth_id[k]), []).append(iou)
    assert np.mean(ious) >= MIN_MEAN_IOU, np.mean(ious)
    assert len(per_object) == len(np.unique(seg[seg >= 0]))  # every object was prompted
    assert min(np.mean(v) for v in per_object.values()) >= MIN_OBJECT_IOU, per_object


def test_deterministic(smoke):
    a_masks, a_index = _assign(smoke["frame"], smoke)
    b_masks, b_index = _assign(dataclasses.replace(smoke["frame"]), smoke, GeometricMaskProvider(smoke["cfg"]))
    np.testing.assert_array_equal(a_index, b_index)
    assert all(np.array_equal(a, b) for a, b in zip(a_masks, b_masks)) and len(a_masks) == len(b_masks)
    seg = GeometricSegmenter()
    np.testing.assert_array_equal(seg.segment(smoke["frame"]), GeometricSegmenter().segment(smoke["frame"]))


def test_output_matches_the_interface(smoke):
    frame, cfg = smoke["frame"], smoke["cfg"]
    own = GeometricMaskProvider(cfg)
    assert isinstance(own, MaskProvider)
    masks, index = _assign(frame, smoke, own)
    t_masks, t_index = _assign(frame, smoke, SegmentationMaskProvider(cfg))
    assert type(masks) is type(t_masks) and index.dtype == t_index.dtype == np.int64
    assert index.shape == t_index.shape == (len(smoke["uv"]),)
    assert index.min() >= -1 and index.max() < len(masks)
    assert set(np.unique(index[index >= 0])) == set(range(len(masks)))  # every mask is used
    for m in masks:
        assert m.dtype == bool and m.shape == frame.depth.shape and mask_area_ok(m, cfg)
    hashes = {m.tobytes() for m in masks}
    assert len(hashes) == len(masks)  # distinct
    # The one-prompt call agrees with the batched one.
    k = int(np.flatnonzero(index >= 0)[0])
    single = own(frame, smoke["uv"][k], smoke["centers"][k])
    np.testing.assert_array_equal(single, masks[index[k]])
    assert own(frame, (-10.0, -10.0)) is None  # outside the image: nothing to back-project


def test_empty_prompt_set_and_bad_input(smoke):
    own = GeometricMaskProvider(smoke["cfg"])
    masks, index = own.assign(smoke["frame"], np.zeros((0, 2)), np.zeros((0, 3)))
    assert masks == [] and index.shape == (0,) and index.dtype == np.int64
    with pytest.raises(ConfigError, match="one centre per prompt"):
        own.assign(smoke["frame"], np.zeros((2, 2)), np.zeros((3, 3)))
    with pytest.raises(ConfigError, match="scale must be an integer >= 1"):
        SegmenterParams(scale=0)
    flat = dataclasses.replace(smoke["frame"], depth=smoke["frame"].depth.reshape(-1))
    with pytest.raises(ConfigError, match="depth image"):
        GeometricMaskProvider().assign(flat, smoke["uv"], smoke["centers"])


def test_empty_tray_gives_no_masks(smoke):
    """The objects' pixels moved onto the tray floor (their colours stay): nothing to segment."""
    from grare_sim.sim.cell import GRASP_BIN

    frame = smoke["frame"]
    seg = np.asarray(frame.segmentation)
    h, w = frame.depth.shape
    kk, T = frame.intrinsics, frame.T_world_cam
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    rays = np.stack([(cols - kk[0, 2]) / kk[0, 0], (rows - kk[1, 2]) / kk[1, 1], np.ones((h, w))], -1)
    floor_depth = (GRASP_BIN[4] - T[2, 3]) / (rays @ T[2, :3])  # ray hits the floor plane
    depth = frame.depth.copy()
    depth[seg >= 0] = floor_depth[seg >= 0]
    masks, index = _assign(dataclasses.replace(frame, depth=depth, segmentation=None), smoke)
    assert masks == [] and np.all(index == -1)


def test_registry():
    assert set(MASK_PROVIDERS) == {"own", "truth"}
    assert isinstance(make_mask_provider("own"), GeometricMaskProvider)
    assert isinstance(make_mask_provider("truth"), SegmentationMaskProvider)
    with pytest.raises(ConfigError, match="unknown mask provider 'sam'; valid choices: own, truth"):
        make_mask_provider("sam")


def test_masks_option_defaults_to_own():
    from grare_sim.cli import build_parser

    p = build_parser()
    for cmd in ("eval", "bench"):
        assert p.parse_args([cmd]).masks == "own"
        assert p.parse_args([cmd, "--masks", "truth"]).masks == "truth"
        with pytest.raises(SystemExit):
            p.parse_args([cmd, "--masks", "sam"])


def test_grare_order_takes_the_provider_by_name():
    from grare_sim.orders import make_order

    own = make_order("grare")
    assert isinstance(own.mask_provider, GeometricMaskProvider) and own.masks == "own"  # the default
    assert not own.privileged
    truth = make_order("grare", masks="truth")
    assert isinstance(truth.mask_provider, SegmentationMaskProvider) and truth.privileged
    with pytest.raises(ConfigError, match="unknown mask provider 'sam'; valid choices: own, truth"):
        make_order("grare", masks="sam")
