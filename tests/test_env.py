"""GraRePick-v0: registration, check_env, seeded determinism, vector envs."""

import gymnasium as gym
import numpy as np
import pytest

import grare_sim  # noqa: F401
from grare_sim.errors import ActionError, ConfigError, EnvStateError, GrareSimError

KW = dict(suite="smoke", max_candidates=64)


def test_registered_ids_make_with_defaults():
    env = gym.make("GraRePick-v0")
    assert env.unwrapped.suite.name == "paper10" and env.unwrapped.detector_name == "antipodal"
    env.close()
    env = gym.make("grare_sim:GraRePick-v0", **KW)
    assert env.unwrapped.n == 64
    env.close()


def test_bad_kwargs_are_one_line_errors():
    with pytest.raises(ConfigError, match="unknown planner 'prm'; valid choices: rrtconnect, rrtstar"):
        gym.make("GraRePick-v0", planner="prm")
    with pytest.raises(ConfigError, match="valid choices: antipodal"):
        gym.make("GraRePick-v0", detector="nope")


def test_check_env_passes():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("GraRePick-v0", **KW).unwrapped
    check_env(env, skip_render_check=True)
    env.close()


def test_same_seed_same_observations_and_rewards():
    def run(seed):
        env = gym.make("GraRePick-v0", **KW)
        obs, info = env.reset(seed=seed)
        out = [obs["depth"].copy(), obs["confidences"].copy()]
        obs, r, term, trunc, info = env.step(np.linspace(1, -1, 64).astype(np.float32))
        out += [obs["depth"].copy(), r, info["attempt"]["executed_slot"], info["attempt"]["outcome"]]
        env.close()
        return out

    a, b = run(3), run(3)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_ground_truth_only_when_asked():
    env = gym.make("GraRePick-v0", **KW).unwrapped
    obs, info = env.reset(seed=3)
    assert "privileged_labels" not in info and "remaining" not in info and env.labels is None
    obs, r, term, trunc, info = env.step(np.linspace(1, -1, 64).astype(np.float32))
    assert "privileged_labels" not in info and "remaining" not in info and not info["attempt"]["label"]
    env.close()
    env = gym.make("GraRePick-v0", privileged_labels=True, **KW).unwrapped
    obs, info = env.reset(seed=3)
    k = int(obs["valid"].sum())
    assert len(info["privileged_labels"]["mu"]) == k and env.labels is not None
    assert sorted(info["remaining"]) == list(range(len(info["scene"]["objects"])))
    env.close()


def test_async_vector_env_runs_two_copies():
    # spawn works too; the default (fork) is tested in test_env_vector.py
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make("grare_sim:GraRePick-v0", **KW)] * 2, context="spawn")
    obs, infos = envs.reset(seed=[0, 1])
    assert obs["rgb"].shape == (2, 480, 640, 3)
    obs, rew, term, trunc, infos = envs.step(np.zeros((2, 64), np.float32))
    assert rew.shape == (2,)
    envs.close()


BAD_ACTIONS = [
    ("shape (63,)", np.zeros(63, np.float32)),
    ("shape (65,)", np.zeros(65, np.float32)),
    ("shape (1, 64)", np.zeros((1, 64), np.float32)),
    ("shape ()", np.float32(0.0)),
    ("shape (0,)", []),
    ("dtype bool", np.ones(64, bool)),
    ("dtype complex128", np.zeros(64, complex)),
    ("dtype object", np.array([None] * 64)),
    ("dtype <U1", np.array(["a"] * 64)),
    ("unreadable", [[0.0], [0.0, 1.0]]),
    ("non-finite value(s), first nan at slot 3", np.where(np.arange(64) == 3, np.nan, 0.0)),
    ("non-finite value(s), first inf at slot 0", np.full(64, np.inf, np.float32)),
    ("non-finite value(s), first -inf at slot 63", np.where(np.arange(64) == 63, -np.inf, 0.0)),
    ("outside [-1, 1], first 1.5 at slot 0", np.full(64, 1.5)),
    ("outside [-1, 1], first -1.0000001 at slot 7", np.where(np.arange(64) == 7, -1.0000001, 0.0)),
    ("outside [-1, 1], first 1e+300 at slot 1", np.where(np.arange(64) == 1, 1e300, 0.0)),
    ("outside [-1, 1], first 2.0 at slot 0", np.full(64, 2, np.int64)),
]


