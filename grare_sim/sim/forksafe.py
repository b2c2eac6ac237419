"""Rendering and thread pools that survive ``os.fork()``.

Gymnasium's ``AsyncVectorEnv`` forks its workers on Linux. Two things in a
parent that has already rendered and computed do not survive that:

* Mesa's software rasteriser (llvmpipe, behind both EGL and OSMesa here) runs
  in threads owned by the initialised EGL display. A forked child inherits the
  display but none of its threads, and its first render waits on them forever.
  Before a fork we free every renderer grare-sim holds and terminate the EGL
  display (when no other live context uses it); the parent and the child each
  build a fresh display and renderers on their next render. Pixels do not
  depend on which context drew them.
* GNU OpenMP's pool (torch's intra-op threads, MKL) is not rebuilt in a forked
  child either: its first parallel op hangs. The child runs torch with one
  thread, as torch's own DataLoader workers do.

Only ``os.fork`` (and so ``multiprocessing``'s fork context) runs these hooks;
``subprocess`` and the spawn / forkserver contexts do not need them.
"""

from __future__ import annotations

import os
import sys
import weakref

_OWNERS: weakref.WeakSet = weakref.WeakSet()  # objects with drop_renderer()


def track(owner) -> None:
    """Have ``owner.drop_renderer()`` called before every fork (held weakly)."""
    _OWNERS.add(owner)


def _live_egl_contexts(egl) -> int:
    import gc

    cls = getattr(egl, "GLContext", None)
    if cls is None:
        return 0
    # type(), not isinstance(): isinstance reads __class__, which some lazy modules turn into warnings
    return sum(1 for o in gc.get_objects() if issubclass(type(o), cls) and getattr(o, "_context", None))


def release_gl() -> bool:
    """Free grare-sim's renderers and the EGL display; True when the display was released.

    Called before every fork; also safe to call by hand. Renderers rebuild lazily.
    """
    for owner in list(_OWNERS):
        try:
            owner.drop_renderer()
        except Exception:  # a context current in another thread: leave it, the fork goes on
            pass
    egl = sys.modules.get("mujoco.egl")
    terminate = getattr(egl, "_terminate_display", None)
    if terminate is None or getattr(egl, "EGL_DISPLAY", None) is None:
        return False
    if _live_egl_contexts(egl):  # someone else's renderer still draws on this display
        return False
    terminate()  # mujoco re-initialises the display on its next context
    return True


def _after_fork_in_child() -> None:
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def _before_fork() -> None:
    try:
        release_gl()
    except Exception:  # never block a fork; the child then renders as it would have
        pass


os.register_at_fork(before=_before_fork, after_in_child=_after_fork_in_child)
