"""A real closed-loop episode in physics: observe, detect, order, plan, grasp, transfer, release."""

import numpy as np

import grare_sim  # noqa: F401
from grare_sim.detectors.base import make_detector
from grare_sim.loop.pick_loop import PickLoop
from grare_sim.orders import make_order
from grare_sim.sim import cell as cellmod
from grare_sim.sim.scene import build_scene
from grare_sim.sim.suites import recipe


def test_small_episode_clears_objects_end_to_end():
    scene = build_scene(recipe("smoke", 1, 0))
    assert scene.num_objects == 3
    loop = PickLoop(scene, make_detector("antipodal"), planner="rrtstar", seed=0)
    policy = make_order("oracle")
    records = []
    while not loop.done and loop.cycle < 8:
        obs = loop.observe()
        assert obs.frame.rgb.shape == (480, 640, 3)
        rec = loop.attempt(obs, policy.score(obs.frame, obs.candidates, obs.labels))
        records.append(rec)
        if rec.executed_slot >= 0:
            assert rec.outcome in ("success", "empty_grasp", "slip", "collision_approach", "physics")
            assert rec.plans >= 1 and rec.timings["execute_sim"] > 0
    placed = loop.objects_in(cellmod.PLACE_BIN)
    assert len(placed) >= 1
    assert sum(r.outcome == "success" for r in records) == len(placed)
    # every object is accounted for: placed, still in the bin, or recorded as pushed out
    pushed = {o for r in records for o in r.pushed_out}
    assert set(placed) | set(loop.remaining()) | pushed == set(range(scene.num_objects))
    assert loop.episode.records == records and loop.summary()["cycles"] == len(records)
    loop.close()


def test_release_footprint_must_fit_inside_the_placement_bin():
    from grare_sim.loop.config import DEFAULT_LOOP
    from grare_sim.loop.placement import PLACE_SPOTS
    from grare_sim.loop.placement import inside_xy as _inside_xy

    x0, x1, y0, y1, _ = cellmod.PLACE_BIN
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.1])
    wrench = np.array([[-0.10, -0.02, 0.0], [0.10, 0.02, 0.0]])  # a 20 cm tool held level along x
    fits = [_inside_xy(wrench + centre + [dx, dy, 0.0], cellmod.PLACE_BIN, DEFAULT_LOOP.place_wall_margin)
            for dx, dy in PLACE_SPOTS]
    assert fits[0]  # over the centre it lies inside the walls
    assert not any(fits[1:])  # over a corner spot one end overhangs a wall


class _Poisoned:
    """The antipodal detector's output with its first rows made unusable (NaN, zero width)."""

    name = "poisoned"

    def __init__(self):
        self.inner = make_detector("antipodal", max_candidates=60)

    def detect(self, frame):
        c = self.inner.detect(frame)
        c.translations[:3] = np.nan
        c.widths[3:5] = 0.0
        return c


def test_rejected_detector_rows_are_counted_in_the_attempt_record_and_bad_scores_change_nothing():
    import json

    import pytest

    from grare_sim.errors import OrderError
    from grare_sim.rundir import dumps

    loop = PickLoop(build_scene(recipe("smoke", 2, 0)), _Poisoned(), seed=0, max_cycles=1)
    obs = loop.observe()
    n = len(obs.candidates)
    for bad in (np.full(n, np.nan), np.zeros(n + 1), np.zeros((n, 1)), ["a"] * n):
        with pytest.raises(OrderError):
            loop.attempt(obs, bad)
    assert loop.cycle == 0  # a refused order uses up no cycle
    rec = loop.attempt(obs, obs.candidates.scores)
    assert rec.rejected == {"nonfinite": 3, "width_out_of_range": 2}
    assert rec.num_candidates == n
    text = dumps(rec.to_dict())
    assert "NaN" not in text and json.loads(text)["rejected"]["nonfinite"] == 3
    with pytest.raises(OrderError, match="episode has ended"):
        loop.attempt(obs, obs.candidates.scores)
    loop.close()
