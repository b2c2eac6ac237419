"""``grare-sim dataset --masks``: which segmentation cut the stored object context, kept per directory."""

from __future__ import annotations

import json

import numpy as np
import pytest

from grare_sim.errors import ConfigError
from test_dataset_labels import TwoModeSource

from grare_sim.rerank import commands as C
from grare_sim.rerank import dataset as D
from grare_sim.rerank import shards as S
from conftest import strip_dataset_field


def _make(out, frames, masks):
    return D.generate_dataset("fake", "train", frames, out, workers=1, progress=False, _producer=TwoModeSource,
                              masks=masks)


def test_own_masks_by_default_named_in_shards_manifest_card_and_command(tmp_path):
    out = tmp_path / "own"
    D.generate_dataset("fake", "train", 2, out, workers=1, progress=False, _producer=TwoModeSource)
    assert json.loads((out / "manifest.json").read_text())["masks"] == S.DEFAULT_MASKS == "own"
    with np.load(out / S.shard_name("train", 0, 1, 0)) as z:
        assert str(z["mask_source"]) == "own"
    ds = S.ShardDataset(out)
    assert ds.masks == "own" and ds.summary()["masks"] == "own"
    assert "--masks own" in C._dataset_commands(ds.manifest, out)[0]
    assert "RGB-D segmenter" in C.MASK_NOTES[ds.masks]


def test_the_provider_changes_the_stored_context_and_a_mixed_resume_is_refused(tmp_path):
    _make(tmp_path / "truth", 2, "truth")
    _make(tmp_path / "own", 2, "own")
    name = S.shard_name("train", 0, 1, 0)
    with np.load(tmp_path / "truth" / name) as a, np.load(tmp_path / "own" / name) as b:
        assert str(a["mask_source"]) == "truth" and np.array_equal(a["grasps"], b["grasps"])
        assert not np.array_equal(a["object_points"], b["object_points"])  # another cut, another context
    with pytest.raises(S.DatasetError) as err:
        _make(tmp_path / "truth", 4, "own")
    assert "\n" not in str(err.value) and "holds truth object masks, not own" in str(err.value)
    with pytest.raises(Exception, match="valid choices"):
        _make(tmp_path / "x", 1, "sam")


def test_a_dataset_without_the_field_is_refused_in_one_line(tmp_path):
    out = tmp_path / "old"
    _make(out, 2, "truth")
    strip_dataset_field(out, "masks", "mask_source")
    with pytest.raises(ConfigError) as err:
        S.ShardDataset(out)
    assert "\n" not in str(err.value) and "before grare-sim 0.2.0" in str(err.value)
    with pytest.raises(S.DatasetError) as err:
        _make(out, 3, "truth")
    assert "\n" not in str(err.value) and "before grare-sim 0.2.0" in str(err.value)
