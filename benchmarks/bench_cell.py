"""Cell benchmark (issue #2): scene build + settle per difficulty, render time per frame,
sim steps per second of the full cell, and the one-off asset build time.

    python benchmarks/bench_cell.py [--suite paper10] [--seed 0] [--asset-build]

``--asset-build`` times a cold build of a few objects into a temporary cache.
"""

import argparse
import os
import tempfile
import time

import numpy as np

import grare_sim  # noqa: F401  (headless GL before mujoco)
import mujoco

from grare_sim.sim import robot
from grare_sim.sim.camera import DepthNoise, WristCamera
from grare_sim.sim.scene import build_scene
from grare_sim.sim.suites import load_suite, recipe


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="paper10")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--asset-build", action="store_true")
    args = ap.parse_args()
    suite = load_suite(args.suite)
    build = {}
    scenes = {}
    for i in range(1, suite.num_scenes + 1):
        r = recipe(args.suite, i, args.seed)
        t = time.perf_counter()
        s = build_scene(r, use_cache=False)  # settle for real, not from the pose cache
        build.setdefault(r.difficulty, []).append(time.perf_counter() - t)
        scenes[r.difficulty] = s
        print(f"scene {i:2d} {r.difficulty:<6} {len(r.object_ids):2d} objects: build+settle "
              f"{build[r.difficulty][-1]:.2f} s ({s.info['settle_time']:.2f} s sim, "
              f"{s.info['attempts']} drop(s)), max penetration {s.info['max_penetration'] * 1e3:.2f} mm")
    print("\nbuild + settle, median per difficulty:")
    for d, v in build.items():
        print(f"  {d:<6} {np.median(v):.2f} s  (n={len(v)})")
    s = scenes.get("hard") or next(iter(scenes.values()))
    data = s.make_data()
    cam = WristCamera(s.model, robot.CAMERA, s.geom_to_object, noise=DepthNoise())
    rng = np.random.default_rng(0)
    r = cam._renderer
    times = {"rgb": [], "depth": [], "seg": [], "frame (all + noise)": []}
    for _ in range(20):
        t = time.perf_counter(); r.update_scene(data, camera=cam.cam_id, scene_option=cam._option); r.render()
        times["rgb"].append(time.perf_counter() - t)
        r.enable_depth_rendering(); t = time.perf_counter(); r.update_scene(data, camera=cam.cam_id,
                                                                          scene_option=cam._option); r.render()
        times["depth"].append(time.perf_counter() - t); r.disable_depth_rendering()
        r.enable_segmentation_rendering(); t = time.perf_counter(); r.update_scene(data, camera=cam.cam_id,
                                                                                 scene_option=cam._option); r.render()
        times["seg"].append(time.perf_counter() - t); r.disable_segmentation_rendering()
        t = time.perf_counter(); cam.render(data, rng=rng); times["frame (all + noise)"].append(time.perf_counter() - t)
    print(f"\nrender 640x480 ({s.recipe.difficulty} scene, MUJOCO_GL={os.environ.get('MUJOCO_GL')}), median:")
    for k, v in times.items():
        print(f"  {k:<20} {np.median(v) * 1e3:.1f} ms")
    cam.close()
    for name, sc in scenes.items():
        d = sc.make_data()
        n = 2000
        t = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(sc.model, d)
        dt = time.perf_counter() - t
        print(f"sim steps/s, full cell ({name}, {sc.num_objects} objects): {n / dt:,.0f} "
              f"({n * sc.model.opt.timestep / dt:.1f}x real time)")
    if args.asset_build:
        from grare_sim.sim import objects

        with tempfile.TemporaryDirectory() as tmp:
            os.environ["GRARE_SIM_CACHE"] = tmp
            ids = ["proc/box/1", "proc/blob/1", "proc/cup/1", "ycb/025_mug", "ycb/005_tomato_soup_can"]
            for o in ids:
                t = time.perf_counter()
                objects.get_object(o)
                print(f"asset build (cold) {o:<28} {time.perf_counter() - t:.2f} s")


if __name__ == "__main__":
    main()
