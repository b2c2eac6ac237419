"""Tests of the GraRe training pipeline: shards, resume, scene split, training, checkpoints, CLI (CPU, fast).

No scene is rendered: frames are synthetic depth images (a floor and a few boxes) with synthetic
candidates and labels, produced by :class:`FakeSource` in place of a FrameSource.
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
import pytest
import torch

from grare_sim.errors import CheckpointError, ConfigError
from grare_sim.labelled_frames import LabelledFrame
from grare_sim.rerank import dataset as D
from grare_sim.rerank import shards as S
from grare_sim.rerank.checkpoint import (
    FORMAT_VERSION, checkpoint_meta, default_checkpoint, load_checkpoint, save_checkpoint, write_model_card,
)
from grare_sim.rerank.config import GraReConfig
from grare_sim.rerank.features import build_features, features_from_inputs
from grare_sim.rerank.predict import predict_quality
from grare_sim.rerank.batching import make_batches
from grare_sim.rerank.recipes import RECIPES, TrainRecipe
from grare_sim.rerank.train import train
from grare_sim.types import GraspCandidates, GraspLabels, RGBDFrame

torch.set_num_threads(1)

K_INTR = np.array([[300.0, 0.0, 80.0], [0.0, 300.0, 60.0], [0.0, 0.0, 1.0]])
#: A tiny network (same feature settings as the default, so shards from GraReConfig() fit).
TINY = dict(feature_dim=32, candidate_hidden=32, point_mlp=(16, 16), local_hidden=32, fusion_hidden=32,
            object_dim=16, object_point_mlp=(8, 16), dropout=0.0)
TINY_RECIPE = TrainRecipe("tiny", max_epochs=5, patience=5, frames=8, batch_candidates=64, lr=3e-3)


def _rotations(rng, k):
    q = rng.normal(size=(k, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], 1)


def synthetic_frame(index: int, view: int, k: int = 24, seed: int = 0) -> LabelledFrame:
    """160x120 depth image (floor at 0.5 m + two boxes) with K labelled candidates.

    Labels are learnable: a candidate succeeds (finite mu growing with the jaw width) when it lies on
    a box, fails (inf) on the floor.
    """
    rng = np.random.default_rng([seed, index, view])
    h, w = 120, 160
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    dx, dy = (u - K_INTR[0, 2]) / K_INTR[0, 0], (v - K_INTR[1, 2]) / K_INTR[1, 1]
    depth = np.full((h, w), 0.5)
    seg = np.full((h, w), -1, np.int32)
    boxes = [(-0.06 + 0.01 * (index % 3), -0.03, -0.01, 0.03, 0.04, 0), (0.01, -0.04, 0.06, 0.0, 0.03, 1)]
    for x0, y0, x1, y1, hz, oid in boxes:
        z = 0.5 - hz
        hit = (dx * z >= x0) & (dx * z <= x1) & (dy * z >= y0) & (dy * z <= y1)
        depth[hit] = z
        seg[hit] = oid
    frame = RGBDFrame(rgb=np.zeros((h, w, 3), np.uint8), depth=depth.astype(np.float32), intrinsics=K_INTR.copy(),
                      T_world_cam=np.eye(4), segmentation=seg)
    pts, rc = frame.point_cloud()
    obj = seg[rc[:, 0], rc[:, 1]]
    pick = np.r_[rng.choice(np.flatnonzero(obj >= 0), k // 2), rng.choice(np.flatnonzero(obj < 0), k - k // 2)]
    widths = rng.uniform(0.02, 0.08, k)
    cands = GraspCandidates(rotations=_rotations(rng, k), translations=pts[pick] + rng.normal(0, 0.002, (k, 3)),
                            widths=widths, heights=np.full(k, 0.02), depths=np.full(k, 0.02),
                            scores=rng.uniform(0, 1, k))
    oid = obj[pick].astype(np.int64)
    mu = np.where(oid >= 0, 0.2 + 10.0 * (widths - 0.02), np.inf)
    labels = GraspLabels(mu=mu, collision=oid < 0, empty=np.zeros(k, bool), object_id=oid)
    return LabelledFrame("train", index, seed, view, "easy", frame, cands, labels, (np.zeros((0, 3)), np.zeros(0)),
                         np.array([3, 80], dtype=np.int64), {})


class FakeSource:
    """Stands in for FrameSource (same constructor arguments as the producer seam); records its calls."""

    calls: list = []

    def __init__(self, suite, seed, detector_name, detector_kwargs):
        self.seed = seed
        self.k = int(detector_kwargs.get("k", 24))

    def get(self, index, view):
        FakeSource.calls.append((index, view))
        if index == 999:
            raise RuntimeError("boom")
        return synthetic_frame(index, view, self.k, self.seed)

    def close(self):
        pass


def write_synthetic(out_dir, scenes=(1, 2, 3, 4, 5, 6, 7, 8), views=(0,), k=24, suite="train", seed=0):
    """Shards written by hand (shard_arrays + write_shard), no generate_dataset."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for i in scenes:
        for v in views:
            lf = synthetic_frame(i, v, k, seed)
            S.write_shard(out_dir / S.shard_name(suite, seed, i, v), D.shard_arrays(lf, "fake"))
    return out_dir


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return write_synthetic(tmp_path_factory.mktemp("shards"), scenes=range(1, 11), views=(0, 1))


