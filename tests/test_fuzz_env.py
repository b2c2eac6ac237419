"""Fuzz (Hypothesis): env actions and detector outputs either work or fail in one project line.

A rejected action must leave the env exactly as it was (same cycle, same
observation, same physics and random state). A detector returning garbage
(NaN rows, zero or huge widths, non-orthonormal rotations, wrong shapes, no
rows, not candidates at all) must never surface as a traceback: the loop
drops unusable rows or the env fails with one GrareSimError line.
Derandomized, so every run tries the same inputs.
"""

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import grare_sim  # noqa: F401
from grare_sim import detectors
from grare_sim.errors import ActionError, GrareSimError
from grare_sim.robots.robotiq_2f85 import MAX_WIDTH
from grare_sim.types import GraspCandidates
from grare_sim.robots import ur3

N = 16
KW = dict(suite="smoke", max_candidates=N)
FUZZ = settings(deadline=None, derandomize=True, database=None, print_blob=False,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.fixture(scope="module")
def env():
    e = gym.make("GraRePick-v0", **KW).unwrapped
    e.reset(seed=0)
    yield e
    e.close()


def _state(e):
    loop = e.loop
    return {"cycle": loop.cycle, "streak": loop.empty_streak, "done": loop.done, "qpos": loop.data.qpos.copy(),
            "qvel": loop.data.qvel.copy(), "time": loop.data.time, "loop_rng": loop.rng.bit_generator.state,
            "env_rng": e.np_random.bit_generator.state, "obs_id": id(e.obs_internal),
            **{f"obs.{k}": v.copy() for k, v in e._obs().items()}}


def _same(a, b) -> bool:
    return a.keys() == b.keys() and all(
        np.array_equal(a[k], b[k]) if isinstance(a[k], np.ndarray) else a[k] == b[k] for k in a)


def _is_valid_action(x) -> bool:
    try:
        a = np.asarray(x)
    except Exception:
        return False
    if a.dtype.kind not in "iuf" or a.shape != (N,):
        return False
    f = a.astype(np.float64)
    return bool(np.all(np.isfinite(f)) and np.all(np.abs(f) <= 1.0))


def _one_line_project_error(exc: BaseException) -> None:
    assert isinstance(exc, GrareSimError), f"{type(exc).__name__} is not a project error: {exc}"
    msg = str(exc)
    assert msg and "\n" not in msg and "Traceback" not in msg, msg


# --- actions ------------------------------------------------------------------------------

wrong_shape = hnp.arrays(dtype=st.one_of(hnp.floating_dtypes(), hnp.integer_dtypes(), hnp.unsigned_integer_dtypes()),
                         shape=hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=N + 4)
                         .filter(lambda s: s != (N,)))
wrong_dtype = hnp.arrays(dtype=st.one_of(hnp.boolean_dtypes(), hnp.complex_number_dtypes(), hnp.datetime64_dtypes(),
                                         hnp.timedelta64_dtypes(), hnp.unicode_string_dtypes(),
                                         hnp.byte_string_dtypes()), shape=(N,))
bad_values = st.one_of(
    hnp.arrays(dtype=hnp.floating_dtypes(), shape=(N,)),  # NaN, inf, huge and subnormal values
    hnp.arrays(dtype=st.one_of(hnp.integer_dtypes(), hnp.unsigned_integer_dtypes()), shape=(N,)),
    hnp.arrays(dtype=np.float64, shape=(N,), elements=st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1.0000001,
                                                                       1.0000001, 0.0, 1.0, -1.0])),
)
python_values = st.one_of(
    st.none(), st.text(max_size=4), st.integers(), st.floats(),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
    st.lists(st.one_of(st.floats(), st.integers(-3, 3), st.none(), st.text(max_size=1)), min_size=N - 1,
             max_size=N + 1),
    st.lists(st.lists(st.floats(-1, 1), max_size=3), max_size=4),  # ragged or 2-D
)


@settings(FUZZ, max_examples=160)
@given(action=st.one_of(wrong_shape, wrong_dtype, bad_values, python_values))
def test_bad_actions_raise_one_line_and_change_nothing(env, action):
    assume(not _is_valid_action(action))
    before = _state(env)
    with pytest.raises(ActionError) as err:
        env.step(action)
    got = str(err.value).split("; got ")[1]
    event(next(k for k in ("shape", "dtype", "non-finite", "outside", "unreadable") if k in got))
    _one_line_project_error(err.value)
    assert f"shape ({N},)" in str(err.value) and "[-1, 1]" in str(err.value)
    assert _same(before, _state(env))


