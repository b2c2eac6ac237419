"""``grare-sim`` command line: one subcommand per capability."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from grare_sim.version import __version__
from grare_sim.errors import GrareSimError, StorageError
from grare_sim.cli_options import add_common, add_detector_kwargs, add_lam, add_masks
from grare_sim.detectors.common import DEFAULT_MAX_CANDIDATES
from grare_sim.loop.episode import MAX_CYCLES
from grare_sim.planning.motion import DEFAULT_PLANNER, PLANNERS


def cmd_assets(args) -> int:
    from grare_sim.sim import objects

    ids = objects.list_objects(args.split)
    objects.build_objects(ids, progress=True)
    return 0


def cmd_scene(args) -> int:
    from grare_sim.sim.render import render_scene_png
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import recipe

    png = _png_path(args.png) if args.png is not None else None  # before the scene settles
    r = recipe(args.suite, args.index, args.seed)
    scene = build_scene(r, progress=True)
    info = scene.info
    print(f"scene {r.suite}/{r.index} seed {r.seed}: {r.difficulty}, {r.mode}, {len(r.object_ids)} objects "
          f"({', '.join(r.object_ids)})")
    print(f"settled in {info['settle_time']:.2f} s sim, max penetration {info['max_penetration'] * 1e3:.2f} mm, "
          f"outside bin: {info['outside_bin']}")
    if png is not None:
        before = _stamp(png)
        render_scene_png(scene, str(png))
        if _stamp(png) in (None, before):
            raise StorageError(f"--png {png} was not written (the image writer refused it)")
        print(f"wrote {png}")
    return 0


def _png_path(text: str):
    import cv2

    from grare_sim.errors import ConfigError
    from grare_sim.out_paths import check_out_file

    path = check_out_file(text, "--png")
    if not cv2.haveImageWriter(str(path)):
        raise ConfigError(f"--png {path}: no image writer for {path.suffix or 'a name without a suffix'!r}; "
                          f"valid choices: .png, .jpg, .bmp, .tif, .webp")
    return path


def _stamp(path):
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size, st.st_ino)


def _int_list(text: str, option: str) -> tuple:
    from grare_sim.errors import ConfigError

    try:
        out = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        out = ()
    if not out or any(not x.strip() for x in text.split(",")):
        raise ConfigError(f"{option} takes a comma list of integers (e.g. 1,2,5; leave it out for all), "
                          f"got {text!r}")
    return out


def _loop_config(args):
    """The loop's parameters: the defaults, a --loop-config file over them, --loop items over that."""
    from grare_sim.loop.config import DEFAULT_LOOP, LoopConfig

    base = LoopConfig.from_toml(args.loop_config) if args.loop_config else DEFAULT_LOOP
    return base.override(args.loop) if args.loop else base


def cmd_bench(args) -> int:
    from pathlib import Path

    from grare_sim.bench.config import BenchConfig
    from grare_sim.bench.run import repair_run, run_bench
    from grare_sim.rundir import load_records
    from grare_sim.detectors.base import parse_detector_kwargs
    from grare_sim.errors import ConfigError
    from grare_sim.orders.base import parse_orders
    from grare_sim.bench.report import format_tables, summarize_run, write_plots
    from grare_sim.rundir import dumps

    if args.out is not None and not args.out.strip():
        raise ConfigError("--out is empty; name a run directory (or leave the option out for "
                          "runs/<detector>-<suite>-s<seed>)")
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
                      scenes=_int_list(args.scenes, "--scenes") if args.scenes is not None else (),
                      planner=args.planner, depth_noise=not args.no_noise, max_candidates=args.max_candidates,
                      detector_kwargs=parse_detector_kwargs(args.detector_kwargs), checkpoint=args.checkpoint,
                      lam=args.lam, masks=args.masks, rerun=args.rerun,
                      max_cycles=args.max_cycles, protocol=args.protocol, loop=_loop_config(args),
                      **({"robot": args.robot} if args.robot else {}))
    out = Path(args.out or f"runs/{cfg.detector}-{cfg.suite}-s{cfg.seed}")
    if args.json is not None:
        from grare_sim.out_paths import check_out_file

        check_out_file(args.json, "--json")  # before any episode runs, not after
    run_bench(cfg, out, workers=args.workers, progress=not args.quiet,
              log=lambda m: print(m, file=sys.stderr), backend=args.backend, address=args.address)
    recs = load_records(out)
    summary = summarize_run(recs.config, recs.episodes, errors=recs.errors, skipped=recs.skipped())
    print(format_tables(summary))
    files = write_plots(summary, recs.episodes, out) if recs.episodes else []
    print(f"results in {out}/ ({', '.join(f.name for f in files) or 'no plots: no episode finished'})")
    if args.json is not None:
        from grare_sim.rundir import write_atomic

        try:
            write_atomic(Path(args.json), dumps(summary, indent=2))
        except StorageError as exc:
            raise StorageError(f"{exc}; every episode is recorded in {out}: `grare-sim report {out}` "
                               f"prints the tables") from None
        print(f"wrote {args.json}")
    return 0 if recs.episodes else 1


