"""The curated public API: every exported name resolves, ``import grare_sim`` stays light."""

import subprocess
import sys

import numpy as np
import pytest

import grare_sim


def test_every_exported_name_resolves():
    for name in grare_sim.__all__:
        assert getattr(grare_sim, name) is not None, name
    assert set(grare_sim.__all__) <= set(dir(grare_sim))


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        grare_sim.nope  # noqa: B018


def test_import_loads_neither_mujoco_nor_torch():
    code = "import sys, grare_sim; print('mujoco' in sys.modules, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_public_names_drive_a_detector_and_an_order():
    from grare_sim.detectors.base import synthetic_tabletop_frame

    assert grare_sim.ENV_ID == "GraRePick-v0"
    assert {"antipodal", "gn", "sbg", "eg"} <= set(grare_sim.available_detectors())
    assert {"detector", "grare", "oracle", "random"} <= set(grare_sim.available_orders())
    frame = synthetic_tabletop_frame()
    cands = grare_sim.make_detector("antipodal", max_candidates=20).detect(frame)
    assert isinstance(cands, grare_sim.GraspCandidates) and 0 < len(cands) <= 20
    scores = grare_sim.make_order(grare_sim.BASELINE).score(frame, cands)
    assert np.array_equal(np.argsort(-scores, kind="stable"), np.argsort(cands.detector_rank, kind="stable"))
    assert "paper10" in grare_sim.list_suites() and grare_sim.load_suite("paper10").num_scenes == 10
