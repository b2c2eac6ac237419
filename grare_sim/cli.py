"""``grare-sim`` command line: one subcommand per capability."""

from __future__ import annotations

import argparse
import sys

import grare_sim
from grare_sim.errors import GrareSimError
from grare_sim.perception import DEFAULT_MASKS, MASK_PROVIDERS
from grare_sim.protocol import MAX_CYCLES


def _add_common(p, detector=True, suite="paper10", seed=True):
    if detector:
        p.add_argument("--detector", default="antipodal", help="frozen grasp detector: antipodal (built in, default), gn, sbg, eg (the paper's, with "
                       "their published weights), cgn (optional) or one registered through the grare_sim.detectors "
                       "entry points")
    if suite is not None:
        p.add_argument("--suite", default=suite, help=f"scene suite from envs/*.toml (default: {suite})")
    if seed:
        p.add_argument("--seed", type=int, default=0, help="base seed of scenes and noise (default: 0)")


def _add_detector_kwargs(p) -> None:
    p.add_argument("--detector-kwargs", default=None, metavar="K=V[,K=V]",
                   help="the detector's own options, e.g. checkpoint=PATH for gn, sbg, eg (its published weights), "
                   "threads=1, camera=kinect")


def _add_masks(p) -> None:
    p.add_argument("--masks", choices=MASK_PROVIDERS, default=DEFAULT_MASKS,
                   help=f"GraRe's object masks (default: {DEFAULT_MASKS}): own (the RGB-D segmenter, sees only the "
                   f"observation) or truth (the simulator's segmentation: privileged, an upper bound)")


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

    from grare_sim.errors import ConfigError

    kw = _detector_kwargs(args)
    if getattr(args, "max_candidates", None) is not None:
        if "max_candidates" in kw:
            raise ConfigError("--detector-kwargs cannot set 'max_candidates': use --max-candidates")
        kw["max_candidates"] = args.max_candidates
    return make_detector(args.detector, **kw)


def _detector_kwargs(args) -> dict:
    from grare_sim.detectors.base import parse_detector_kwargs

    return parse_detector_kwargs(getattr(args, "detector_kwargs", None))


def _check_eval_args(args) -> None:
    """Every eval option checked before any work starts (one line each)."""
    import math

    from grare_sim.errors import ConfigError
    from grare_sim.sim.suites import list_suites, load_suite

    if args.frames < 1:
        raise ConfigError(f"--frames must be at least 1 (frames evaluated per suite), got {args.frames}")
    if args.max_candidates is not None and not 1 <= args.max_candidates <= 1024:
        raise ConfigError(f"--max-candidates must be in 1-1024, got {args.max_candidates}")
    if not (math.isfinite(args.lam) and 0.0 <= args.lam <= 1.0):
        raise ConfigError(f"--lam must be a number in [0, 1] (the fusion weight), got {args.lam}")
    if not 0 <= args.seed < 2**31:
        raise ConfigError(f"--seed must be an integer in 0-{2**31 - 1}, got {args.seed}")
    if args.lams:
        _float_list(args.lams, "--lams")
    suites = [x.strip() for x in args.suite.split(",") if x.strip()]
    if not suites:
        raise ConfigError(f"--suite is empty; valid choices: {', '.join(list_suites())}")
    for name in suites:
        load_suite(name)


def cmd_eval(args) -> int:
    from grare_sim.evaluate import average_over_splits, evaluate_suite, format_table, write_json
    from grare_sim.orders.base import make_order, parse_orders

    _check_eval_args(args)
    names = parse_orders(args.orders)
    if args.card:
        _card_order(names)
    det = _detector(args)
    context = dict(seed=args.seed, detector=args.detector, checkpoint=args.checkpoint, lam=args.lam, masks=args.masks)
    orders = {n: make_order(n, **context) for n in names}
    for policy in orders.values():
        policy.preflight()
    if args.lams:
        import copy

        swept = [n for n, p in orders.items() if hasattr(p, "lam")] or _fusion_orders()[:1]
        for name in swept:
            base = orders.get(name) or make_order(name, **context)
            for lam in _float_list(args.lams, "--lams"):
                variant = copy.copy(base)  # shares the model; only the fusion weight differs
                variant.lam = lam
                orders[f"{name}@{lam:g}"] = variant
    results = []
    for suite in [s.strip() for s in args.suite.split(",") if s.strip()]:
        res = evaluate_suite(suite, det, orders, args.frames, args.seed, progress=not args.quiet, labels=args.labels)
        print(format_table(res))
        results.append(res)
    payload = {"version": grare_sim.__version__, "detector": args.detector, "seed": args.seed,
               "detector_kwargs": _detector_kwargs(args), "lambda": args.lam, "labels": args.labels,
               "masks": args.masks, "suites": results}
    if len(results) > 1:
        payload["average"] = average_over_splits(results)
        print("Average AP: " + ", ".join(f"{n} {v['AP']:.2f}" for n, v in payload["average"].items()))
        from grare_sim.evaluate import format_paired, paired_offline

        payload["paired_average"] = paired_offline(results, seed=args.seed)
        print("\n".join(format_paired(payload["paired_average"], "all suites pooled")))
    if args.json:
        write_json(args.json, payload)
        print(f"wrote {args.json}")
    if args.plots:
        from grare_sim.viz.figures import eval_figures

        print("wrote " + ", ".join(str(f) for f in eval_figures(payload, args.plots)))
    if args.card:
        _record_card(args, orders, _card_order(names), results, payload.get("average"))
    return 0