def cmd_report(args) -> int:
    from pathlib import Path

    from grare_sim.rundir import load_records
    from grare_sim.errors import ConfigError
    from grare_sim.bench.report import format_seed_table, format_tables, run_masks, summarize_run, write_plots

    _no_run_twice(args.run)
    if args.plots is not None:
        from grare_sim.out_paths import check_out_dir

        check_out_dir(args.plots, "--plots")
    runs = [load_records(Path(r)) for r in args.run]
    _same_run_once(args.run, runs)
    for path, r in zip(args.run, runs):  # every record left out, by file and line (as bench and --repair)
        _print_problems(Path(path), r)
    if len({(r.config["detector"], r.config["suite"], tuple(r.config["orders"]), run_masks(r.config))
            for r in runs}) > 1:
        raise ConfigError("report pools runs of one detector, suite, order list and mask provider; these differ: "
                          + ", ".join(f"{p} ({r.config['detector']}, {r.config['suite']}, "
                                      f"{','.join(r.config['orders'])}, masks {run_masks(r.config)})"
                                      for p, r in zip(args.run, runs)))
    from grare_sim.bench.report import run_protocol

    if len({run_protocol(r.config) for r in runs}) > 1:  # decisions on shared states are not episodes
        raise ConfigError("report pools runs of one protocol; these differ: "
                          + ", ".join(f"{p} ({run_protocol(r.config)})" for p, r in zip(args.run, runs))
                          + "; report each protocol's runs apart")
    from grare_sim.environment import differences

    for p, r in zip(args.run[1:], runs[1:]):  # another machine's or install's run is another instrument
        diff = differences(runs[0].config.get("environment"), r.config.get("environment"))
        if diff:
            raise ConfigError(f"report pools runs of one environment; {args.run[0]} and {p} differ in "
                              f"{', '.join(diff[:8])} (first / second)")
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
    if len(runs) == 1:
        out = Path(args.run[0])
    else:  # beside the runs, named after them (not the current directory, which it used to litter)
        first, last = Path(args.run[0]), Path(args.run[-1])
        out = Path(args.plots) if args.plots else first.parent / f"pooled-{first.name}-to-{last.name}"
    files = write_plots(summary, episodes, out)
    print("wrote " + ", ".join(str(f) for f in files))
    return 0


def _no_run_twice(paths: list) -> None:
    from grare_sim.errors import ConfigError

    seen: dict = {}
    for p in paths:
        real = Path(p).resolve()
        if real in seen:
            raise ConfigError(f"report got the run {p} twice (as {seen[real]} too): pooling it twice would count "
                              f"its episodes twice; name each run once")
        seen[real] = p


def _same_run_once(paths: list, runs: list) -> None:
    """Two directories holding one run (a copy): the same configuration hash, so the same episodes."""
    from grare_sim.errors import ConfigError
    from grare_sim.rundir import config_hash

    seen: dict = {}
    for p, r in zip(paths, runs):
        h = config_hash(r.config)
        if h in seen:
            raise ConfigError(f"report got one run twice: {seen[h]} and {p} hold the same configuration (hash {h}, "
                              f"seed {r.config['seed']}), so the same episodes; name each run once")
        seen[h] = p


