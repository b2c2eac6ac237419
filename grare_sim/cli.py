"""``grare-sim`` command line: one subcommand per capability."""

from __future__ import annotations

import argparse
import sys

import grare_sim
from grare_sim.errors import GrareSimError


def _add_common(p, detector=True, suite="paper10", seed=True):
    if detector:
        p.add_argument("--detector", default="antipodal", help="frozen grasp detector (default: antipodal)")
    if suite is not None:
        p.add_argument("--suite", default=suite, help=f"scene suite from envs/*.toml (default: {suite})")
    if seed:
        p.add_argument("--seed", type=int, default=0, help="base seed of scenes and noise (default: 0)")


def cmd_assets(args) -> int:
    from grare_sim.sim import objects

    ids = objects.list_objects(args.split)
    objects.build_objects(ids, progress=True)
    return 0


def cmd_scene(args) -> int:
    from grare_sim.sim.render import render_scene_png
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import recipe

    r = recipe(args.suite, args.index, args.seed)
    scene = build_scene(r, progress=True)
    info = scene.info
    print(f"scene {r.suite}/{r.index} seed {r.seed}: {r.difficulty}, {r.mode}, {len(r.object_ids)} objects "
          f"({', '.join(r.object_ids)})")
    print(f"settled in {info['settle_time']:.2f} s sim, max penetration {info['max_penetration'] * 1e3:.2f} mm, "
          f"outside bin: {info['outside_bin']}")
    if args.png:
        render_scene_png(scene, args.png)
        print(f"wrote {args.png}")
    return 0


def _detector(args):
    from grare_sim.detectors.base import make_detector

    kw = {}
    if getattr(args, "max_candidates", None):
        kw["max_candidates"] = args.max_candidates
    return make_detector(args.detector, **kw)


def cmd_eval(args) -> int:
    from grare_sim.evaluate import average_over_splits, evaluate_suite, format_table, write_json
    from grare_sim.ordering import make_order, parse_orders

    names = parse_orders(args.orders)
    det = _detector(args)
    orders = {n: make_order(n, seed=args.seed, detector=args.detector, checkpoint=args.checkpoint, lam=args.lam)
              for n in names}
    results = []
    for suite in [s.strip() for s in args.suite.split(",") if s.strip()]:
        res = evaluate_suite(suite, det, orders, args.frames, args.seed, progress=not args.quiet)
        print(format_table(res))
        results.append(res)
    payload = {"version": grare_sim.__version__, "detector": args.detector, "seed": args.seed,
               "lambda": args.lam, "suites": results}
    if len(results) > 1:
        payload["average"] = average_over_splits(results)
        print("Average AP: " + ", ".join(f"{n} {v['AP']:.2f}" for n, v in payload["average"].items()))
    if args.json:
        write_json(args.json, payload)
        print(f"wrote {args.json}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="grare-sim", description="GraRe grasp re-ranking benchmark in MuJoCo "
                                "(UR3 + Robotiq 2F-85 + D435 bin picking).")
    p.add_argument("--version", action="version", version=f"grare-sim {grare_sim.__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    a = sub.add_parser("assets", help="build (or check) the object library cache: meshes and convex parts")
    a.add_argument("--split", choices=["seen", "similar", "novel"], default=None, help="only one split")
    a.set_defaults(func=cmd_assets)

    s = sub.add_parser("scene", help="build and settle one scene of a suite; optionally render it to PNG")
    _add_common(s, detector=False)
    s.add_argument("--index", type=int, default=1, help="1-based scene index in the suite")
    s.add_argument("--png", default=None, help="write an overview + wrist-camera image here")
    s.set_defaults(func=cmd_scene)

    e = sub.add_parser("eval", help="offline ranking metrics (GraspNet AP, DS@K, top-K) of orderings")
    _add_common(e, suite="test-seen")
    e.add_argument("--frames", type=int, default=30, help="frames to evaluate per suite")
    e.add_argument("--orders", default="detector,oracle,random", help="comma list of detector,grare,oracle,random")
    e.add_argument("--checkpoint", default=None, help="GraRe checkpoint (default: policies/grare-<detector>.pt)")
    e.add_argument("--lam", type=float, default=1.0, help="score-fusion weight lambda (paper: 1.0)")
    e.add_argument("--max-candidates", type=int, default=None, help="detector candidate budget")
    e.add_argument("--json", default=None, help="write the figures to this JSON file")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_eval)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except GrareSimError as exc:
        print(f"grare-sim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("grare-sim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
