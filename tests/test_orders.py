"""Ordering policies as plugins: the protocol over every registered order, the registry's errors,
and a third-party detector and order (``tests/plugins``) run by ``grare-sim bench`` through entry points."""

from __future__ import annotations

import importlib.metadata
import json
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from grare_sim.detectors import make_detector, synthetic_tabletop_frame
from grare_sim.errors import ConfigError
from grare_sim.orders import base as B
from grare_sim.orders import Order, available_orders, make_order, parse_orders
from grare_sim.types import GraspLabels

PLUGINS = Path(__file__).parent / "plugins"
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def scene():
    """A synthetic frame, its antipodal candidates and made-up labels for privileged orders."""
    frame = synthetic_tabletop_frame(width=320, height=240, fx=308.0, fy=308.0)
    cands = make_detector("antipodal", seed=0, max_candidates=30).detect(frame)
    k = len(cands)
    rng = np.random.default_rng(5)
    labels = GraspLabels(mu=np.where(rng.random(k) < 0.7, rng.choice([0.2, 0.4, 0.8, 1.2], k), np.inf),
                         collision=rng.random(k) < 0.2, empty=rng.random(k) < 0.1,
                         object_id=rng.integers(-1, 2, k))
    return frame, cands, labels


@pytest.fixture
def registry(monkeypatch):
    """An isolated copy of the order registry and no third-party entry points."""
    monkeypatch.setattr(B._ORDERS, "entries", dict(B._REGISTRY))
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda **kw: [])
    return B._ORDERS.entries


@pytest.mark.parametrize("name", available_orders())
def test_every_order_has_the_protocol_and_scores_deterministically_after_reset(name, scene):
    frame, cands, labels = scene
    policy = make_order(name, seed=0, detector="antipodal")
    assert isinstance(policy, Order) and isinstance(policy.name, str) and isinstance(policy.privileged, bool)
    policy.preflight()
    given = labels if policy.privileged else None

    def scores(seed):
        policy.reset(seed)
        s = np.asarray(policy.score(frame, cands, given))
        assert s.shape == (len(cands),) and s.dtype.kind in "biuf" and np.all(np.isfinite(s))
        return s

    a = scores(7)
    np.testing.assert_array_equal(a, scores(7))  # reset restarts every random choice
    np.testing.assert_array_equal(scores([7, 1, 0]), scores([7, 1, 0]))  # a seed sequence, as bench gives
    fresh = make_order(name, seed=0, detector="antipodal")
    fresh.reset(7)
    np.testing.assert_array_equal(a, fresh.score(frame, cands, given))  # nothing carried from earlier calls


def test_random_reset_is_numpys_default_rng(scene):
    frame, cands, _ = scene
    policy = make_order("random", seed=3)
    np.testing.assert_array_equal(policy.score(frame, cands), np.random.default_rng(3).random(len(cands)))
    for seed in (11, [0, 2, 1]):
        policy.reset(seed)
        np.testing.assert_array_equal(policy.score(frame, cands), np.random.default_rng(seed).random(len(cands)))


def test_unknown_order_is_one_line_listing_builtins_and_entry_points(monkeypatch):
    ep = importlib.metadata.EntryPoint(name="theirs", value="their_pkg:Order", group=B.ENTRY_POINT_GROUP)
    seen = {}

    def fake(**kw):
        seen.update(kw)
        return [ep]

    monkeypatch.setattr(importlib.metadata, "entry_points", fake)
    for call in (lambda: make_order("nope"), lambda: parse_orders("detector,nope")):
        with pytest.raises(ConfigError) as err:
            call()
        msg = str(err.value)
        assert msg == "unknown order 'nope'; valid choices: detector, grare, oracle, random, theirs"
    assert seen == {"group": "grare_sim.orders"}
    with pytest.raises(ConfigError, match="no order given; valid choices: detector, grare"):
        parse_orders(" , ")


class _Plain:
    """A third-party order as plainly as it can be written: only a seed."""

    name = "plain"
    privileged = False

    def __init__(self, seed=0):
        self.seed = seed

    def reset(self, seed):
        self.seed = seed

    def preflight(self):
        pass

    def score(self, frame, cands, labels=None):
        return np.zeros(len(cands))


def test_an_order_gets_only_the_keywords_it_takes(registry):
    B.register("plain", _Plain)
    policy = make_order("plain", seed=4, detector="antipodal", checkpoint="x.pt", lam=0.5, masks="own")
    assert policy.seed == 4
    with pytest.raises(ConfigError) as err:
        make_order("plain", seed=4, colour="red")  # an explicit option it does not take
    assert str(err.value) == "order 'plain' has no option 'colour'; valid options: seed"

    class Greedy(_Plain):
        def __init__(self, **kw):
            self.kw = kw

    B.register("greedy", Greedy)  # takes **kw: gets every context keyword
    assert set(make_order("greedy", seed=1).kw) == {"seed", "detector", "checkpoint", "lam", "masks"}