@settings(FUZZ, max_examples=4)
@given(action=st.one_of(
    hnp.arrays(dtype=st.sampled_from([np.float16, np.float32, np.float64]), shape=(N,),
               elements=st.floats(-1, 1, width=16)),
    hnp.arrays(dtype=st.sampled_from([np.int8, np.int64, np.uint8]), shape=(N,), elements=st.integers(0, 1)),
))
def test_valid_actions_of_any_int_or_float_dtype_step(env, action):
    assert _is_valid_action(action)
    cycle = env.loop.cycle
    given_action = action.copy()
    obs, reward, term, trunc, info = env.step(action)
    assert info["cycle"] == cycle + 1 and reward in (0.0, 1.0)
    assert np.array_equal(action, given_action)  # the caller's array is not touched
    env.reset(seed=0)


# --- detector outputs --------------------------------------------------------------------

_NEXT: dict = {"out": GraspCandidates.empty()}


class _FuzzDetector:
    name = "fuzz"

    def detect(self, frame):
        out = _NEXT["out"]
        return out() if callable(out) else out



finite = st.floats(-1.0, 1.0)
weird = st.one_of(st.sampled_from([np.nan, np.inf, -np.inf, 0.0, -0.0, 1e300, -1e-300]), st.floats())


def _rotation(q):
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


quat = st.lists(finite, min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1)


