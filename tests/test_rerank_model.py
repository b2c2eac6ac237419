"""Tests of grare_sim.rerank: config, features, model, loss and score fusion (CPU, fast)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from grare_sim.errors import CheckpointError, ConfigError
from grare_sim.rerank import (
    GraReConfig, GraReModel, build_features, build_features_from_points,
    collate_features, count_parameters, features_from_inputs, fuse_scores, grare_loss, prepare_frame,
    quality_targets, rerank_order, zscore,
)
from grare_sim.geometry import pointcloud as P
from grare_sim.perception.masks import SegmentationMaskProvider
from grare_sim.rerank import batching as B
from grare_sim.rerank import features as F
from grare_sim.rerank import inputs as I
from grare_sim.rerank.loss import permute_targets, targets_from_labels
from grare_sim.rerank.model import PAPER_PARAMETERS, concat_hidden_width
from grare_sim.types import GraspCandidates, GraspLabels, RGBDFrame, rank_of

torch.set_num_threads(1)


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------
def _random_rotations(rng, k):
    q = rng.normal(size=(k, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], 1)


def _cands(rng, t, scores=None):
    k = len(t)
    return GraspCandidates(
        rotations=_random_rotations(rng, k), translations=t, widths=rng.uniform(0.02, 0.08, k),
        heights=np.full(k, 0.02), depths=np.full(k, 0.02),
        scores=rng.uniform(0, 1, k) if scores is None else scores)


K_INTR = np.array([[300.0, 0.0, 80.0], [0.0, 300.0, 60.0], [0.0, 0.0, 1.0]])


def _small_frame(boxes=((-0.03, -0.02, 0.02, 0.02, 0.04, 0),)):
    """160x120 frame: floor at 0.5 m plus top faces of boxes (x0, y0, x1, y1, height, id)."""
    h, w = 120, 160
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    dx, dy = (u - K_INTR[0, 2]) / K_INTR[0, 0], (v - K_INTR[1, 2]) / K_INTR[1, 1]
    depth = np.full((h, w), 0.5)
    seg = np.full((h, w), -1, np.int32)
    for x0, y0, x1, y1, hz, oid in boxes:
        z = 0.5 - hz
        hit = (dx * z >= x0) & (dx * z <= x1) & (dy * z >= y0) & (dy * z <= y1)
        depth[hit] = z
        seg[hit] = oid
    return RGBDFrame(rgb=np.zeros((h, w, 3), np.uint8), depth=depth.astype(np.float32), intrinsics=K_INTR.copy(),
                     T_world_cam=np.eye(4), segmentation=seg)


def _frame_cands(frame, k, seed=0):
    """K candidates near visible surface points, half of them on objects."""
    rng = np.random.default_rng(seed)
    pts, rc = frame.point_cloud()
    on = frame.segmentation[rc[:, 0], rc[:, 1]] >= 0
    pick = np.r_[rng.choice(np.flatnonzero(on), k // 2), rng.choice(np.flatnonzero(~on), k - k // 2)]
    return _cands(rng, pts[pick] + rng.normal(0, 0.003, (k, 3)))


@pytest.fixture(scope="module")
def frame_and_feats():
    frame = _small_frame()
    cands = _frame_cands(frame, 24)
    cfg = GraReConfig()
    return frame, cands, cfg, build_features(frame, cands, cfg)


# ---------------------------------------------------------------------------
# config
# ---------------------------------------------------------------------------
def test_config_roundtrip_and_validation():
    cfg = GraReConfig.variant("concat", n_object_classes=12)
    again = GraReConfig.from_dict(cfg.to_dict())
    assert again == cfg and again.fusion == "concat" and not again.use_object
    assert cfg.local_points == 512 and cfg.shell_slots()[-1] == (320, 512)
    with pytest.raises(ConfigError, match="valid choices"):
        GraReConfig(fusion="sum")
    with pytest.raises(ConfigError):
        GraReConfig(use_candidate=False, use_local=False, use_object=False)
    with pytest.raises(ConfigError, match="valid choices"):
        GraReConfig.variant("nope")
    with pytest.raises(CheckpointError):
        GraReConfig.from_dict({**cfg.to_dict(), "bogus": 1})
    assert GraReConfig().mu_worst > 1.2


# ---------------------------------------------------------------------------
# fusion
# ---------------------------------------------------------------------------
def test_fusion_hand_numbers():
    b, g = np.array([1.0, 2.0, 3.0]), np.array([3.0, 1.0, 2.0])
    r = np.sqrt(1.5)  # z-scores of (1, 2, 3): (-1, 0, 1) / sqrt(2/3)
    np.testing.assert_allclose(zscore(b), [-r, 0.0, r])
    np.testing.assert_allclose(fuse_scores(b, g, 0.5), [0.0, -r / 2, r / 2])
    np.testing.assert_allclose(fuse_scores(b, g, 1.0), [r, -r, 0.0])
    assert list(rerank_order(b, g, 1.0)) == [0, 2, 1]
    assert list(rerank_order(b, g, 0.5)) == [2, 0, 1]
    np.testing.assert_array_equal(zscore([4.0, 4.0, 4.0]), 0.0)  # std 0 -> zeros
    np.testing.assert_array_equal(fuse_scores([1.0, 1.0], [5.0, 5.0], 0.3), 0.0)
    with pytest.raises(ValueError):
        fuse_scores(b, g, 1.5)


def test_lambda_zero_reproduces_detector_order():
    rng = np.random.default_rng(3)
    for _ in range(20):
        k = int(rng.integers(1, 300))
        b = rng.integers(0, 7, k) * 0.1 + 1e3  # many ties, large offset
        g = rng.normal(size=k)
        cands = _cands(rng, rng.normal(size=(k, 3)), scores=b)
        order = rerank_order(b, g, 0.0)
        np.testing.assert_array_equal(order, np.argsort(-b, kind="stable"))
        np.testing.assert_array_equal(order, cands.detector_order())
        np.testing.assert_array_equal(np.argsort(order), rank_of(b))
    # quality is ignored at lam = 0, even if non-finite
    np.testing.assert_array_equal(rerank_order([0.2, 0.9], [np.nan, np.inf], 0.0), [1, 0])


# ---------------------------------------------------------------------------
# features
# ---------------------------------------------------------------------------
def test_shell_ids_for_known_distances():
    rng = np.random.default_rng(0)
    cfg = GraReConfig()
    t = np.array([[0.1, -0.05, 0.4]])
    rot = _random_rotations(rng, 1)
    dist_mm = np.array([2.0, 4.99, 5.01, 7.0, 14.0, 20.0, 26.0, 39.99, 40.01, 45.0])
    dirs = rng.normal(size=(len(dist_mm), 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    pts = t + dirs * dist_mm[:, None] / 1000.0
    out = F.local_shells(pts, rot, t, cfg)
    np.testing.assert_array_equal(out["counts"][0], [2, 3, 1, 2])  # [0,5) [5,15) [15,25) [25,40); 40, 45 out
    slots = cfg.shell_slots()
    for j, n in enumerate([2, 3, 1, 2]):
        a, b = slots[j]
        assert out["valid"][0, a:a + n].all() and not out["valid"][0, a + n:b].any()
        assert np.all(out["shell"][a:b] == j)
    got = out["points"][0][out["valid"][0]] * cfg.local_radius  # back to metres, grasp frame
    expect = (pts[:8] - t) @ rot[0]  # R^T (x - t)
    np.testing.assert_allclose(np.sort(np.linalg.norm(got, axis=1)), np.sort(dist_mm[:8] / 1000), atol=1e-6)
    for e in expect:  # every expected point appears
        assert np.min(np.linalg.norm(got - e, axis=1)) < 1e-6
    assert out["points"][0][~out["valid"][0]].max() == 0


def test_shell_fps_over_budget():
    rng = np.random.default_rng(1)
    cfg = GraReConfig()
    t = np.zeros((2, 3))
    d = rng.uniform(0.026, 0.039, 600)  # all in the outer shell (budget 192)
    dirs = rng.normal(size=(600, 3))
    pts = dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * d[:, None]
    rot = np.stack([np.eye(3), np.eye(3)])
    out = F.local_shells(pts, rot, t, cfg)
    a, b = cfg.shell_slots()[3]
    assert out["valid"][:, a:b].all() and out["valid"].sum() == 2 * 192
    chosen = out["points"][0, a:b] * cfg.local_radius
    dmin = np.min(np.linalg.norm(chosen[:, None] - pts[None], axis=2), axis=1)
    assert dmin.max() < 1e-6  # a subset of the inputs
    assert len(np.unique(np.round(chosen, 7), axis=0)) == 192
    np.testing.assert_allclose(np.linalg.norm(chosen[0]), d.min(), atol=1e-6)  # FPS starts nearest t
    # FPS spreads: its minimum pairwise spacing beats a random subset's
    pair = lambda x: np.min(np.linalg.norm(x[:, None] - x[None], axis=2) + np.eye(len(x)))  # noqa: E731
    assert pair(chosen) > pair(pts[rng.choice(600, 192, replace=False)])
    np.testing.assert_array_equal(out["points"][0], out["points"][1])  # identical candidates


def test_voxel_and_candidate_vector():
    pts = np.array([[0.001, 0.001, 0.001], [0.002, 0.003, 0.004], [0.02, 0.0, 0.0]])
    cent, first, inv = P.voxel_grid(pts, 0.008)
    assert len(cent) == 2 and inv[0] == inv[1] != inv[2]
    np.testing.assert_allclose(cent[inv[0]], pts[:2].mean(0))
    rng = np.random.default_rng(0)
    c = _cands(rng, rng.normal(size=(5, 3)), scores=np.array([1.0, 2.0, 3.0, 4.0, 5.0]))
    v = F.candidate_vectors(c, GraReConfig())
    assert v.shape == (5, 14) and v.dtype == np.float32
    np.testing.assert_allclose(v[:, :9], c.rotations.reshape(5, 9), atol=1e-6)
    np.testing.assert_allclose(v[:, 13], zscore(c.scores), atol=1e-6)
    np.testing.assert_allclose(F.candidate_vectors(c, GraReConfig(confidence_norm="raw"))[:, 13], c.scores)


def test_mask_provider_area_limits_and_vote():
    # box 0: tiny (rejected, < 200 px); box 1: medium (kept); box 2: > 40 % of the image (rejected)
    frame = _small_frame(boxes=((0.09, -0.08, 0.10, -0.07, 0.03, 0),
                                (0.04, 0.02, 0.08, 0.06, 0.03, 1),
                                (-0.14, -0.11, 0.03, 0.11, 0.01, 2)))
    seg = frame.segmentation
    areas = [int((seg == i).sum()) for i in range(3)]
    assert areas[0] < 200 and 200 <= areas[1] <= 0.4 * seg.size and areas[2] > 0.4 * seg.size
    prov = SegmentationMaskProvider(GraReConfig())
    centers = np.array([[0.095, -0.075, 0.47], [0.06, 0.04, 0.47], [-0.06, -0.05, 0.49], [0.11, 0.08, 0.5]])
    masks, index = prov.assign(frame, None, centers)
    assert index[0] == -1 and index[2] == -1 and index[3] == -1  # tiny, huge, background only
    assert index[1] >= 0 and np.array_equal(masks[index[1]], seg == 1)
    # single-prompt call back-projects the prompt pixel
    uv, _ = P.project_points(centers[1:2], frame.intrinsics, frame.depth.shape)
    m = prov(frame, uv[0])
    assert m is not None and np.array_equal(m, seg == 1)
    assert prov(frame, (0.0, 0.0)) is None
    # a generic callable provider goes through the same area limits
    cands = _cands(np.random.default_rng(0), centers)
    inputs = prepare_frame(frame, cands, GraReConfig(), mask_provider=lambda fr, px: fr.segmentation == 2)
    assert np.all(inputs.object_index == -1)
    inputs = prepare_frame(frame, cands, GraReConfig(), mask_provider=lambda fr, px: fr.segmentation == 1)
    assert len(inputs.object_points) == 1 and np.all(inputs.object_index[:3] == 0)


def test_build_features_shapes(frame_and_feats):
    frame, cands, cfg, feats = frame_and_feats
    k = len(cands)
    assert feats["candidate"].shape == (k, 14)
    assert feats["local_points"].shape == (k, 512, 3) and feats["local_points"].dtype == torch.float32
    assert feats["local_valid"].shape == (k, 512) and feats["local_valid"].dtype == torch.bool
    assert feats["local_shell"].shape == (k, 512)
    assert feats["local_valid"].sum(1).min() > 0
    assert float(feats["local_points"].norm(dim=-1).max()) <= 1.0 + 1e-5
    m = len(feats["object_patches"])
    assert m == 1 and feats["object_patches"].shape == (m, 32, 32, 3) and feats["object_centers"].shape == (m, 32, 3)
    idx = feats["object_index"]
    assert idx.shape == (k,) and int(idx.max()) < m and bool((idx >= 0).any()) and bool((idx < 0).any())
    assert float(feats["object_centers"].norm(dim=-1).max()) <= 1.0 + 1e-5
    # deterministic
    again = build_features(frame, cands, cfg)
    for key in feats:
        assert torch.equal(feats[key], again[key])
    # compact inputs round-trip
    inputs = prepare_frame(frame, cands, cfg)
    rebuilt = features_from_inputs(I.FrameInputs.from_arrays(inputs.to_arrays()), cands, cfg)
    assert torch.equal(rebuilt["local_points"], feats["local_points"])
    # collate shifts object rows
    batch = collate_features([feats, feats])
    assert batch["candidate"].shape == (2 * k, 14) and len(batch["object_patches"]) == 2 * m
    second = batch["object_index"][k:]
    assert torch.equal(second[idx >= 0], idx[idx >= 0] + m) and bool((second[idx < 0] == -1).all())
    # subsets keep the referenced objects only, and the full-set confidence z-scores
    rows = torch.nonzero(batch["object_index"] == m).flatten()  # the second frame's object
    rows = torch.cat([rows, torch.nonzero(batch["object_index"] < 0).flatten()[:2]])
    sub = B.subset_features(batch, rows)
    assert len(sub["object_patches"]) == 1 and sub["object_index"].tolist()[-2:] == [-1, -1]
    assert bool((sub["object_index"][:-2] == 0).all())
    assert torch.equal(sub["candidate"], batch["candidate"][rows])
    assert torch.equal(sub["object_patches"][0], batch["object_patches"][m])
    none = B.subset_features(feats, torch.nonzero(idx < 0).flatten())
    assert len(none["object_patches"]) == 0 and bool((none["object_index"] == -1).all())


def test_build_features_from_points_matches_frame(frame_and_feats):
    frame, cands, cfg, feats = frame_and_feats
    pts, rc = frame.point_cloud(stride=cfg.cloud_stride)
    ids = frame.segmentation[rc[:, 0], rc[:, 1]]
    f2 = build_features_from_points(pts, cands, cfg, point_object_ids=ids)
    assert torch.equal(f2["local_points"], feats["local_points"])
    assert torch.equal(f2["object_index"], feats["object_index"])
    torch.testing.assert_close(f2["object_patches"], feats["object_patches"])
    f3 = build_features_from_points(pts, cands, cfg, pixel_rc=rc, masks=[frame.segmentation == 0])
    assert torch.equal(f3["object_index"], feats["object_index"])


def test_object_patches_small_set():
    cfg = GraReConfig()
    rng = np.random.default_rng(0)
    raw = rng.normal(size=(20, 3)) * 0.01 + [0.0, 0.0, 0.4]
    sample, n = I.sample_object_points(raw, cfg)
    assert sample.shape == (512, 3) and n == 20
    patches, centers = F.object_patches(sample[None], cfg, np.array([n]))
    assert patches.shape == (1, 32, 32, 3) and np.isfinite(patches).all()
    # 20 distinct points: centres are 20 distinct points then repeats; patches hold real neighbours
    assert len(np.unique(np.round(centers[0], 6), axis=0)) == 20
    norm = (raw - raw.mean(0)) / np.linalg.norm(raw - raw.mean(0), axis=1).max()
    pts = (patches[0] + centers[0][:, None]).reshape(-1, 3)
    assert np.min(np.linalg.norm(pts[:, None] - norm[None], axis=2), axis=1).max() < 1e-5


# ---------------------------------------------------------------------------
# model
# ---------------------------------------------------------------------------
def _outputs_equal(a, b):
    for key in a:
        torch.testing.assert_close(a[key], b[key])


def test_model_shapes_and_masking(frame_and_feats):
    _, cands, cfg, feats = frame_and_feats
    torch.manual_seed(0)
    model = GraReModel(cfg).eval()
    with torch.no_grad():
        out = model(feats)
        k = len(cands)
        assert out["quality"].shape == (k,) and out["collision_logit"].shape == (k,)
        assert out["empty_logit"].shape == (k,) and out["object_logits"].shape == (k, cfg.n_object_classes)
        assert torch.equal(out["object_valid"], feats["object_index"] >= 0)
        # garbage in invalid slots changes nothing
        noisy = dict(feats)
        pts = feats["local_points"].clone()
        pts[~feats["local_valid"]] = torch.randn(int((~feats["local_valid"]).sum()), 3) * 5
        noisy["local_points"] = pts
        _outputs_equal(out, model(noisy))
        # order within a shell does not matter
        perm = dict(feats)
        a, b = cfg.shell_slots()[3]
        idx = torch.arange(512)
        idx[a:b] = a + torch.randperm(b - a)
        perm["local_points"], perm["local_valid"] = feats["local_points"][:, idx], feats["local_valid"][:, idx]
        _outputs_equal(out, model(perm))
        # each candidate is scored independently of the others
        sub = {key: v[:5] if key not in ("object_patches", "object_centers") else v for key, v in feats.items()}
        torch.testing.assert_close(model(sub)["quality"], out["quality"][:5])


def test_all_empty_shells_are_finite(frame_and_feats):
    _, _, cfg, feats = frame_and_feats
    torch.manual_seed(0)
    model = GraReModel(cfg)
    empty = dict(feats)
    empty["local_valid"] = torch.zeros_like(feats["local_valid"])
    half = feats["local_valid"].clone()
    half[::2] = False
    for valid in (empty["local_valid"], half):
        f = dict(feats, local_valid=valid)
        out = model(f)
        for v in out.values():
            assert torch.isfinite(v.float()).all()
        targets = {"mu": torch.full((len(valid),), 0.4), "collision": torch.zeros(len(valid), dtype=torch.bool),
                   "empty": torch.ones(len(valid), dtype=torch.bool),
                   "object_class": torch.zeros(len(valid), dtype=torch.long)}
        total, _ = grare_loss(out, targets, cfg)
        model.zero_grad()
        total.backward()
        assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
    # no object at all, no local point at all
    f = dict(empty, object_index=torch.full_like(feats["object_index"], -1),
             object_patches=feats["object_patches"][:0], object_centers=feats["object_centers"][:0])
    assert torch.isfinite(model.eval()(f)["quality"]).all()


def test_empty_candidate_set(frame_and_feats):
    frame, _, cfg, _ = frame_and_feats
    feats = build_features(frame, GraspCandidates.empty(), cfg)
    assert feats["local_points"].shape == (0, 512, 3) and feats["candidate"].shape == (0, 14)
    model = GraReModel(cfg)
    out = model(feats)
    assert out["quality"].shape == (0,) and out["object_logits"].shape == (0, cfg.n_object_classes)
    assert model.predict(feats).shape == (0,)
    assert len(rerank_order([], [], 1.0)) == 0


def test_determinism_under_manual_seed(frame_and_feats):
    _, _, cfg, feats = frame_and_feats
    torch.manual_seed(7)
    a = GraReModel(cfg)
    torch.manual_seed(7)
    b = GraReModel(cfg)
    for (na, pa), (nb, pb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert na == nb and torch.equal(pa, pb)
    torch.manual_seed(1)
    qa = a.train()(feats)["quality"]
    torch.manual_seed(1)
    qb = b.train()(feats)["quality"]
    assert torch.equal(qa, qb)
    np.testing.assert_array_equal(a.predict(feats), b.predict(feats))


def test_parameter_counts_match_paper():
    counts = {}
    for name in ("full", "no_candidate", "no_local", "no_object", "concat", "no_aux"):
        counts[name] = count_parameters(GraReModel(GraReConfig.variant(name)))
    print("\nGraRe trainable parameters:", {k: f"{v:,}" for k, v in counts.items()})
    for name, ref in PAPER_PARAMETERS.items():
        assert abs(counts[name] - ref) <= 0.15 * ref, (name, counts[name], ref)
    # concat fusion is capacity-matched to the transformer variant with the same branches
    assert abs(counts["concat"] - counts["no_object"]) <= 0.01 * counts["no_object"]
    assert concat_hidden_width(GraReConfig.variant("concat")) > 128


@pytest.mark.parametrize("name", GraReConfig.VARIANTS)
def test_variants_run(name, frame_and_feats):
    _, cands, _, _ = frame_and_feats
    frame = frame_and_feats[0]
    cfg = GraReConfig.variant(name)
    feats = build_features(frame, cands, cfg)
    torch.manual_seed(0)
    model = GraReModel(cfg)
    out = model(feats)
    assert out["quality"].shape == (len(cands),)
    assert ("collision_logit" in out) == cfg.aux_losses
    rng = np.random.default_rng(0)
    labels = GraspLabels(mu=np.where(rng.random(len(cands)) < 0.5, rng.choice([0.2, 0.6, 1.2], len(cands)), np.inf),
                         collision=rng.random(len(cands)) < 0.3, empty=rng.random(len(cands)) < 0.2,
                         object_id=rng.integers(-1, 3, len(cands)))
    total, parts = grare_loss(out, targets_from_labels(labels), cfg)
    assert torch.isfinite(total) and set(parts) >= {"quality", "total"}
    total.backward()


def test_checkpoint_roundtrip(frame_and_feats):
    _, _, _, feats = frame_and_feats
    cfg = GraReConfig(n_object_classes=10)
    torch.manual_seed(0)
    model = GraReModel(cfg)
    again = GraReModel.from_checkpoint_dict(model.checkpoint_dict(epoch=3))
    np.testing.assert_array_equal(model.predict(feats), again.predict(feats))
    with pytest.raises(CheckpointError):
        GraReModel.from_checkpoint_dict({"format": "other"})
    bad = model.checkpoint_dict()
    bad["config"] = GraReConfig(n_object_classes=11).to_dict()
    with pytest.raises(CheckpointError):
        GraReModel.from_checkpoint_dict(bad)


# ---------------------------------------------------------------------------
# loss and a tiny training loop
# ---------------------------------------------------------------------------
def test_quality_targets_and_loss_parts():
    cfg = GraReConfig()
    mu = torch.tensor([0.2, 0.4, 1.2, float("inf"), -1.0])
    torch.testing.assert_close(quality_targets(mu, cfg), torch.tensor([0.2, 0.0, -0.8, 0.4 - 1.6, 0.4 - 1.6]))
    torch.testing.assert_close(quality_targets(mu, GraReConfig(target="binary")),
                               torch.tensor([1.0, 1.0, 0.0, 0.0, 0.0]))
    out = {"quality": torch.zeros(5), "collision_logit": torch.zeros(5), "empty_logit": torch.zeros(5),
           "object_logits": torch.zeros(5, 4), "object_valid": torch.tensor([True, True, True, False, True])}
    tg = {"mu": mu, "collision": torch.zeros(5, dtype=torch.bool), "empty": torch.ones(5, dtype=torch.bool),
          "object_class": torch.tensor([0, 1, -1, 2, 3])}
    total, parts = grare_loss(out, tg, GraReConfig(n_object_classes=4))
    g = quality_targets(mu, cfg)
    l_q = torch.nn.functional.smooth_l1_loss(torch.zeros(5), g)
    ln2, ln4 = float(np.log(2)), float(np.log(4))
    assert parts["quality"] == pytest.approx(float(l_q), rel=1e-6)
    assert parts["collision"] == pytest.approx(ln2, rel=1e-6) and parts["object"] == pytest.approx(ln4, rel=1e-6)
    assert float(total) == pytest.approx(float(l_q) + 0.10 * ln2 + 0.05 * ln2 + 0.05 * ln4, rel=1e-6)
    total_b, parts_b = grare_loss(out, tg, GraReConfig(target="binary", aux_losses=False))
    assert set(parts_b) == {"quality", "total"} and parts_b["quality"] == pytest.approx(ln2, rel=1e-6)
    mu_np = np.arange(10.0)
    perm = permute_targets(mu_np, seed=7)
    assert sorted(perm) == sorted(mu_np) and not np.array_equal(perm, mu_np)
    np.testing.assert_array_equal(perm, permute_targets(mu_np, seed=7))


def test_tiny_training_loop_decreases_loss():
    """Synthetic task: mu depends on the local geometry (a plane's offset) and on the width."""
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    cfg = GraReConfig(use_object=False, n_object_classes=2)
    k = 64
    offsets = rng.uniform(-0.03, 0.03, k)  # plane z = offset in the grasp frame
    grid = np.stack(np.meshgrid(np.linspace(-0.035, 0.035, 9), np.linspace(-0.035, 0.035, 9)), -1).reshape(-1, 2)
    feats_list = []
    for i in range(k):
        pts = np.c_[grid, np.full(len(grid), offsets[i])]
        c = GraspCandidates(np.eye(3)[None], np.zeros((1, 3)), [0.05], [0.02], [0.02], [0.5])
        feats_list.append(features_from_inputs(
            I.FrameInputs(pts.astype(np.float32), np.zeros((0, 512, 3), np.float32), np.zeros(0, np.int64),
                          np.full(1, -1)), c, cfg))
    feats = collate_features(feats_list)
    mu = np.where(np.abs(offsets) < 0.012, 0.2 + 20 * np.abs(offsets), np.inf)
    targets = {"mu": torch.tensor(mu, dtype=torch.float32), "collision": torch.tensor(offsets > 0.02),
               "empty": torch.tensor(offsets < -0.02), "object_class": torch.zeros(k, dtype=torch.long)}
    model = GraReModel(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-4)
    losses = []
    for _ in range(150):
        total, _ = grare_loss(model(feats), targets, cfg)
        opt.zero_grad()
        total.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        losses.append(float(total.detach()))
    first, last = np.mean(losses[:10]), np.mean(losses[-10:])
    print(f"\ntiny training loop: loss {first:.4f} -> {last:.4f}")
    assert last < 0.3 * first
    q = model.predict(feats)
    assert np.corrcoef(q, quality_targets(mu, cfg).numpy())[0, 1] > 0.9
