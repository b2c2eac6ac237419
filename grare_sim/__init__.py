"""grare-sim: the GraRe grasp re-ranking experiment as a MuJoCo benchmark."""

from __future__ import annotations

import ctypes.util
import os

__version__ = "0.1.0"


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
    from grare_sim.protocol import MAX_CYCLES

    if "GraRePick-v0" not in gymnasium.registry:
        gymnasium.register(id="GraRePick-v0", entry_point="grare_sim.gym_env.pick_env:GraRePickEnv",
                           max_episode_steps=MAX_CYCLES)


_register_envs()