def test_the_registry_refuses_what_it_cannot_use(registry):
    B.register("nothing", lambda: object())
    with pytest.raises(ConfigError) as err:
        make_order("nothing")
    assert "returned object, which has no name/privileged/score/reset/preflight" in str(err.value)
    for bad in ("a,b", "grare@1", "two words"):
        with pytest.raises(ConfigError, match="must not contain"):
            B.register(bad, _Plain)
    with pytest.raises(ConfigError, match="already registered"):
        B.register("random", _Plain)

    def broken(seed=0):
        raise RuntimeError("no\nweights")

    B.register("broken", broken)
    with pytest.raises(ConfigError) as err:
        make_order("broken")
    assert "\n" not in str(err.value) and "broken" in str(err.value) and "no weights" in str(err.value)


def test_entry_point_order_is_built_with_its_own_keywords(monkeypatch, registry):
    module = types.ModuleType("fake_order_plugin")
    module.Plain = _Plain
    monkeypatch.setitem(sys.modules, "fake_order_plugin", module)
    ep = importlib.metadata.EntryPoint(name="plain", value="fake_order_plugin:Plain", group=B.ENTRY_POINT_GROUP)
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda **kw: [ep])
    assert "plain" in available_orders()
    assert make_order("plain", seed=9, checkpoint="unused.pt").seed == 9
    ghost = importlib.metadata.EntryPoint(name="ghost", value="no_such_module_xyz:O", group=B.ENTRY_POINT_GROUP)
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda **kw: [ghost])
    with pytest.raises(ConfigError, match="cannot load order entry point 'ghost'"):
        make_order("ghost")


#: The order example of docs/extending.md ("An ordering policy"), verbatim: keep the two the same.
README_ORDER_EXAMPLE = """
from grare_sim.orders import BaseOrder, make_order, register

class WidestFirst(BaseOrder):
    \"\"\"Widest jaw opening first; ties in the detector's order.\"\"\"
    name = "widest"

    def score(self, frame, cands, labels=None):
        return cands.widths - 1e-6 * cands.detector_rank

register("widest", WidestFirst)
policy = make_order("widest", seed=0)
"""


def test_readme_order_example_runs(registry, scene):
    frame, cands, _ = scene
    space: dict = {}
    exec(README_ORDER_EXAMPLE, space)
    s = space["policy"].score(frame, cands)
    assert "widest" in available_orders() and s.shape == (len(cands),)
    assert cands.widths[int(np.argmax(s))] == cands.widths.max()


def _cli(args, tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(PLUGINS), os.environ.get("PYTHONPATH", "")]),
               MUJOCO_GL="egl", OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-c", "import sys; from grare_sim.cli import main; sys.exit(main())",
                           *args], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)


def test_a_third_party_detector_and_order_run_in_bench_through_entry_points(tmp_path):
    run = tmp_path / "run"
    res = _cli(["bench", "--suite", "smoke", "--detector", "topdown", "--orders", "detector,reverse", "--scenes", "1",
                "--max-cycles", "2", "--max-candidates", "60", "--workers", "1", "--quiet", "--out", str(run)],
               tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    episodes = [json.loads(x) for x in (run / "episodes.jsonl").read_text().splitlines()]
    assert sorted(e["order"] for e in episodes) == ["detector", "reverse"]
    assert all(e["detector"] == "topdown" and e["scene"] == 1 and 1 <= e["cycles"] <= 2 for e in episodes)
    attempts = [json.loads(x) for x in (run / "attempts.jsonl").read_text().splitlines()]
    assert {a["episode_key"].split("/")[0] for a in attempts} == {"detector", "reverse"}
    assert json.loads((run / "config.json").read_text())["orders"] == ["detector", "reverse"]
    assert "reverse" in res.stdout  # the tables name the third-party order

    bad = _cli(["bench", "--suite", "smoke", "--orders", "detector,nope", "--out", str(tmp_path / "x")], tmp_path)
    assert bad.returncode == 2
    line = bad.stderr.strip()
    assert "\n" not in line and line.endswith("unknown order 'nope'; valid choices: detector, grare, oracle, "
                                              "random, reverse")
    helped = _cli(["bench", "--help"], tmp_path)
    assert "detector,grare,oracle,random,reverse" in " ".join(helped.stdout.split())