def _print_problems(out: Path, recs, limit: int = 20) -> None:
    dropped = recs.problems + recs.in_flight
    for p in dropped[:limit]:
        print(f"grare-sim: {out / p.file}:{p.line}: {p.reason}", file=sys.stderr)
    if len(dropped) > limit:
        print(f"grare-sim: ... {len(dropped) - limit} more records left out of {out} "
              f"(`grare-sim bench --out {out} --repair` lists and moves them all)", file=sys.stderr)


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
    with open(target, "rb") as fh:
        head = fh.read(4)
    if not head.startswith(b"RRF"):  # Rerun's file header
        raise ConfigError(f"{target} is not a Rerun recording (it starts with {head!r}, not RRF); pass a .rrd file "
                          f"written by bench --rerun, or a run directory with --scene N")
    view(target)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="grare-sim", description="GraRe grasp re-ranking benchmark in MuJoCo "
                                "(UR3 + Robotiq 2F-85 + D435 bin picking).")
    p.add_argument("--version", action="version", version=f"grare-sim {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    from grare_sim.rerank import commands as rerank_commands
    from grare_sim import eval_command
    from grare_sim.probe import command as probe_command

    from grare_sim.orders.base import available_orders

    order_names = ",".join(available_orders())  # built-ins and entry points
    rerank_commands.add_parsers(sub)
    probe_command.add_parser(sub)

    a = sub.add_parser("assets", help="build (or check) the object library cache: meshes and convex parts")
    a.add_argument("--split", choices=["seen", "similar", "novel"], default=None, help="only one split")
    a.set_defaults(func=cmd_assets)

    s = sub.add_parser("scene", help="build and settle one scene of a suite; optionally render it to PNG")
    add_common(s, detector=False)
    s.add_argument("--index", type=int, default=1, help="1-based scene index in the suite")
    s.add_argument("--png", default=None, help="write an overview + wrist-camera image here")
    s.set_defaults(func=cmd_scene)

    eval_command.add_parser(sub, order_names)

    b = sub.add_parser("bench", help="the paper's closed-loop protocol: paired episodes, GSR / CR / MCF / LAT")
    add_common(b)
    b.add_argument("--orders", default="detector,grare",
                   help=f"comma list of {order_names} (default: detector,grare)")
    b.add_argument("--protocol", default="episodes", choices=["episodes", "paired-state"],
                   help="episodes (default, the paper's): each order runs its own episodes; paired-state: every "
                   "order decides from the same saved state each cycle (one observation, one execution per "
                   "distinct pick), the episode going on from one order's branch drawn at random")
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
    b.add_argument("--planner", default=DEFAULT_PLANNER, choices=PLANNERS,
                   help=f"OMPL planner of the grasp motion (default: {DEFAULT_PLANNER}, the paper's); the transfer "
                   "with the held object and the way back use the loop's transfer_planner (RRTConnect)")
    b.add_argument("--robot", default=None, help="registered robot spec (default: ur3_2f85, the UR3 + 2F-85, "
                   "as grare_sim.robots.DEFAULT_ROBOT); see docs/extending.md")
    b.add_argument("--checkpoint", default=None, help="GraRe checkpoint (default: policies/grare-<detector>.pt)")
    add_lam(b)
    add_masks(b)
    b.add_argument("--max-candidates", type=int, default=DEFAULT_MAX_CANDIDATES,
                   help=f"detector candidate budget (default {DEFAULT_MAX_CANDIDATES})")
    add_detector_kwargs(b)
    b.add_argument("--max-cycles", type=int, default=MAX_CYCLES,
                   help=f"cycles per episode (default {MAX_CYCLES}, the paper's stopping rule; fewer only for "
                   "quick checks)")
    b.add_argument("--loop", action="append", default=[], metavar="KEY=VALUE",
                   help="set one of the loop's parameters (repeatable; e.g. --loop max_ik_tries=20); the names, "
                   "defaults and units are in docs/cell.md and grare_sim.loop.config.LoopConfig")
    b.add_argument("--loop-config", default=None, metavar="FILE.toml",
                   help="the loop's parameters from a TOML file of key = value lines (--loop items apply on top)")
    b.add_argument("--no-noise", action="store_true", help="exact depth (no D435 noise model)")
    b.add_argument("--rerun", action="store_true", help="write one Rerun .rrd per episode under the run dir")
    b.add_argument("--repair", action="store_true", help="only check and repair the run directory --out: keep "
                   "whole, unique, matching records, move the rest to rejected.jsonl (resuming does this too)")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=cmd_bench)

    r = sub.add_parser("report", help="re-print a bench run's tables and write its PNG plots")
    r.add_argument("run", nargs="+", help="run directory (runs/NAME); several (e.g. one per seed) are pooled")
    r.add_argument("--plots", default=None, help="where pooled plots go when several runs are given (default: "
                   "pooled-FIRST-to-LAST beside the first run)")
    r.set_defaults(func=cmd_report)

    d = sub.add_parser("doctor", help="is this machine the same instrument? rebuild each layer (objects, settling, "
                       "rendering, detector, GraRe, loop) and compare it with the golden reference, and the "
                       "installed packages with the lock")
    from grare_sim import doctor

    doctor.add_arguments(d)
    d.set_defaults(func=doctor.run)

    v = sub.add_parser("view", help="open an episode's .rrd, or every order's episode of one scene of a run, "
                       "in the Rerun viewer")
    v.add_argument("target", help="a .rrd file written by bench --rerun, or a run directory (with --scene)")
    v.add_argument("--scene", type=int, default=None, help="run directory: the 1-based scene whose episodes "
                   "(one per order) open side by side")
    v.add_argument("--episode", type=int, default=0, help="run directory: which episode of the scene (default 0)")
    v.set_defaults(func=cmd_view)

    from grare_sim import weights_command

    weights_command.add_parser(sub)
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
    except BrokenPipeError:  # the reader went away (``| head``): stop quietly, as other tools do
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error when Python flushes
        return 141


if __name__ == "__main__":
    sys.exit(main())
