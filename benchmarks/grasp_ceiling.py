"""Does any parallel-jaw grasp exist? Dense pose search on one object of a pile (issue #16).

Replays one closed-loop episode with an order up to the first attempt on OBJECT that fails (or
up to ``--cycle``), then labels a dense grid of 2F-85 poses on that object against the exact
scene (the same labeler as the loop): approach directions within ``--cone`` degrees of straight
down (a Fibonacci set), closing axes every 15 degrees about each, centres inside the object,
depths 10 / 20 / 30 mm, the jaws fully open. It prints the poses per label outcome, what the
detector offered in the same state, and the best achievable mu: when no pose reaches mu <= 0.4
(the paper's success), no detector can offer that object a good grasp in that state.

    python benchmarks/grasp_ceiling.py --suite paper10 --scene 10 --seed 0 --order oracle --object 5
"""

import argparse
import collections
import time

import numpy as np

import grare_sim  # noqa: F401
from grare_sim.detectors.base import make_detector
from grare_sim.labels.labeler import label_grasps
from grare_sim.loop.pick_loop import PickLoop
from grare_sim.orders import make_order
from grare_sim.bench.worker import scene_seed
from grare_sim.robots import robotiq_2f85 as G
from grare_sim.sim.scene import build_scene
from grare_sim.sim.suites import recipe
from grare_sim.types import GraspCandidates


def dense_poses(mesh, rng, cone_deg: float, directions: int, centres: int):
    """World rotations (K, 3, 3) (columns approach, closing, height), origins (K, 3), depths (K,)."""
    i = np.arange(directions) + 0.5
    cz = 1 - (1 - np.cos(np.radians(cone_deg))) * i / directions
    phi = np.pi * (1 + 5 ** 0.5) * i
    dirs = np.stack([np.sqrt(1 - cz ** 2) * np.cos(phi), np.sqrt(1 - cz ** 2) * np.sin(phi), -cz], 1)
    surf = mesh.sample(20 * centres)
    inner = mesh.centroid + 0.6 * (surf - mesh.centroid)
    cen = inner[rng.choice(len(inner), centres, replace=False)]
    R, T, D = [], [], []
    for a in dirs:
        ref = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
        y0 = np.cross(a, ref)
        y0 /= np.linalg.norm(y0)
        x0 = np.cross(a, y0)
        for th in np.radians(np.arange(0, 180, 15)):
            y = np.cos(th) * y0 + np.sin(th) * x0
            Rw = np.stack([a, y, np.cross(a, y)], 1)
            for c in cen:
                for d in (0.01, 0.02, 0.03):
                    R.append(Rw)
                    T.append(c - d * a)
                    D.append(d)
    return np.array(R), np.array(T), np.array(D)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--suite", default="paper10")
    ap.add_argument("--scene", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episode", type=int, default=0)
    ap.add_argument("--order", default="oracle")
    ap.add_argument("--object", type=int, required=True, help="scene object index to search")
    ap.add_argument("--cycle", type=int, default=0, help="stop before this cycle (default: the object's first failure)")
    ap.add_argument("--cone", type=float, default=75.0, help="largest approach tilt off straight down [deg]")
    ap.add_argument("--directions", type=int, default=160)
    ap.add_argument("--centres", type=int, default=24)
    args = ap.parse_args(argv)

    def replay(stop_before: int):
        """The loop and its observation before cycle ``stop_before`` (0: the object's first failure)."""
        sseed = scene_seed(args.seed, args.scene, args.episode)
        scene = build_scene(recipe(args.suite, args.scene, sseed))
        order = make_order(args.order)
        order.reset([args.seed, args.scene, args.episode])
        loop = PickLoop(scene, make_detector("antipodal"), seed=sseed)
        obs = loop.observe()
        while not loop.done and not (stop_before and loop.cycle + 1 >= stop_before):
            r = loop.attempt(obs, order.score(obs.frame, obs.candidates, obs.labels))
            print(f"cycle {r.cycle}: {r.outcome} (object {r.object})")
            if not stop_before and r.object == args.object and r.outcome != "success":
                return r.cycle, None, None, None
            obs = loop.observe()
        return loop.cycle + 1, scene, loop, obs

    cycle = args.cycle
    if not cycle:
        cycle = replay(0)[0]
        print(f"first failure on object {args.object}: cycle {cycle}; replaying to the state before it")
    _, scene, loop, obs = replay(cycle)
    if args.object not in loop.remaining():
        print(f"object {args.object} is not in the grasping bin any more")
        return 1
    geo = scene.geometry(loop.data, objects=sorted(loop.remaining()))
    lab = obs.labels
    on = lab.object_id == args.object
    print(f"\nstate before cycle {loop.cycle + 1}: detector offers {on.sum()} of {len(lab.mu)} candidates on object "
          f"{args.object}, mu " + str(sorted(collections.Counter(np.round(lab.mu[on], 1)).items())))
    R, T, D = dense_poses(geo.object_meshes[args.object], np.random.default_rng(0), args.cone, args.directions,
                          args.centres)
    Tc = obs.frame.T_world_cam
    cands = GraspCandidates(rotations=np.einsum("ji,njk->nik", Tc[:3, :3], R), translations=(T - Tc[:3, 3]) @ Tc[:3, :3],
                            widths=np.full(len(D), G.MAX_WIDTH), heights=np.full(len(D), 0.02), depths=D,
                            scores=np.zeros(len(D)))
    t = time.perf_counter()
    mu, coll, empty = [], [], []
    for s in range(0, len(D), 20000):
        lb = label_grasps(cands.subset(np.arange(s, min(s + 20000, len(D)))), Tc, geo)
        mu.append(lb.mu)
        coll.append(lb.collision)
        empty.append(lb.empty)
    mu, coll, empty = np.concatenate(mu), np.concatenate(coll), np.concatenate(empty)
    print(f"dense search: {len(D)} poses ({args.directions} approaches within {args.cone:g} deg x 12 closing axes x "
          f"{args.centres} centres x 3 depths, jaws open), labelled in {time.perf_counter() - t:.0f} s")
    print(f"  collision {coll.sum()}, empty {empty.sum()}, no force closure {(~coll & ~empty & ~np.isfinite(mu)).sum()}")
    print("  force closure at mu: " + ", ".join(f"{m:g}: {n}" for m, n in sorted(collections.Counter(mu[np.isfinite(mu)]).items())))
    good = mu <= 0.4
    print(f"  mu <= 0.4 (success): {good.sum()} poses" + ("" if good.any() else " -> no grasp on this object succeeds"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
