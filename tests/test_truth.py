"""Labels computed when read: a row labelled alone equals the same row among all, and only what is
read gets labelled."""

import numpy as np

import grare_sim  # noqa: F401
from grare_sim.detectors.base import make_detector
from grare_sim.loop.pick_loop import PickLoop
from grare_sim.loop.truth import LazyLabels
from grare_sim.sim.scene import build_scene
from grare_sim.sim.suites import recipe


def _observation():
    scene = build_scene(recipe("smoke", 1, 0))
    loop = PickLoop(scene, make_detector("antipodal"), seed=0, max_cycles=2)
    obs = loop.observe()
    assert len(obs.candidates) > 10 and obs.truth is not None
    return loop, obs


def test_each_row_labelled_alone_equals_the_row_among_all_and_nothing_else_is_labelled(monkeypatch):
    loop, obs = _observation()
    truth = obs.truth
    calls = []
    real = LazyLabels._label
    monkeypatch.setattr(LazyLabels, "_label", lambda self, c: calls.append(len(c)) or real(self, c))
    rows = {s: truth.row(s) for s in range(len(obs.candidates))}
    assert calls == [1] * len(obs.candidates) and truth._all is None
    every = LazyLabels(obs.candidates, truth.T_world_cam, truth.geometry, truth.gripper).all()
    for s, one in rows.items():
        assert (one.mu[0], one.collision[0], one.empty[0], one.object_id[0]) == \
            (every.mu[s], every.collision[s], every.empty[s], every.object_id[s])
    assert np.isfinite(every.mu).any()  # the scene has graspable rows: the comparison is not vacuous
    loop.close()


def test_the_record_labels_only_the_executed_row_and_a_privileged_read_labels_all():
    loop, obs = _observation()
    rec = loop.attempt(obs, obs.candidates.scores)
    assert rec.executed_slot >= 0 and rec.label
    assert obs.truth._all is None and list(obs.truth._one) == [rec.executed_slot]
    assert rec.timings["label"] == obs.truth.seconds > 0
    every = obs.labels  # a privileged order reads them all
    assert len(every.mu) == len(obs.candidates)
    assert rec.label == {"mu": float(every.mu[rec.executed_slot]),
                         "collision": bool(every.collision[rec.executed_slot]),
                         "empty": bool(every.empty[rec.executed_slot]),
                         "object": int(every.object_id[rec.executed_slot])}
    loop.close()


def test_keep_carries_labels_already_computed_to_the_kept_rows():
    loop, obs = _observation()
    first = obs.truth.row(3)
    keep = np.array([1, 3, 5])
    obs.keep(keep)
    assert len(obs.candidates) == 3 and obs.truth._one[1] is first
    again = obs.labels
    assert again.mu[1] == first.mu[0] and len(again.mu) == 3
    loop.close()
