"""``grare-sim eval``: offline ranking metrics of orderings, and the test AP written into a model card."""

from __future__ import annotations

from typing import Any

from grare_sim.version import __version__
from grare_sim.cli_options import add_common, add_detector_kwargs, add_lam, add_masks


def add_parser(sub, order_names: str) -> None:
    """The ``eval`` subcommand; ``order_names``: the registered orders, for the help text."""
    e = sub.add_parser("eval", help="offline ranking metrics (GraspNet AP, DS@K, top-K) of orderings")
    add_common(e, suite="test-seen")
    e.add_argument("--frames", type=int, default=30, help="frames to evaluate per suite")
    e.add_argument("--orders", default="detector,oracle,random",
                   help=f"comma list of {order_names} (default: detector,oracle,random)")
    e.add_argument("--checkpoint", default=None, help="GraRe checkpoint (default: policies/grare-<detector>.pt)")
    add_lam(e)
    e.add_argument("--lams", default=None, help="also evaluate GraRe at these fusion weights, e.g. 0,0.25,0.5,0.75,1")
    add_masks(e)
    from grare_sim.evaluate import DEFAULT_LABELS
    from grare_sim.labels import LABEL_MODES

    e.add_argument("--labels", choices=LABEL_MODES, default=DEFAULT_LABELS,
                   help=f"label mode of the oracle, DS@K and top-K (default: {DEFAULT_LABELS}): graspnet (the "
                   "official evaluator's) or pad (the 2F-85's pads); AP is always graspnet and AP[pad] pad")
    e.add_argument("--noise-variants", type=int, default=None,
                   help="perturbed relabellings per frame behind the AP's noise floor (default 6; 0: none)")
    e.add_argument("--max-candidates", type=int, default=None, help="detector candidate budget")
    add_detector_kwargs(e)
    e.add_argument("--json", default=None, help="write the figures to this JSON file")
    e.add_argument("--card", action="store_true",
                   help="write the measured AP into the model card beside the checkpoint of the evaluated "
                   "order that has one")
    e.add_argument("--plots", default=None, help="write the figures (ranking curves, AP@mu, per-scene AP gain, "
                   "lambda sweep) into this folder")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_eval)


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

    if getattr(args, "noise_variants", None) is not None and not 0 <= args.noise_variants <= 64:
        raise ConfigError(f"--noise-variants must be in 0-64, got {args.noise_variants}")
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
                # shares the model; only the fusion weight differs (lam: an optional role, not in Order)
                variant: Any = copy.copy(base)
                variant.lam = lam
                orders[f"{name}@{lam:g}"] = variant
    from grare_sim.environment import environment

    results = []
    for suite in [s.strip() for s in args.suite.split(",") if s.strip()]:
        res = evaluate_suite(suite, det, orders, args.frames, args.seed, progress=not args.quiet, labels=args.labels,
                             noise_variants=getattr(args, "noise_variants", None))
        print(format_table(res))
        results.append(res)
    payload = {"version": __version__, "detector": args.detector, "seed": args.seed,
               "detector_kwargs": _detector_kwargs(args), "lambda": args.lam, "labels": args.labels,
               "masks": args.masks, "suites": results, "environment": environment()}
    # fingerprint and path: optional roles of an order (orders.base), read with getattr
    weights = {n: str(getattr(p, "fingerprint", None)) for n, p in orders.items()
               if "@" not in n and getattr(p, "fingerprint", None)}
    if weights:  # which weights each learned order scored with (the checkpoint's path alone can change)
        payload["weights"] = weights
        payload["checkpoints"] = {n: str(getattr(orders[n], "path", None)) for n in weights
                                  if getattr(orders[n], "path", None)}
    if len(results) > 1:
        payload["average"] = average_over_splits(results)
        print("Average AP: " + ", ".join(f"{n} {v['AP']:.2f}" + (f" +-{v['AP_floor']:.2f}" if "AP_floor" in v else "")
                                         for n, v in payload["average"].items()))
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


def _float_list(text: str, option: str) -> tuple:
    from grare_sim.errors import ConfigError

    try:
        vals = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        vals = ()
    if not vals or not all(0.0 <= v <= 1.0 for v in vals):  # also rejects nan
        raise ConfigError(f"{option} takes a comma list of numbers in [0, 1] (e.g. 0,0.5,1), got {text!r}")
    return vals
