"""Closed-loop benchmark (issue #5): per-cycle medians of render, detect, order, filter, IK
and planning (with plans and retries per cycle), and simulated execution time against wall
time (real-time factor).

    python benchmarks/bench_loop.py [--suite paper10] [--scenes 1,5,9] [--order detector] [--cycles 6]
"""

import argparse
import time

import numpy as np

import grare_sim  # noqa: F401
from grare_sim.detectors.base import make_detector
from grare_sim.episode import PickLoop
from grare_sim.ordering import make_order
from grare_sim.sim.scene import build_scene
from grare_sim.sim.suites import recipe


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="paper10")
    ap.add_argument("--scenes", default="1,5,9")
    ap.add_argument("--order", default="detector")
    ap.add_argument("--detector", default="antipodal")
    ap.add_argument("--planner", default="rrtstar")
    ap.add_argument("--cycles", type=int, default=6, help="cycles per scene")
    args = ap.parse_args()
    det = make_detector(args.detector)
    pol = make_order(args.order, detector=args.detector)
    rows = []
    for idx in [int(x) for x in args.scenes.split(",")]:
        loop = PickLoop(build_scene(recipe(args.suite, idx, 0)), det, planner=args.planner, seed=0,
                        max_cycles=args.cycles)
        while not loop.done:
            obs = loop.observe()
            t = time.perf_counter()
            s = pol.score(obs.frame, obs.candidates, obs.labels)
            rec = loop.attempt(obs, s, order_seconds=time.perf_counter() - t)
            tm = rec.timings
            compute = sum(tm.get(k, 0.0) for k in ("render", "detect", "order", "filter", "ik", "plan"))
            rows.append({**{k: tm.get(k, 0.0) for k in ("render", "detect", "label", "order", "filter", "ik",
                                                       "plan", "execute_wall", "execute_sim")},
                         "compute": compute, "plans": rec.plans, "retries": rec.retries})
        loop.close()
    print(f"{len(rows)} cycles on {args.suite} scenes {args.scenes} ({args.detector}, {args.order}, "
          f"{args.planner}); medians per cycle:")
    for k in ("render", "detect", "order", "filter", "ik", "plan", "compute", "label"):
        print(f"  {k:<14} {np.median([r[k] for r in rows]) * 1e3:8.1f} ms")
    print(f"  plans/cycle    {np.median([r['plans'] for r in rows]):8.1f}   retries/cycle "
          f"{np.mean([r['retries'] for r in rows]):.2f} (mean)")
    exe = [r for r in rows if r["execute_wall"] > 0]
    if exe:
        sim = np.array([r["execute_sim"] for r in exe])
        wall = np.array([r["execute_wall"] for r in exe])
        print(f"  execution      {np.median(sim):.2f} s simulated in {np.median(wall):.2f} s wall: "
              f"{np.median(sim / wall):.1f}x real time")
    print("(compute = everything but execution and the privileged labels: target <= 1 s; "
          "execution target >= 10x real time)")


if __name__ == "__main__":
    main()