def test_bad_actions_fail_in_one_line_and_change_nothing():
    env = gym.make("GraRePick-v0", **KW).unwrapped
    obs, _ = env.reset(seed=0)
    for what, action in BAD_ACTIONS:
        with pytest.raises(ActionError) as err:
            env.step(action)
        msg = str(err.value)
        assert what in msg and "\n" not in msg and "shape (64,)" in msg and "[-1, 1]" in msg, (what, msg)
        assert isinstance(err.value, GrareSimError) and isinstance(err.value, ValueError)
        assert env.loop.cycle == 0
    again = env._obs()
    assert all(np.array_equal(obs[k], again[k]) for k in obs)
    # ints and float64 are scores too; the box edges are inside
    obs, r, term, trunc, info = env.step(np.where(np.arange(64) % 2 == 0, 1, -1).astype(np.int16))
    assert info["cycle"] == 1 and info["attempt"]["executed_slot"] in (-1, *range(0, 64, 2))
    env.close()


def test_step_before_reset_and_after_the_end_are_one_line_errors():
    env = gym.make("GraRePick-v0", **KW).unwrapped
    with pytest.raises(EnvStateError, match=r"^step\(\) called before reset\(\); call reset\(\) first$"):
        env.step(np.zeros(64, np.float32))
    env.reset(seed=0)
    env.loop.done, env.loop.end_reason = True, "bin empty"  # as the loop marks a finished episode
    with pytest.raises(EnvStateError, match=r"after the episode ended \(bin empty\); call reset\(\)$"):
        env.step(np.zeros(64, np.float32))
    env.reset(seed=0)  # a reset starts over
    info = env.step(np.zeros(64, np.float32))[4]
    assert info["cycle"] == 1
    # the episode's accounting is the bench's (one Episode object): same record of the cycle
    s = env.summary()
    assert s["cycles"] == 1 and s["end_reason"] == info["end_reason"]
    assert [a["outcome"] for a in s["attempts"]] == [info["attempt"]["outcome"]]
    assert s["objects_placed"] == (info["attempt"]["outcome"] == "success")
    env.close()
    with pytest.raises(EnvStateError, match=r"summary\(\) called before reset\(\) or after close\(\)"):
        env.summary()


def test_max_episode_steps_is_the_cycle_limit():
    """One source for the cycle limit: gym.make's max_episode_steps (default: the paper's 30) decides."""
    import gymnasium as gym

    from grare_sim.gym_env.pick_env import GraRePickEnv
    from grare_sim.loop.episode import MAX_CYCLES

    assert gym.spec("GraRePick-v0").max_episode_steps == MAX_CYCLES == 30
    for steps, want in ((None, MAX_CYCLES), (50, 50)):
        env = gym.make("GraRePick-v0", suite="smoke", **({} if steps is None else {"max_episode_steps": steps}))
        try:
            env.reset(seed=0)
            assert env.spec.max_episode_steps == want and env.unwrapped.loop.max_cycles > want  # the loop never cuts first
        finally:
            env.close()
    env = gym.make("GraRePick-v0", suite="smoke", scene_index=1, max_episode_steps=1)
    try:
        obs, _ = env.reset(seed=0)
        _, _, terminated, truncated, _ = env.step(obs["confidences"].astype("float32").clip(-1, 1))
        assert truncated or terminated  # one step allowed: the TimeLimit ends it (or the scene cleared)
        assert truncated or env.unwrapped.loop.done
    finally:
        env.close()
    direct = GraRePickEnv(suite="smoke")
    try:
        direct.reset(seed=0)
        assert direct.loop.max_cycles == MAX_CYCLES  # built without gym.make: the paper's limit
    finally:
        direct.close()
