"""``grare-sim dataset --labels``: the label mode in shards, manifest, resume identity and training data."""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import pytest
from test_rerank_train import synthetic_frame

from grare_sim.errors import ConfigError
from grare_sim.rerank import commands as C
from grare_sim.rerank import dataset as D
from grare_sim.rerank import shards as S
from grare_sim.types import GraspLabels
from conftest import strip_dataset_field


def _two_mode_frame(index, view, k=8, seed=0):
    """A synthetic frame carrying both label modes; graspnet's mu differ from pad's (all 1.2)."""
    lf = synthetic_frame(index, view, k, seed)
    pad = lf.labels
    gn = GraspLabels(mu=np.where(np.isfinite(pad.mu), 1.2, np.inf), collision=pad.collision, empty=pad.empty,
                     object_id=pad.object_id)
    return dataclasses.replace(lf, labels=pad, label_modes={"pad": pad, "graspnet": gn})


class TwoModeSource:
    def __init__(self, suite, seed, detector_name, detector_kwargs):
        self.seed = seed

    def get(self, index, view):
        return _two_mode_frame(index, view, seed=self.seed)

    def close(self):
        pass


def test_shards_hold_the_chosen_mode_and_the_manifest_names_it(tmp_path):
    out = tmp_path / "gn"
    D.generate_dataset("fake", "train", 4, out, workers=1, progress=False, _producer=TwoModeSource, labels="graspnet")
    man = json.loads((out / "manifest.json").read_text())
    assert man["labels"] == "graspnet"
    with np.load(out / S.shard_name("train", 0, 1, 0)) as z:
        assert str(z["label_mode"]) == "graspnet"
        finite = np.isfinite(z["mu"])
        assert finite.any() and np.all(z["mu"][finite] == np.float32(1.2))
    ds = S.ShardDataset(out)
    assert ds.labels == "graspnet" and ds.summary()["labels"] == "graspnet"
    # the training targets are graspnet's: the card's data line and reproduce command say so
    assert "--labels graspnet" in C._dataset_commands(ds.manifest, out)[0]
    assert "graspnet mode" in C.LABEL_NOTES[ds.labels]


def test_a_resume_with_another_label_mode_is_refused_in_one_line(tmp_path):
    out = tmp_path / "pad"
    D.generate_dataset("fake", "train", 2, out, workers=1, progress=False, _producer=TwoModeSource, labels="pad")
    with pytest.raises(S.DatasetError) as err:
        D.generate_dataset("fake", "train", 4, out, workers=1, progress=False, _producer=TwoModeSource,
                           labels="graspnet")
    msg = str(err.value)
    assert "\n" not in msg and "holds pad labels, not graspnet" in msg and "--labels pad" in msg
    assert len(list(out.glob("*.npz"))) == 2  # nothing written by the refused run
    s = D.generate_dataset("fake", "train", 4, out, workers=1, progress=False, _producer=TwoModeSource, labels="pad")
    assert (s["written"], s["skipped"]) == (2, 2)


def test_an_old_dataset_without_the_field_is_refused_in_one_line(tmp_path):
    out = tmp_path / "old"
    D.generate_dataset("fake", "train", 3, out, workers=1, progress=False, _producer=TwoModeSource, labels="pad")
    strip_dataset_field(out, "labels", "label_mode")
    with pytest.raises(ConfigError) as err:
        S.ShardDataset(out)
    assert "\n" not in str(err.value) and "before grare-sim 0.2.0" in str(err.value)
    with pytest.raises(S.DatasetError, match="before grare-sim 0.2.0"):
        D.generate_dataset("fake", "train", 3, out, workers=1, progress=False, _producer=TwoModeSource, labels="pad")


def test_shard_arrays_take_the_requested_mode_and_shards_of_two_modes_do_not_mix(tmp_path):
    lf = _two_mode_frame(1, 0)
    pad = D.shard_arrays(lf, "fake", labels="pad")
    gn = D.shard_arrays(lf, "fake", labels="graspnet")
    assert not np.array_equal(pad["mu"], gn["mu"]) and str(gn["label_mode"]) == "graspnet"
    with pytest.raises(ValueError, match="not nope"):
        D.shard_arrays(lf, "fake", labels="nope")
    S.write_shard(tmp_path / S.shard_name("train", 0, 1, 0), pad)
    S.write_shard(tmp_path / S.shard_name("train", 0, 2, 0), D.shard_arrays(_two_mode_frame(2, 0), "fake",
                                                                             labels="graspnet"))
    with pytest.raises(ConfigError, match="mixes label modes"):
        S.ShardDataset(tmp_path)


def test_unknown_label_mode_names_the_choices(tmp_path):
    with pytest.raises(ConfigError, match="graspnet, pad"):
        D.generate_dataset("fake", "train", 1, tmp_path, workers=1, progress=False, _producer=TwoModeSource,
                           labels="physics")
    p = argparse.ArgumentParser()
    C.add_parsers(p.add_subparsers())
    args = p.parse_args(["dataset", "--frames", "1", "--out", str(tmp_path), "--labels", "physics"])
    with pytest.raises(ConfigError, match="label mode 'physics'.*graspnet, pad"):
        C.cmd_dataset(args)
    assert p.parse_args(["dataset", "--frames", "1", "--out", "x"]).labels == S.DEFAULT_LABELS
