"""A killed training run resumes from its last epoch and ends with the weights of an uninterrupted run."""

import pytest
import torch
from test_rerank_train import TINY, data_dir  # noqa: F401  (the fixture)

from grare_sim.errors import ConfigError
from grare_sim.rerank import train as T
from grare_sim.rerank.checkpoint import load_checkpoint
from grare_sim.rerank.config import GraReConfig
from grare_sim.rerank.recipes import TrainRecipe

RECIPE = TrainRecipe("t", max_epochs=3, patience=3, frames=1, batch_candidates=64, lr=3e-3)


class Killed(Exception):
    pass


def _kill_after(epoch):
    def hook(e):
        if e == epoch:
            raise Killed

    return hook


def _weights(path):
    return load_checkpoint(path)[0].state_dict()


def test_a_killed_run_resumes_to_the_same_weights(data_dir, tmp_path, monkeypatch):  # noqa: F811
    cfg = GraReConfig(**TINY)
    whole = T.train(data_dir, tmp_path / "whole.pt", cfg=cfg, recipe=RECIPE, seed=11, progress=False)
    assert not T.resume_file(tmp_path / "whole.pt").exists()  # removed when training ends
    out = tmp_path / "cut.pt"
    monkeypatch.setattr(T, "_AFTER_EPOCH", _kill_after(1))
    with pytest.raises(Killed):
        T.train(data_dir, out, cfg=cfg, recipe=RECIPE, seed=11, progress=False)
    assert T.resume_file(out).is_file()
    monkeypatch.setattr(T, "_AFTER_EPOCH", None)
    again = T.train(data_dir, out, cfg=cfg, recipe=RECIPE, seed=11, progress=False)
    assert not T.resume_file(out).exists()
    strip = lambda h: [{k: v for k, v in r.items() if k != "seconds"} for r in h]  # noqa: E731
    assert strip(again["history"]) == strip(whole["history"]) and again["best_epoch"] == whole["best_epoch"]
    a, b = _weights(tmp_path / "whole.pt"), _weights(out)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_a_resume_file_of_other_settings_is_refused_in_one_line(data_dir, tmp_path, monkeypatch):  # noqa: F811
    cfg = GraReConfig(**TINY)
    out = tmp_path / "x.pt"
    monkeypatch.setattr(T, "_AFTER_EPOCH", _kill_after(1))
    with pytest.raises(Killed):
        T.train(data_dir, out, cfg=cfg, recipe=RECIPE, seed=11, progress=False)
    monkeypatch.setattr(T, "_AFTER_EPOCH", None)
    with pytest.raises(ConfigError) as err:
        T.train(data_dir, out, cfg=cfg, recipe=RECIPE, seed=13, progress=False)
    assert "\n" not in str(err.value) and "other seed" in str(err.value) and "delete it" in str(err.value)
    T.resume_file(out).write_bytes(b"torn")
    with pytest.raises(ConfigError, match="unreadable"):
        T.train(data_dir, out, cfg=cfg, recipe=RECIPE, seed=11, progress=False)
