"""``grare-sim probe``: its parser, option checks and handler."""

from __future__ import annotations

import os

from grare_sim.detectors.common import DEFAULT_DETECTOR
from grare_sim.errors import ConfigError
from grare_sim.probe.run import read_results, run_probe
from grare_sim.probe.tables import format_summary, selection, summarise


def add_parser(sub) -> None:
    """The ``probe`` subcommand."""
    p = sub.add_parser("probe", help="execute sampled candidates of offline frames in physics (grasp, lift 15 cm, "
                       "hold 2 s): label calibration, ROC AUC and physics AP per label mode")
    p.add_argument("--suite", default="test-seen,test-similar,test-novel",
                   help="comma list of suites (default: the three test splits)")
    p.add_argument("--frames", type=int, default=8, help="frames per suite (default 8), spread evenly over its "
                   "scenes (easy, medium, hard) while fewer than its scenes")
    p.add_argument("--detector", default=DEFAULT_DETECTOR, help=f"frozen grasp detector (default: {DEFAULT_DETECTOR})")
    p.add_argument("--detector-kwargs", default=None, metavar="K=V[,K=V]",
                   help="the detector's own options, e.g. checkpoint=PATH for gn, sbg, eg")
    p.add_argument("--seed", type=int, default=0, help="base seed of scenes, noise and the sample (default 0)")
    p.add_argument("--checkpoint", default=None, help="GraRe checkpoint (default: policies/grare-<detector>.pt)")
    p.add_argument("--top-k", type=int, default=50, help="ranks of each order probed in full (default 50, the AP's)")
    p.add_argument("--per-frame", type=int, default=24,
                   help="further grasps per frame, stratified by label class (default 24)")
    p.add_argument("--out", default=None, help="result file, JSONL, resumed if present "
                   "(default runs/probe-<detector>-s<seed>.jsonl)")
    p.add_argument("--report", action="store_true", help="only print the tables of --out")
    p.add_argument("--json", default=None, help="write the tables to this JSON file")
    p.add_argument("--quiet", action="store_true", help="no per-frame lines")
    p.set_defaults(func=cmd_probe)


def _check_args(args) -> list:
    from grare_sim.sim.suites import list_suites, load_suite

    if args.frames < 1:
        raise ConfigError(f"--frames must be at least 1 (frames probed per suite), got {args.frames}")
    if not 1 <= args.top_k <= 50:
        raise ConfigError(f"--top-k must be in 1-50 (ranks of the AP probed per order), got {args.top_k}")
    if args.per_frame < 0:
        raise ConfigError(f"--per-frame must be 0 or more, got {args.per_frame}")
    if not 0 <= args.seed < 2**31:
        raise ConfigError(f"--seed must be an integer in 0-{2**31 - 1}, got {args.seed}")
    suites = [x.strip() for x in args.suite.split(",") if x.strip()]
    if not suites:
        raise ConfigError(f"--suite is empty; valid choices: {', '.join(list_suites())}")
    for name in suites:
        load_suite(name)
    return suites


def cmd_probe(args) -> int:
    from grare_sim.detectors.base import parse_detector_kwargs

    suites = _check_args(args)
    out = args.out or os.path.join("runs", f"probe-{args.detector}-s{args.seed}.jsonl")
    if args.report:
        if not os.path.exists(out):
            raise ConfigError(f"--report: no result file {out}")
        records = read_results(out)
    else:
        records = run_probe(suites, args.frames, out=out, detector=args.detector, seed=args.seed,
                            top_k=args.top_k, per_frame=args.per_frame, checkpoint=args.checkpoint,
                            progress=not args.quiet, detector_kwargs=parse_detector_kwargs(args.detector_kwargs))
    summ = summarise(records, selection=selection(suites, args.frames))
    print(format_summary(summ))
    if args.json:
        from grare_sim.rundir import dumps

        with open(args.json, "w") as f:
            f.write(dumps(summ, indent=1))  # a table without both outcomes has nan AUC: null in strict JSON
        print(f"wrote {args.json}")
    return 0
