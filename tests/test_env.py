"""GraRePick-v0: registration, check_env, seeded determinism, vector envs."""

import gymnasium as gym
import numpy as np
import pytest

import grare_sim  # noqa: F401
from grare_sim.errors import ConfigError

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
    assert "privileged_labels" in gym.make("GraRePick-v0", **KW).reset(seed=3)[1]


def test_async_vector_env_runs_two_copies():
    # spawn: a forked child would inherit this process's GL contexts and torch threads
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make("grare_sim:GraRePick-v0", **KW)] * 2, context="spawn")
    obs, infos = envs.reset(seed=[0, 1])
    assert obs["rgb"].shape == (2, 480, 640, 3)
    obs, rew, term, trunc, infos = envs.step(np.zeros((2, 64), np.float32))
    assert rew.shape == (2,)
    envs.close()