def _fusion_orders() -> list:
    """Registered orders with a fusion weight ``lam`` (what ``--lams`` sweeps)."""
    from grare_sim.orders.base import orders_where
    from grare_sim.registry import options

    return orders_where(lambda factory: "lam" in options(factory))


def _card_order(names: list) -> str:
    """The first order of ``names`` with a model card (``--card`` records its test AP)."""
    from grare_sim.errors import ConfigError
    from grare_sim.orders.base import BASELINE, order_factory, orders_where

    carded = [n for n in names if getattr(order_factory(n), "model_card", False)]
    if carded:
        return carded[0]
    known = orders_where(lambda factory: getattr(factory, "model_card", False))
    example = f" (e.g. {','.join(dict.fromkeys([BASELINE, *names, known[0]]))})" if known else ""
    raise ConfigError(f"--card records the test AP of an order with a model card: add "
                      f"{' or '.join(known) or 'one'} to --orders{example}")


def _record_card(args, orders, subject, results, average) -> None:
    """Write the measured AP into the model card beside the evaluated checkpoint."""
    from grare_sim.evaluate import ap_by_split, gap_roles
    from grare_sim.rerank.checkpoint import record_test_ap

    ap = ap_by_split(results, average)
    cmd = (f"grare-sim eval --detector {args.detector} --suite {args.suite} --frames {args.frames} "
           f"--seed {args.seed} --orders {args.orders} --lam {args.lam:g}")
    if args.lams:
        cmd += f" --lams {args.lams}"
    if args.checkpoint:
        cmd += f" --checkpoint {args.checkpoint}"
    if args.max_candidates:
        cmd += f" --max-candidates {args.max_candidates}"
    if args.detector_kwargs:
        cmd += f" --detector-kwargs {args.detector_kwargs}"
    if args.labels != "graspnet":
        cmd += f" --labels {args.labels}"
    cmd += f" --masks {args.masks}"  # always: the AP depends on which masks GraRe saw
    card = record_test_ap(orders[subject].path, ap, cmd, gap=gap_roles(orders, subject))
    print(f"wrote the test AP into {card}")


def _int_list(text: str, option: str) -> tuple:
    from grare_sim.errors import ConfigError

    try:
        return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ConfigError(f"{option} takes a comma list of integers (e.g. 1,2,5), got {text!r}") from None


def _float_list(text: str, option: str) -> tuple:
    from grare_sim.errors import ConfigError

    try:
        vals = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        vals = ()
    if not vals or not all(0.0 <= v <= 1.0 for v in vals):  # also rejects nan
        raise ConfigError(f"{option} takes a comma list of numbers in [0, 1] (e.g. 0,0.5,1), got {text!r}")
    return vals


