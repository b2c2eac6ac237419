"""One bench episode in physics, in whichever process runs it (``grare-sim bench``'s worker side).

The detector and the orders are built once per process; every episode restarts the order from
the episode's seed and runs the loop until its :class:`~grare_sim.loop.Episode` ends.
"""

from __future__ import annotations

import os
import time
import zlib
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from grare_sim.bench.config import BenchConfig
    from grare_sim.bench.run import EpisodeTask

_WORKER_CACHE: dict = {}


def scene_seed(base: int, scene_index: int, episode: int) -> int:
    """Scene seed of one episode: shared by every order (the pairing)."""
    return int(zlib.crc32(f"{base}/{scene_index}/{episode}".encode()) & 0x7FFFFFFF)


def _worker_init() -> None:
    import torch

    torch.set_num_threads(1)  # results must not depend on thread scheduling


def _pool_worker_init(parent: int) -> None:
    """A pool worker dies with its parent (a killed bench must not leave episodes running)."""
    _worker_init()
    if hasattr(os, "getppid"):
        try:
            import ctypes
            import signal

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG (Linux)
        except (OSError, AttributeError):
            pass
        import threading

        def watch():  # other systems, and a parent that died before prctl took effect
            while os.getppid() == parent:
                time.sleep(1.0)
            os._exit(1)

        threading.Thread(target=watch, daemon=True, name="grare-sim-parent-watch").start()


def _detector_key(cfg: BenchConfig) -> tuple:
    return ("detector", cfg.detector, cfg.max_candidates, cfg.robot, tuple(sorted(cfg.detector_kwargs.items())))


def _order_key(cfg: BenchConfig, order: str) -> tuple:
    return ("order", order, cfg.checkpoint, cfg.lam, cfg.masks)


def _components(cfg: BenchConfig) -> None:
    """The detector and every order, built once per process."""
    from grare_sim.detectors.base import for_robot, make_detector
    from grare_sim.orders import make_order

    key = _detector_key(cfg)
    if key not in _WORKER_CACHE:
        kwargs = for_robot(cfg.detector, cfg.detector_kwargs, cfg.robot)  # the robot's gripper, unless named
        _WORKER_CACHE[key] = make_detector(cfg.detector, max_candidates=cfg.max_candidates, **kwargs)
    for order in cfg.orders:
        okey = _order_key(cfg, order)
        cached = _WORKER_CACHE.get(okey)
        if cached is None or _stamp(cached) != _STAMPS.get(okey):  # a checkpoint rewritten since it loaded
            _WORKER_CACHE[okey] = cached = make_order(order, seed=cfg.seed, detector=cfg.detector,
                                                      checkpoint=cfg.checkpoint, lam=cfg.lam, masks=cfg.masks)
            _STAMPS[okey] = _stamp(cached)


_STAMPS: dict = {}  # order key -> (mtime, size) of the file it loaded, when it has a ``path``


def _stamp(order):
    path = getattr(order, "path", None)
    try:
        st = os.stat(path) if path else None
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size) if st else None


def prepare_scene(cfg: BenchConfig, scene_index: int, episode: int) -> bool:
    """Build what the scene-episode's episodes will load: its objects and its settled pile, into the
    cache. True when something was built (False: everything came from the cache)."""
    from grare_sim.sim.scene import build_scene, scene_cached
    from grare_sim.sim.suites import recipe

    r = recipe(cfg.suite, scene_index, scene_seed(cfg.seed, scene_index, episode))
    if scene_cached(r, robot=cfg.robot):
        return False
    build_scene(r, robot=cfg.robot)
    return True


def run_episode(cfg: BenchConfig, task: EpisodeTask, out_dir: str | None = None) -> dict:
    """Run one episode in physics and return its record (attempts included)."""
    from grare_sim.loop.pick_loop import PickLoop
    from grare_sim.orders import make_order
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import recipe
    from grare_sim.viz.recorder import make_recorder

    t0 = time.perf_counter()
    _components(cfg)
    detector = _WORKER_CACHE[_detector_key(cfg)]
    policy = _WORKER_CACHE[_order_key(cfg, task.order)]
    policy.reset([cfg.seed, task.scene_index, task.episode])  # e.g. the random order restarts from the episode's seed
    sseed = scene_seed(cfg.seed, task.scene_index, task.episode)
    scene = build_scene(recipe(cfg.suite, task.scene_index, sseed), robot=cfg.robot)
    rec_path = None
    if cfg.rerun and out_dir:
        rec_path = Path(out_dir) / "rerun" / f"{cfg.detector}-{task.order}-s{task.scene_index}-e{task.episode}.rrd"
        rec_path.parent.mkdir(parents=True, exist_ok=True)
    recorder = make_recorder(str(rec_path) if rec_path else None, scene=scene, model=scene.model)
    loop = PickLoop(scene, detector, planner=cfg.planner, seed=sseed, depth_noise=cfg.depth_noise,
                    on_step=recorder.log_physics if rec_path else None, max_cycles=cfg.max_cycles,
                    config=cfg.loop)
    det_order = make_order("detector")
    while not loop.done:
        obs = loop.observe()
        t = time.perf_counter()
        # only a privileged order (the oracle) is handed the labels (read, they are computed for every
        # candidate; the record labels only the executed one)
        scores = policy.score(obs.frame, obs.candidates, obs.labels_for(policy))
        order_s = time.perf_counter() - t
        if rec_path:
            recorder.log_observation(loop.cycle + 1, obs, {"detector": det_order.score(obs.frame, obs.candidates),
                                                           task.order: scores})
        # order_s is the whole ordering, GraRe's segmentation included (LAT counts it, as the paper's);
        # the segmentation's share is recorded beside it
        rec = loop.attempt(obs, scores, order_seconds=order_s)
        segment_s = getattr(policy, "timings", {}).get("segment")
        if segment_s is not None:
            rec.timings["segment"] = float(segment_s)
        if rec_path:
            recorder.log_selected(rec.cycle, obs, rec.executed_slot, task.order)
            recorder.log_attempt(rec.cycle, rec)
    recorder.close()
    summary = loop.summary()  # the episode's accounting: placed, left, pushed out, end reason, attempts
    loop.close()
    attempts = summary.pop("attempts")
    return {
        "key": task.key, "detector": cfg.detector, "order": task.order, "scene": task.scene_index,
        "episode": task.episode, "scene_seed": sseed, "difficulty": scene.recipe.difficulty,
        "objects": list(scene.recipe.object_ids), "objects_total": scene.num_objects,
        **summary, "wall_seconds": time.perf_counter() - t0,
        "sim_seconds": loop.executor.sim_time, "attempts": attempts,
        "rerun": str(rec_path) if rec_path else None,
    }
