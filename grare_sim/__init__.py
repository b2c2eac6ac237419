"""grare-sim: the GraRe grasp re-ranking experiment as a MuJoCo benchmark.

The public API is :data:`__all__`; everything else is internal and may move. Names load on first
use, so ``import grare_sim`` stays light (no MuJoCo or torch until something needs them)::

    import gymnasium as gym
    import grare_sim

    env = gym.make(grare_sim.ENV_ID, suite="smoke")
    det = grare_sim.make_detector("antipodal")
    order = grare_sim.make_order("grare")
"""

from __future__ import annotations

import ctypes.util
import os

from grare_sim.version import __version__


def _select_gl_backend() -> None:
    """Pick a headless MuJoCo GL backend before anything imports mujoco.

    Respects a user's MUJOCO_GL; otherwise EGL where libEGL exists, else OSMesa.
    """
    if "MUJOCO_GL" in os.environ:
        return
    if ctypes.util.find_library("EGL"):
        backend = "egl"
    elif ctypes.util.find_library("OSMesa"):
        backend = "osmesa"
    else:
        return  # leave MuJoCo's default (GLFW); rendering will say what is missing
    os.environ["MUJOCO_GL"] = backend
    os.environ.setdefault("PYOPENGL_PLATFORM", backend)


_select_gl_backend()


def _register_envs() -> None:
    try:
        import gymnasium
    except ImportError:  # gymnasium is a dependency; tolerate its absence at import time
        return
    from grare_sim.loop.episode import MAX_CYCLES

    if "GraRePick-v0" not in gymnasium.registry:
        gymnasium.register(id="GraRePick-v0", entry_point="grare_sim.gym_env.pick_env:GraRePickEnv",
                           max_episode_steps=MAX_CYCLES)


_register_envs()


#: Gymnasium id of the bin-picking env (registered on import).
ENV_ID = "GraRePick-v0"

# public name -> module it lives in (loaded on first attribute access)
_PUBLIC = {
    # the episode loop and the closed-loop protocol
    "PickLoop": "grare_sim.loop.pick_loop", "Episode": "grare_sim.loop.episode",
    "Observation": "grare_sim.loop.records", "AttemptRecord": "grare_sim.loop.records",
    "MAX_CYCLES": "grare_sim.loop.episode", "LoopConfig": "grare_sim.loop.config",
    "BenchConfig": "grare_sim.bench.config", "run_bench": "grare_sim.bench.run",
    # detectors and ordering policies (registries with entry points)
    "make_detector": "grare_sim.detectors", "available_detectors": "grare_sim.detectors",
    "register_detector": ("grare_sim.detectors", "register"), "Detector": "grare_sim.detectors",
    "make_order": "grare_sim.orders", "available_orders": "grare_sim.orders",
    "register_order": ("grare_sim.orders", "register"), "Order": "grare_sim.orders",
    "BaseOrder": "grare_sim.orders", "BASELINE": "grare_sim.orders",
    # robots, suites, scenes
    "RobotSpec": "grare_sim.robots", "register_robot": "grare_sim.robots", "get_robot": "grare_sim.robots",
    "UR3_2F85": "grare_sim.robots", "list_suites": "grare_sim.sim.suites", "load_suite": "grare_sim.sim.suites",
    "recipe": "grare_sim.sim.suites", "build_scene": "grare_sim.sim.scene",
    # candidate types and the offline evaluator
    "GraspCandidates": "grare_sim.types", "GraspLabels": "grare_sim.types", "RGBDFrame": "grare_sim.types",
    "FrameSource": "grare_sim.labelled_frames", "evaluate_suite": "grare_sim.evaluate",
    "predict_quality": "grare_sim.rerank.predict",
    # errors
    "GrareSimError": "grare_sim.errors", "ConfigError": "grare_sim.errors",
}

__all__ = ["__version__", "ENV_ID", *_PUBLIC]


def __getattr__(name: str):
    where = _PUBLIC.get(name)
    if where is None:
        raise AttributeError(f"module 'grare_sim' has no attribute {name!r}")
    import importlib

    module, attr = where if isinstance(where, tuple) else (where, name)
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