def cmd_bench(args) -> int:
    import json
    from pathlib import Path

    from grare_sim.protocol.run import BenchConfig, load_records, repair_run, run_bench
    from grare_sim.detectors.base import parse_detector_kwargs
    from grare_sim.errors import ConfigError
    from grare_sim.orders.base import parse_orders
    from grare_sim.report import format_tables, summarize_run, write_plots
    from grare_sim.rundir import dumps

    if args.repair:
        if not args.out:
            raise ConfigError("--repair needs the run directory: --out runs/NAME")
        recs, dropped = repair_run(Path(args.out))
        for p in recs.problems + recs.in_flight:
            print(f"{Path(args.out) / p.file}:{p.line}: {p.reason}")
        print(f"repaired {args.out}: {len(recs.episodes)} finished and {len(recs.errors)} errored episodes kept, "
              f"{dropped} line(s) moved to rejected.jsonl")
        return 0
    if args.episodes_per_scene < 1 or args.workers < 1:
        raise ConfigError("--episodes-per-scene and --workers must be at least 1")
    cfg = BenchConfig(detector=args.detector, suite=args.suite, orders=tuple(parse_orders(args.orders)),
                      seed=args.seed, episodes_per_scene=args.episodes_per_scene,
                      scenes=_int_list(args.scenes, "--scenes") if args.scenes else (),
                      planner=args.planner, depth_noise=not args.no_noise, max_candidates=args.max_candidates,
                      detector_kwargs=parse_detector_kwargs(args.detector_kwargs), checkpoint=args.checkpoint, lam=args.lam, masks=args.masks, rerun=args.rerun,
                      max_cycles=args.max_cycles)
    out = Path(args.out or f"runs/{cfg.detector}-{cfg.suite}-s{cfg.seed}")
    run_bench(cfg, out, workers=args.workers, progress=not args.quiet,
              log=lambda m: print(m, file=sys.stderr), backend=args.backend, address=args.address)
    recs = load_records(out)
    summary = summarize_run(recs.config, recs.episodes, errors=recs.errors, skipped=recs.skipped())
    print(format_tables(summary))
    files = write_plots(summary, recs.episodes, out) if recs.episodes else []
    print(f"results in {out}/ ({', '.join(f.name for f in files) or 'no plots: no episode finished'})")
    if args.json:
        Path(args.json).write_text(dumps(summary, indent=2))
        print(f"wrote {args.json}")
    return 0 if recs.episodes else 1


def cmd_report(args) -> int:
    from pathlib import Path

    from grare_sim.protocol.run import load_records
    from grare_sim.errors import ConfigError
    from grare_sim.report import format_seed_table, format_tables, run_masks, summarize_run, write_plots

    runs = [load_records(Path(r)) for r in args.run]
    if len({(r.config["detector"], r.config["suite"], tuple(r.config["orders"]), run_masks(r.config))
            for r in runs}) > 1:
        raise ConfigError("report pools runs of one detector, suite, order list and mask provider; these differ: "
                          + ", ".join(f"{p} ({r.config['detector']}, {r.config['suite']}, "
                                      f"{','.join(r.config['orders'])}, masks {run_masks(r.config)})"
                                      for p, r in zip(args.run, runs)))
    if len(runs) > 1:
        print(format_seed_table([(r.config, summarize_run(r.config, r.episodes)) for r in runs]))
        print()
    cfg = dict(runs[0].config, seed=",".join(str(r.config["seed"]) for r in runs))
    episodes = [e for r in runs for e in r.episodes]
    skipped: dict = {}
    for r in runs:
        for k, n in r.skipped().items():
            skipped[k] = skipped.get(k, 0) + n
    summary = summarize_run(cfg, episodes, errors=[e for r in runs for e in r.errors], skipped=skipped)
    print(format_tables(summary))
    if not episodes:
        print("no plots: no episode finished")
        return 1
    files = write_plots(summary, episodes, Path(args.run[0]) if len(runs) == 1 else Path(args.plots))
    print("wrote " + ", ".join(str(f) for f in files))
    return 0


