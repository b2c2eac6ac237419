"""Every registered detector and order and every shipped suite, checked without a test of its own.

A detector or order registered by a newcomer (``register``, entry points) is picked up here.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from grare_sim.detectors.base import (available_detectors, detect_checked, make_detector, synthetic_tabletop_frame,
                                      validate_candidates)
from grare_sim.loop.records import check_scores
from grare_sim.errors import DetectorError
from grare_sim.orders import Order, available_orders, make_order
from grare_sim.sim.suites import list_suites, load_suite, recipe

FIX = Path(__file__).parent / "fixtures"
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _options(name: str, tmp: Path) -> dict:
    """The ported detectors on random weights in the official layout (published files are not here)."""
    if name in ("gn", "sbg"):
        from grare_sim.detectors import upstream_weights as UW

        layout = {k: tuple(v) for k, v in json.loads((FIX / name / "layout.json").read_text()).items()}
        state = UW.random_state_dict(layout, 0)
    elif name == "eg":
        from grare_sim.nets.economicgrasp import EconomicGrasp, random_state_dict

        state = random_state_dict(EconomicGrasp().state_dict(), 0)
    else:
        return {}
    path = tmp / f"{name}.tar"
    torch.save({"model_state_dict": state}, path)
    return {"checkpoint": str(path), "collision_thresh": 0.0}  # random weights: keep what they propose


@pytest.mark.parametrize("name", available_detectors())
def test_every_detector_is_seeded_bounded_and_valid(name, tmp_path):
    frame = synthetic_tabletop_frame(width=320, height=240, fx=308.0, fy=308.0)
    kw = dict(seed=0, max_candidates=20, **_options(name, tmp_path))
    try:
        det = make_detector(name, **kw)
    except DetectorError as exc:  # an optional extra that is not installed (cgn-pytorch)
        pytest.skip(f"{name}: {exc}")
    cands, rejected, seconds = detect_checked(det, frame)
    assert len(cands) <= 20 and seconds >= 0
    # rows a detector returns unusable are dropped and counted (random weights propose odd widths);
    # what is kept validates as it stands
    assert validate_candidates(cands)[1] == {}
    if name == "antipodal":
        assert not rejected, rejected
    if len(cands):
        assert sorted(cands.detector_rank.tolist()) == list(range(len(cands)))
    again, _, _ = detect_checked(make_detector(name, **kw), frame)
    for field in ("rotations", "translations", "widths", "depths", "scores"):
        np.testing.assert_array_equal(getattr(again, field), getattr(cands, field))


@pytest.fixture(scope="module")
def labelled():
    from grare_sim.labelled_frames import FrameSource

    src = FrameSource("smoke", 0, make_detector("antipodal", seed=0, max_candidates=60))
    try:
        yield src.get(1, 0)
    finally:
        src.close()


@pytest.mark.parametrize("name", available_orders())
def test_every_order_scores_each_candidate_and_only_privileged_ones_read_labels(name, labelled):
    n = len(labelled.candidates)
    assert n > 0

    def scores():
        policy = make_order(name, seed=0, detector="antipodal")
        assert isinstance(policy, Order)
        labels = labelled.labels if policy.privileged else None
        return check_scores(policy.score(labelled.frame, labelled.candidates, labels), n)

    a = scores()
    np.testing.assert_array_equal(a, scores())  # same seed, same order


@pytest.mark.parametrize("name", list_suites())
def test_every_shipped_suite_builds_scene_1_without_mujoco_warnings(name):
    from grare_sim.sim.scene import build_scene

    suite = load_suite(name)
    assert suite.num_scenes >= 1
    scene = build_scene(recipe(name, 1, 0))
    assert scene.info["warnings"] == 0 and not scene.info["outside_bin"]
