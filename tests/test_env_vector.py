"""Vector envs with Gymnasium's default start method (fork on Linux) in a process that has rendered.

The hang this guards against blocked forever, so each check runs in a child
process under a timeout and kills the child's whole process group on expiry.
"""

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import grare_sim  # noqa: F401

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="fork is the default start method on Linux only")


def _run(script: str, timeout: float) -> str:
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the forked workers too
        out, _ = proc.communicate()
        pytest.fail(f"hung for {timeout} s; output so far:\n{out}")
    assert proc.returncode == 0, out
    return out


def test_async_vector_env_after_an_env_rendered_in_the_parent():
    # The order users follow: make one env, reset, step, close it; then vectorise with the default
    # context. A second env stays open across the forks and must render the same pixels afterwards.
    out = _run("""
        import multiprocessing as mp
        import numpy as np
        import grare_sim, gymnasium as gym

        assert mp.get_start_method() == "fork", mp.get_start_method()
        KW = dict(suite="smoke", max_candidates=64)
        a = np.linspace(1, -1, 64).astype(np.float32)

        env = gym.make("grare_sim:GraRePick-v0", **KW)
        obs0, _ = env.reset(seed=0)
        obs1, r1, *_ = env.step(a)
        env.close()
        ref = gym.make("grare_sim:GraRePick-v0", **KW)
        ref.reset(seed=1)
        ref_obs = ref.step(a)[0]
        ref.close()
        kept = gym.make("grare_sim:GraRePick-v0", **KW)
        kept.reset(seed=1)

        envs = gym.vector.AsyncVectorEnv([lambda: gym.make("grare_sim:GraRePick-v0", **KW)] * 2)
        obs, _ = envs.reset(seed=[0, 1])
        assert np.array_equal(obs["depth"][0], obs0["depth"]) and np.array_equal(obs["rgb"][0], obs0["rgb"])
        obs, rew, term, trunc, _ = envs.step(np.stack([a, a]))
        assert np.array_equal(obs["depth"][0], obs1["depth"]) and rew[0] == r1, (rew, r1)
        envs.close()

        vec = gym.make_vec("GraRePick-v0", num_envs=2, vectorization_mode="async", **KW)
        assert type(vec).__name__ == "AsyncVectorEnv"
        obs, _ = vec.reset(seed=0)  # seeds 0 and 1
        assert np.array_equal(obs["confidences"][0], obs0["confidences"])
        obs, rew, *_ = vec.step(np.zeros((2, 64), np.float32))
        assert rew.shape == (2,)
        vec.close()

        after = kept.step(a)[0]  # its renderer was dropped before each fork and rebuilt now
        assert np.array_equal(after["depth"], ref_obs["depth"]) and np.array_equal(after["rgb"], ref_obs["rgb"])
        kept.close()
        print("VECTOR OK")
    """, timeout=420)
    assert "VECTOR OK" in out


def test_torch_runs_in_a_forked_child_after_parallel_work_in_the_parent():
    # GNU OpenMP's pool does not survive fork: without the child hook the child's first matmul hangs.
    out = _run("""
        import os
        import grare_sim.sim.forksafe  # noqa: F401  (imported by the env and the camera)
        import torch

        a = torch.randn(1500, 1500)
        expect = float((a @ a).sum())
        pid = os.fork()
        if pid == 0:
            got = float((a @ a).sum())
            os._exit(0 if abs(got - expect) <= 1e-3 * abs(expect) + 1.0 else 3)
        _, status = os.waitpid(pid, 0)
        assert os.waitstatus_to_exitcode(status) == 0, status
        print("TORCH OK")
    """, timeout=120)
    assert "TORCH OK" in out


def test_dropped_renderer_is_rebuilt_and_draws_the_same_pixels():
    from grare_sim.sim import forksafe, robot
    from grare_sim.sim.camera import WristCamera
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import recipe

    scene = build_scene(recipe("smoke", 1, 0))
    data = scene.make_data()
    cam = WristCamera(scene.model, robot.CAMERA, scene.geom_to_object)
    a = cam.render(data)
    forksafe.release_gl()  # what runs before a fork
    assert cam._renderer is None
    b = cam.render(data)
    cam.close()
    cam.close()  # closing twice is harmless
    for x, y in ((a.rgb, b.rgb), (a.depth, b.depth), (a.segmentation, b.segmentation)):
        assert np.array_equal(x, y)