def cmd_view(args) -> int:
    from pathlib import Path

    from grare_sim.errors import ConfigError
    from grare_sim.viz.viewer import combine_scene, view

    target = Path(args.target)
    if target.is_dir():
        if args.scene is None:
            raise ConfigError(f"{target} is a run directory: name the scene to open with --scene N "
                              f"(or pass one .rrd file from {target}/rerun/)")
        path = combine_scene(target, args.scene, args.episode)
        print(f"wrote {path} (every order's episode of scene {args.scene}, side by side)")
        view(path)
        return 0
    if not target.is_file():
        raise ConfigError(f"no such recording or run directory {args.target!r}; "
                          f"bench --rerun writes them under runs/NAME/rerun/")
    if args.scene is not None:
        raise ConfigError("--scene needs a run directory, not a .rrd file")
    view(target)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="grare-sim", description="GraRe grasp re-ranking benchmark in MuJoCo "
                                "(UR3 + Robotiq 2F-85 + D435 bin picking).")
    p.add_argument("--version", action="version", version=f"grare-sim {grare_sim.__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    from grare_sim.rerank import commands as rerank_commands
    from grare_sim import probe

    from grare_sim.orders.base import available_orders

    order_names = ",".join(available_orders())  # built-ins and entry points
    rerank_commands.add_parsers(sub)
    probe.add_parser(sub)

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
    e.add_argument("--orders", default="detector,oracle,random",
                   help=f"comma list of {order_names} (default: detector,oracle,random)")
    e.add_argument("--checkpoint", default=None, help="GraRe checkpoint (default: policies/grare-<detector>.pt)")
    e.add_argument("--lam", type=float, default=1.0, help="score-fusion weight lambda (paper: 1.0)")
    e.add_argument("--lams", default=None, help="also evaluate GraRe at these fusion weights, e.g. 0,0.25,0.5,0.75,1")
    _add_masks(e)
    e.add_argument("--labels", choices=("graspnet", "pad"), default="graspnet",
                   help="label mode of the oracle, DS@K and top-K: graspnet (the official evaluator's, default) "
                   "or pad (the 2F-85's pads); AP is always graspnet and AP[pad] pad")
    e.add_argument("--max-candidates", type=int, default=None, help="detector candidate budget")
    _add_detector_kwargs(e)
    e.add_argument("--json", default=None, help="write the figures to this JSON file")
    e.add_argument("--card", action="store_true",
                   help="write the measured AP into the model card beside the checkpoint of the evaluated "
                   "order that has one")
    e.add_argument("--plots", default=None, help="write the figures (ranking curves, AP@mu, per-scene AP gain, "
                   "lambda sweep) into this folder")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_eval)

    b = sub.add_parser("bench", help="the paper's closed-loop protocol: paired episodes, GSR / CR / MCF / LAT")
    _add_common(b)
    b.add_argument("--orders", default="detector,grare",
                   help=f"comma list of {order_names} (default: detector,grare)")
    b.add_argument("--episodes-per-scene", type=int, default=1, help="episodes per scene and order (default 1)")
    b.add_argument("--scenes", default=None, help="comma list of 1-based scene indices (default: all)")
    b.add_argument("--workers", type=int, default=2, help="local worker processes, or the CPUs of a local Ray "
                   "instance (default 2)")
    b.add_argument("--backend", default="local", choices=["local", "ray"], help="where episodes run: local "
                   "processes (default) or Ray tasks (pip install 'grare-sim[ray]')")
    b.add_argument("--address", default=None, help="with --backend ray: an existing Ray cluster "
                   "(e.g. auto, or ray://head:10001); default: a local instance")
    b.add_argument("--out", default=None, help="run directory (default runs/<detector>-<suite>-s<seed>); "
                   "rerunning with the same --out resumes")
    b.add_argument("--json", default=None, help="write the summary figures to this JSON file")
    b.add_argument("--planner", default="rrtstar", choices=["rrtstar", "rrtconnect"], help="OMPL planner (default: rrtstar, the paper's)")
    b.add_argument("--checkpoint", default=None, help="GraRe checkpoint (default: policies/grare-<detector>.pt)")
    b.add_argument("--lam", type=float, default=1.0, help="score-fusion weight lambda (paper: 1.0)")
    _add_masks(b)
    b.add_argument("--max-candidates", type=int, default=300, help="detector candidate budget (default 300)")
    _add_detector_kwargs(b)
    b.add_argument("--max-cycles", type=int, default=MAX_CYCLES, help=f"cycles per episode (default {MAX_CYCLES}, the paper's "
                   "stopping rule; fewer only for quick checks)")
    b.add_argument("--no-noise", action="store_true", help="exact depth (no D435 noise model)")
    b.add_argument("--rerun", action="store_true", help="write one Rerun .rrd per episode under the run dir")
    b.add_argument("--repair", action="store_true", help="only check and repair the run directory --out: keep "
                   "whole, unique, matching records, move the rest to rejected.jsonl (resuming does this too)")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=cmd_bench)

    r = sub.add_parser("report", help="re-print a bench run's tables and write its PNG plots")
    r.add_argument("run", nargs="+", help="run directory (runs/NAME); several (e.g. one per seed) are pooled")
    r.add_argument("--plots", default=".", help="where pooled plots go when several runs are given")
    r.set_defaults(func=cmd_report)

    v = sub.add_parser("view", help="open an episode's .rrd, or every order's episode of one scene of a run, "
                       "in the Rerun viewer")
    v.add_argument("target", help="a .rrd file written by bench --rerun, or a run directory (with --scene)")
    v.add_argument("--scene", type=int, default=None, help="run directory: the 1-based scene whose episodes "
                   "(one per order) open side by side")
    v.add_argument("--episode", type=int, default=0, help="run directory: which episode of the scene (default 0)")
    v.set_defaults(func=cmd_view)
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