def _top_down(a):
    """Approach (x column) along the camera's view axis, closing axis turned by ``a`` about it."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[0.0, -s, -c], [0.0, c, -s], [1.0, 0.0, 0.0]])


rotations = st.one_of(
    st.floats(-np.pi, np.pi).map(_top_down),  # reachable ones: IK and the planner get real work
    quat.map(_rotation),
    quat.map(lambda q: 1.5 * _rotation(q)),  # scaled: not orthonormal
    quat.map(lambda q: _rotation(q) @ np.diag([1.0, 1.0, -1.0])),  # a reflection, det -1
    hnp.arrays(np.float64, (3, 3), elements=weird),
)
down = st.tuples(st.floats(-0.08, 0.08), st.floats(-0.08, 0.08), st.floats(0.25, 0.45))  # camera frame [m]
widths = st.one_of(st.sampled_from([0.0, -0.01, 1e-4, 0.04, MAX_WIDTH, MAX_WIDTH + 5e-4, 0.2, 1e9, np.nan, np.inf]),
                   st.floats(0.0, MAX_WIDTH))
rows = st.fixed_dictionaries({
    "R": rotations,
    "t": st.one_of(down.map(np.array), hnp.arrays(np.float64, 3, elements=weird)),
    "w": widths,
    "h": st.one_of(st.just(0.02), weird),
    "d": st.one_of(st.just(0.02), st.floats(-0.05, 0.05), weird),
    "s": st.one_of(st.floats(0, 1), weird),
})


def _candidates(rs):
    if not rs:
        return GraspCandidates.empty()
    return GraspCandidates(np.stack([r["R"] for r in rs]), np.stack([r["t"] for r in rs]),
                           np.array([r["w"] for r in rs]), np.array([r["h"] for r in rs]),
                           np.array([r["d"] for r in rs]), np.array([r["s"] for r in rs]))


def _mismatched(k):
    def build():
        return GraspCandidates(np.tile(np.eye(3), (k, 1, 1)), np.zeros((k + 1, 3)), np.full(k, 0.04),
                               np.full(k, 0.02), np.full(k, 0.02), np.ones(k))
    return build


def _raises():
    raise RuntimeError("detector crashed\nwith a second line")


outputs = st.one_of(
    st.lists(rows, min_size=0, max_size=N + 4).map(_candidates),
    st.integers(1, 3).map(_mismatched),  # the detector's own constructor fails inside detect()
    st.sampled_from([None, [], "grasps", np.zeros((3, 7)), _raises]),
)


@pytest.fixture(scope="module")
def fuzz_env():
    detectors.register("fuzz", lambda **kw: _FuzzDetector(), overwrite=True)
    e = gym.make("GraRePick-v0", detector="fuzz", **KW).unwrapped
    yield e
    e.close()
    from grare_sim.detectors import base

    base._REGISTRY.pop("fuzz", None)  # other tests list the registered detectors


def _row_class(c: GraspCandidates) -> tuple[np.ndarray, np.ndarray]:
    """(surely unusable, surely usable) masks, with margins around every tolerance."""
    k = len(c)
    allf = np.concatenate([c.rotations.reshape(k, 9), c.translations, c.widths[:, None], c.heights[:, None],
                           c.depths[:, None], c.scores[:, None]], axis=1)
    fin = np.all(np.isfinite(allf), axis=1)
    R = np.where(fin[:, None, None], c.rotations, np.eye(3))
    err = np.abs(np.einsum("kij,klj->kil", R, R) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    w = np.where(fin, c.widths, 0.0)
    far = np.where(fin, np.max(np.abs(np.concatenate([c.translations / 5.0, c.heights[:, None] / 0.1,
                                                      c.depths[:, None] / 0.1], axis=1)), axis=1), 0.0)
    bad = ~fin | (err > 1e-3) | (det < 0) | (w > MAX_WIDTH + 2e-3) | (w < 0) | (far > 1.1)
    good = fin & (err < 1e-6) & (det > 0) & (w >= 2e-3) & (w <= MAX_WIDTH) & (far < 0.9)
    return bad, good


def _check_kept(e, given):
    c = e.candidates
    k = len(c)
    fields = np.concatenate([c.rotations.reshape(k, 9), c.translations, c.widths[:, None], c.heights[:, None],
                             c.depths[:, None], c.scores[:, None]], axis=1)
    assert np.all(np.isfinite(fields))
    if k:
        err = np.abs(np.einsum("kij,klj->kil", c.rotations, c.rotations) - np.eye(3)).max(axis=(1, 2))
        assert np.all(err <= 1e-3) and np.all(np.linalg.det(c.rotations) > 0)
    assert np.all((c.widths >= 0) & (c.widths <= MAX_WIDTH))
    obs = e._obs()
    assert int(obs["valid"].sum()) == k
    assert all(np.all(np.isfinite(v)) for key, v in obs.items() if key not in ("rgb", "depth"))
    rejected = sum(e.obs_internal.detector_reasons.values())
    bad, good = _row_class(given)
    assert int(bad.sum()) <= rejected <= len(given) - int(good.sum()), (rejected, bad, good)
    assert k == min(N, len(given) - rejected)  # the env keeps the detector's first N usable rows


@settings(FUZZ, max_examples=40)
@given(out=outputs)
def test_detector_outputs_never_crash_the_env(fuzz_env, out):
    _NEXT["out"] = out
    try:
        fuzz_env.reset(seed=0)
    except GrareSimError as exc:
        _one_line_project_error(exc)
        event(f"reset: {type(exc).__name__}")
        with pytest.raises(GrareSimError):  # a failed reset leaves nothing half-observed to step on
            fuzz_env.step(np.zeros(N, np.float32))
        return
    if isinstance(out, GraspCandidates):
        _check_kept(fuzz_env, out)
        event(f"rows kept: {'none' if not len(fuzz_env.candidates) else 'some'} of {'0' if not len(out) else 'some'}")
    try:
        _, _, _, _, info = fuzz_env.step(np.zeros(N, np.float32))
        event(f"step: {info['attempt']['outcome']}")
    except GrareSimError as exc:
        _one_line_project_error(exc)
        event(f"step: {type(exc).__name__}")


def test_rows_out_of_the_cell_or_the_jaws_are_rejected_with_a_reason():
    # found by the fuzz above: finite but absurd heights overflowed the labeller, a grasp point 35,000 km
    # away made the IK's QP raise
    from grare_sim.detectors.base import validate_candidates

    k = 5
    t = np.tile([0.0, 0.0, 0.4], (k, 1))
    h, d = np.full(k, 0.02), np.full(k, 0.02)
    t[1, 0], h[2], d[3], d[4] = 3.5e7, 1e300, -0.2, 0.099
    clean, reasons = validate_candidates(GraspCandidates(np.tile(np.eye(3), (k, 1, 1)), t, np.full(k, 0.04), h, d,
                                                         np.linspace(1, 0, k)))
    assert reasons == {"geometry_out_of_range": 3} and len(clean) == 2
    np.testing.assert_array_equal(clean.depths, [0.02, 0.099])


def test_ik_to_a_target_far_out_of_reach_is_unreachable_not_an_exception():
    from grare_sim.planning.ik import IKSolver

    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]).T  # approach down
    T[:3, 3] = [0.0, 0.0, 3.5e7]  # the QP of a step towards it is infeasible (mink raised)
    res = IKSolver().solve(T, ur3.OBSERVE_Q, symmetric=True)
    assert not res.success and res.reason == "unreachable"