@pytest.fixture(scope="module")
def trained(data_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("ckpt") / "grare-fake.pt"
    cfg = GraReConfig(**TINY)
    summary = train(data_dir, out, cfg=cfg, recipe=TINY_RECIPE, seed=7, progress=False)
    return out, cfg, summary


# ---------------------------------------------------------------------------
# shards and the dataset
# ---------------------------------------------------------------------------
def test_shard_content_roundtrip(tmp_path):
    lf = synthetic_frame(3, 1)
    arr = D.shard_arrays(lf, "fake")
    path = tmp_path / S.shard_name("train", 0, 3, 1)
    S.write_shard(path, arr)
    assert path.name == "train-s0-i3-v1.npz" and S.shard_ok(path)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    with np.load(path) as z:
        assert set(S.SHARD_KEYS) <= set(z.files)
        assert str(z["detector"]) == "fake" and int(z["scene_index"]) == 3 and int(z["view"]) == 1
        np.testing.assert_array_equal(z["grasps"], lf.candidates.to_graspnet_array())
        # object class from class_index[object_id], -1 where no object
        oid = lf.labels.object_id
        np.testing.assert_array_equal(z["object_class"], np.where(oid >= 0, lf.class_index[np.maximum(oid, 0)], -1))
    ds = S.ShardDataset(tmp_path)
    fr = ds.frames[0]
    cfg = GraReConfig()
    # The features rebuilt from the shard equal those built from the frame.
    a = features_from_inputs(fr.inputs, fr.cands, cfg)
    b = build_features(lf.frame, lf.candidates, cfg)
    assert set(a) == set(b)
    for key in a:
        torch.testing.assert_close(a[key], b[key])


def test_scene_split_keeps_scenes_together(tmp_path):
    write_synthetic(tmp_path, scenes=range(1, 21), views=(0, 1, 2), k=6)
    write_synthetic(tmp_path, scenes=range(1, 6), views=(0,), k=6, seed=3)  # same indices, other seed
    ds = S.ShardDataset(tmp_path)
    assert len(ds) == 65 and len(ds.scenes) == 25
    val_keys = {ds.frames[i].key for i in ds.val_idx}
    train_keys = {ds.frames[i].key for i in ds.train_idx}
    assert not val_keys & train_keys
    assert val_keys == ds.val_scenes and len(val_keys) == round(0.1 * 25)
    # every frame of a validation scene is on the validation side
    for i, f in enumerate(ds.frames):
        assert (i in ds.val_idx) == (f.key in ds.val_scenes)
    assert sorted(ds.val_idx + ds.train_idx) == list(range(len(ds)))
    # deterministic (split seed 7), and another seed gives another split
    assert S.scene_split(ds.scenes) == ds.val_scenes
    assert S.scene_split(ds.scenes, seed=8) != ds.val_scenes
    assert S.scene_split([("train", 1, 0)]) == set()


def test_dataset_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        S.ShardDataset(tmp_path / "nope")
    with pytest.raises(ConfigError, match="no shards"):
        S.ShardDataset(tmp_path)
    write_synthetic(tmp_path, scenes=(1,), k=4)
    (tmp_path / "train-s0-i2-v0.npz").write_bytes(b"garbage")
    with pytest.raises(ConfigError, match="train-s0-i2-v0.npz is unreadable"):
        S.ShardDataset(tmp_path)
    os.remove(tmp_path / "train-s0-i2-v0.npz")
    with pytest.raises(ConfigError, match="at least 2 scenes"):
        train(tmp_path, tmp_path / "x.pt", cfg=GraReConfig(**TINY), recipe=TINY_RECIPE, progress=False)
    (tmp_path / "manifest.json").write_text(json.dumps({"version": 1, "detector": "fake",
                                                         "feature_config": {"voxel_size_mm": 5.0}}))
    with pytest.raises(ConfigError, match="voxel_size_mm"):
        S.ShardDataset(tmp_path)


def test_generate_resume_skips_and_regenerates(tmp_path, capsys):
    FakeSource.calls.clear()
    out = tmp_path / "data"
    s = D.generate_dataset("fake", "train", 6, out, seed=0, workers=1, detector_kwargs={"k": 8},
                           progress=False, _producer=FakeSource)
    assert (s["written"], s["skipped"], s["failed"], s["candidates"]) == (6, 0, 0, 48)
    names = sorted(p.name for p in out.glob("*.npz"))
    assert names == sorted(S.shard_name("train", 0, i, 0) for i in range(1, 7))
    man = json.loads((out / "manifest.json").read_text())
    assert man["detector"] == "fake" and man["version"] == S.DATASET_VERSION
    assert man["runs"] == [{"suite": "train", "seed": 0, "frames": 6, "detector_kwargs": {"k": 8},
                            "complete": True, "shards": 6}]
    assert set(man["feature_config"]) == set(S.PREPARE_FIELDS)
    # crash damage: one shard deleted, one truncated, one replaced by garbage; a stale temp file
    os.remove(out / "train-s0-i2-v0.npz")
    p4 = out / "train-s0-i4-v0.npz"
    p4.write_bytes(p4.read_bytes()[: p4.stat().st_size // 2])
    (out / "train-s0-i5-v0.npz").write_bytes(os.urandom(3000))
    (out / ".train-s0-i6-v0.npz.123.tmp").write_bytes(b"partial")
    mtime1 = (out / "train-s0-i1-v0.npz").stat().st_mtime_ns
    FakeSource.calls.clear()
    s = D.generate_dataset("fake", "train", 6, out, seed=0, workers=1, detector_kwargs={"k": 8},
                           progress=True, _producer=FakeSource)
    assert sorted(FakeSource.calls) == [(2, 0), (4, 0), (5, 0)]
    assert (s["written"], s["skipped"], s["failed"]) == (3, 3, 0)
    assert (out / "train-s0-i1-v0.npz").stat().st_mtime_ns == mtime1  # good shards untouched
    assert all(S.shard_ok(p) for p in out.glob("*.npz"))
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert "6 frames" in line and "3 shards skipped" in line and "24 candidates" in line and " s" in line
    # more frames later: only the new ones are made; 400 train scenes -> views stay 0
    FakeSource.calls.clear()
    s = D.generate_dataset("fake", "train", 8, out, workers=1, detector_kwargs={"k": 8}, progress=False,
                           _producer=FakeSource)
    assert sorted(FakeSource.calls) == [(7, 0), (8, 0)] and s["skipped"] == 6
    assert len(S.ShardDataset(out)) == 8
    assert not list(out.glob("*.tmp"))  # the stale temp file was removed
    D.generate_dataset("fake", "train", 3, out, workers=1, detector_kwargs={"k": 8}, progress=False,
                       _producer=FakeSource)  # a smaller request keeps the manifest's larger run
    assert json.loads((out / "manifest.json").read_text())["runs"][0]["frames"] == 8
    with pytest.raises(S.DatasetError, match="detector arguments"):
        D.generate_dataset("fake", "train", 2, out, workers=1, detector_kwargs={"k": 9}, progress=False,
                           _producer=FakeSource)
    # another detector into the same directory is refused
    with pytest.raises(S.DatasetError, match="use another --out"):
        D.generate_dataset("other", "train", 2, out, workers=1, progress=False, _producer=FakeSource)


def test_generate_reports_failures_and_bad_input(tmp_path):
    class Failing(FakeSource):
        def get(self, index, view):
            if index == 2:
                raise RuntimeError("render failed")
            return super().get(index, view)

    s = D.generate_dataset("fake", "train", 3, tmp_path, workers=1, progress=False, _producer=Failing)
    assert s["failed"] == 1 and s["written"] == 2
    assert "train-s0-i2-v0.npz: RuntimeError: render failed" in s["errors"][0]
    assert json.loads((tmp_path / "manifest.json").read_text())["runs"][0]["complete"] is False
    with pytest.raises(ConfigError, match="valid choices"):
        D.generate_dataset("fake", "no-such-suite", 3, tmp_path, workers=1, progress=False, _producer=FakeSource)
    with pytest.raises(ConfigError, match="valid choices"):
        D.generate_dataset("no-such-detector", "train", 3, tmp_path, workers=1, progress=False)
    with pytest.raises(ConfigError, match="frames"):
        D.generate_dataset("fake", "train", 0, tmp_path, workers=1, progress=False, _producer=FakeSource)


def test_generate_with_spawned_workers(tmp_path):
    """Two spawn workers, each with its own source; the shards equal an in-process run's."""
    s = D.generate_dataset("fake", "train", 4, tmp_path / "par", workers=2, detector_kwargs={"k": 6},
                           progress=False, _producer=FakeSource)
    assert (s["written"], s["failed"]) == (4, 0), s["errors"]
    D.generate_dataset("fake", "train", 4, tmp_path / "seq", workers=1, detector_kwargs={"k": 6},
                       progress=False, _producer=FakeSource)
    for name in sorted(p.name for p in (tmp_path / "seq").glob("*.npz")):
        with np.load(tmp_path / "par" / name) as a, np.load(tmp_path / "seq" / name) as b:
            for key in S.SHARD_KEYS:
                np.testing.assert_array_equal(a[key], b[key])


# ---------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------
def test_make_batches_whole_frames():
    sizes = [300, 0, 1500, 900, 2048, 10]
    b = make_batches(sizes, 2048, [0, 1, 2, 3, 4, 5])
    assert b == [[0, 2, 3], [4], [5]]
    assert sorted(i for x in b for i in x) == [0, 2, 3, 4, 5]
    assert RECIPES["paper"].max_epochs == 40 and RECIPES["paper"].patience == 10
    assert RECIPES["paper"].batch_candidates == RECIPES["fast"].batch_candidates == 2048
    for r in RECIPES.values():
        assert (r.lr, r.weight_decay, r.grad_clip, r.sched_patience, r.sched_factor, r.min_lr) == \
            (2e-4, 1e-4, 1.0, 4, 0.7, 1e-5)


def test_training_decreases_loss_and_saves_best(trained):
    out, cfg, s = trained
    h = s["history"]
    assert s["epochs_run"] == 5 and len(h) == 5
    assert h[-1]["train_loss"] < h[0]["train_loss"]
    assert min(r["val_quality"] for r in h) < h[0]["val_quality"]
    best = min(h, key=lambda r: r["val_quality"])
    assert s["best_epoch"] == best["epoch"] and s["best_val_loss"] == pytest.approx(best["val_quality"])
    assert s["parameters"] > 0 and s["train_seconds"] > 0 and s["val_frames"] == 2 and s["train_frames"] == 18
    meta = checkpoint_meta(out)
    assert meta["epoch"] == s["best_epoch"] and meta["seed"] == 7 and len(meta["history"]) == 5
    model, cfg2 = load_checkpoint(out)
    assert cfg2 == cfg


def test_checkpoint_is_best_epoch(trained, data_dir):
    from grare_sim.rerank.batching import collate_features
    from grare_sim.rerank.loss import grare_loss

    out, cfg, s = trained
    model, _ = load_checkpoint(out)
    ds = S.ShardDataset(data_dir, cfg)
    feats = collate_features([features_from_inputs(ds.frames[i].inputs, ds.frames[i].cands, cfg)
                              for i in ds.val_idx])
    mu = torch.from_numpy(np.concatenate([ds.frames[i].mu for i in ds.val_idx]))
    model.eval()
    with torch.no_grad():
        out_ = model(feats)
    _, parts = grare_loss(out_, {"mu": mu}, cfg.replace(aux_losses=False))
    assert parts["quality"] == pytest.approx(s["best_val_loss"], rel=1e-4)


def test_training_is_seeded_and_random_labels_runs(data_dir, tmp_path):
    cfg = GraReConfig(**TINY)
    r = TrainRecipe("t", max_epochs=2, patience=2, frames=1, batch_candidates=96)
    a = train(data_dir, tmp_path / "a.pt", cfg=cfg, recipe=r, seed=11, progress=False)
    b = train(data_dir, tmp_path / "b.pt", cfg=cfg, recipe=r, seed=11, progress=False)
    assert [x["val_quality"] for x in a["history"]] == [x["val_quality"] for x in b["history"]]
    c = train(data_dir, tmp_path / "c.pt", cfg=GraReConfig(**TINY, permute_targets=True), recipe=r, seed=13,
              epochs=1, progress=False)
    assert c["epochs_run"] == 1 and np.isfinite(c["best_val_loss"])
    d = train(data_dir, tmp_path / "d.pt", cfg=GraReConfig(**TINY, target="binary", use_object=False), recipe=r,
              epochs=1, progress=False)
    assert np.isfinite(d["best_val_loss"])


def test_early_stopping(data_dir, tmp_path):
    cfg = GraReConfig(**TINY)
    r = TrainRecipe("t", max_epochs=30, patience=1, frames=1, batch_candidates=2048, lr=0.0, min_lr=0.0)
    s = train(data_dir, tmp_path / "e.pt", cfg=cfg, recipe=r, progress=False)
    assert s["stopped_early"] and s["epochs_run"] == 2 and s["best_epoch"] == 1


# ---------------------------------------------------------------------------
# checkpoints and prediction
# ---------------------------------------------------------------------------
def test_checkpoint_roundtrip_identical_predictions(trained, tmp_path):
    out, cfg, _ = trained
    model, cfg2 = load_checkpoint(out)
    lf = synthetic_frame(42, 0, k=16)
    q1 = predict_quality(model, cfg2, lf.frame, lf.candidates)
    assert q1.shape == (16,) and q1.dtype == np.float64 and np.all(np.isfinite(q1))
    again = tmp_path / "again.pt"
    save_checkpoint(again, model, {"note": np.float32(1.5), "shape": (1, 2)})
    model2, _ = load_checkpoint(again)
    np.testing.assert_array_equal(predict_quality(model2, cfg2, lf.frame, lf.candidates), q1)
    assert checkpoint_meta(again) == {"note": 1.5, "shape": [1, 2]}
    assert predict_quality(model, cfg2, lf.frame, GraspCandidates.empty()).shape == (0,)
    # the ordering policy takes the checkpoint
    from grare_sim.orders.grare import GraReOrder

    s = GraReOrder(checkpoint=out, lam=1.0).score(lf.frame, lf.candidates)
    assert s.shape == (16,)


def _one_line_error(path, match):
    with pytest.raises(CheckpointError) as ei:
        load_checkpoint(path)
    msg = str(ei.value)
    assert "\n" not in msg and str(path) in msg and match in msg, msg
    return msg


def test_checkpoint_errors_are_one_clear_line(trained, tmp_path):
    out, cfg, _ = trained
    raw = out.read_bytes()
    _one_line_error(tmp_path / "missing.pt", "does not exist")
    (tmp_path / "trunc.pt").write_bytes(raw[: len(raw) // 2])
    _one_line_error(tmp_path / "trunc.pt", "corrupt")
    (tmp_path / "garbage.pt").write_bytes(np.random.default_rng(0).bytes(5000))
    _one_line_error(tmp_path / "garbage.pt", "corrupt")
    (tmp_path / "empty.pt").write_bytes(b"")
    _one_line_error(tmp_path / "empty.pt", "corrupt")
    ck = torch.load(out, weights_only=True)
    torch.save({**ck, "format_version": FORMAT_VERSION + 1}, tmp_path / "v2.pt")
    _one_line_error(tmp_path / "v2.pt", f"format version {FORMAT_VERSION + 1}")
    torch.save({"state_dict": {}}, tmp_path / "other.pt")
    _one_line_error(tmp_path / "other.pt", "not a GraRe checkpoint")
    torch.save({**ck, "config": {**ck["config"], "feature_dim": 64}}, tmp_path / "mismatch.pt")
    _one_line_error(tmp_path / "mismatch.pt", "does not match its config")
    torch.save({**ck, "config": {**ck["config"], "fusion": "sum"}}, tmp_path / "badcfg.pt")
    _one_line_error(tmp_path / "badcfg.pt", "fusion")
    torch.save({**ck, "config": {**ck["config"], "config_version": 99}}, tmp_path / "cfgver.pt")
    _one_line_error(tmp_path / "cfgver.pt", "version 99")


def test_default_checkpoint_and_model_card(tmp_path, monkeypatch):
    from grare_sim.rerank import checkpoint as C

    monkeypatch.setattr(C, "POLICIES", tmp_path)
    with pytest.raises(CheckpointError) as ei:
        default_checkpoint("nodet")
    msg = str(ei.value)
    assert "\n" not in msg and "grare-nodet.pt" in msg and "grare-sim train" in msg and "grare-sim dataset" in msg
    torch.save({}, tmp_path / "grare-nodet.pt")
    assert default_checkpoint("nodet") == tmp_path / "grare-nodet.pt"
    card = write_model_card(tmp_path / "grare-nodet.md", {
        "detector": "nodet", "suites": ["train"], "frames": 20, "epochs_run": 5, "best_epoch": 4,
        "best_val_loss": 0.1234567, "parameters": 1000, "command": "grare-sim train --data d",
        "deviations": ["simulated data"], "test_ap": None})
    text = card.read_text()
    for s in ("`nodet`", "| Suites | train |", "0.1235", "Test AP | (to be filled in)", "grare-sim train --data d",
              "- simulated data", "5 (4)"):
        assert s in text, s


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------
def _parser():
    from grare_sim.rerank import commands

    p = argparse.ArgumentParser(prog="grare-sim")
    commands.add_parsers(p.add_subparsers(dest="command"))
    return p


def test_cli_train_and_bad_input(data_dir, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(RECIPES, "fast", TrainRecipe("fast", max_epochs=1, patience=1, frames=8,
                                                       batch_candidates=512))
    p = _parser()
    out = tmp_path / "grare-fake.pt"
    args = p.parse_args(["train", "--data", str(data_dir), "--out", str(out), "--variant", "no_object", "--quiet"])
    assert args.func(args) == 0
    assert "trained" in capsys.readouterr().out
    model, cfg = load_checkpoint(out)
    assert not cfg.use_object and checkpoint_meta(out)["variant"] == "no_object"
    text = out.with_suffix(".md").read_text()
    assert "grare-sim train --data" in text and "--variant no_object" in text and "Deviations" in text
    assert "Test AP | (to be filled in)" in text and "Trained on the CPU" in text
    from grare_sim.rerank.checkpoint import card_info

    write_model_card(out.with_suffix(".md"), card_info(out, test_ap={"test-seen": 41.25}))
    text = out.with_suffix(".md").read_text()
    assert "Test AP | test-seen 41.25" in text and "| Detector (frozen) | fake |" in text
    bad = [
        (["train", "--data", str(data_dir), "--variant", "nope"], "GraRe variant 'nope'"),
        (["train", "--data", str(data_dir), "--recipe", "slow"], "training recipe 'slow'"),
        (["train", "--data", str(tmp_path / "none")], "does not exist"),
        (["train", "--data", str(tmp_path)], "no shards"),
        (["dataset", "--detector", "nope", "--frames", "2", "--out", str(tmp_path / "d")], "detector 'nope'"),
        (["dataset", "--suite", "nope", "--frames", "2", "--out", str(tmp_path / "d")], "suite 'nope'"),
        (["dataset", "--frames", "0", "--out", str(tmp_path / "d")], "--frames"),
    ]
    for argv, match in bad:
        a = p.parse_args(argv)
        with pytest.raises(ConfigError) as ei:
            a.func(a)
        assert match in str(ei.value) and "\n" not in str(ei.value), (argv, str(ei.value))
    for argv in (["train", "--data", str(data_dir), "--variant", "nope"], ["dataset", "--frames", "1", "--out", "x",
                                                                          "--detector", "nope"]):
        assert "valid choices" in _err(p, argv)


def _err(p, argv):
    a = p.parse_args(argv)
    with pytest.raises(ConfigError) as ei:
        a.func(a)
    return str(ei.value)
