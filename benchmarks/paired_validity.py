"""Both protocols on the same scenes of a suite and seed: wall time, GSR-difference interval, width at equal time.

Runs ``grare-sim bench`` under ``--protocol episodes`` and ``--protocol paired-state`` with the same
options (so the same scenes, drawn from the same seeds) into ``OUT/episodes`` and
``OUT/paired-state`` (rerunning resumes; ``--table-only`` only reads them), then prints one table
from the stored records: per protocol the scene-episodes, the worker wall time (the episodes'
``wall_seconds`` summed: the same for any number of workers), the GSR difference of each order
against the detector order with its 95 % interval and width, and the width scaled to the episodes
protocol's wall time (an interval narrows as one over the square root of the time spent).

The protocols estimate different things where their states part: the episodes protocol averages
each order over the piles its own choices leave, the paired-state protocol over the piles of the
followed branch. Their first cycles start from the same state, so every order's first decision of
a scene-episode must be the same in both runs: the last lines count how many are::

    python benchmarks/paired_validity.py --suite sim100 --seed 512 --orders detector,grare --out runs/validity
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from grare_sim.errors import GrareSimError
from grare_sim.loop.episode import EPISODES, PAIRED, PROTOCOLS

WALL_CLOCK = ("timings", "episode_key", "run", "protocol", "followed", "execution", "executions")


def _first_decision(att: dict) -> dict:
    return {k: v for k, v in att.items() if k not in WALL_CLOCK}


def _wall(recs, protocol: str) -> float:
    """Worker seconds the run took: each episode's wall time (a paired-state scene-episode's once)."""
    if protocol == PAIRED:
        seen = {}
        for e in recs.episodes:
            seen.setdefault((e["scene"], e["episode"]), e.get("wall_seconds") or 0.0)
        return float(sum(seen.values()))
    return float(sum(e.get("wall_seconds") or 0.0 for e in recs.episodes))


def _interval(summary: dict, protocol: str, order: str) -> dict | None:
    p = (summary.get("paired") or {}).get(order)
    if not p:
        return None
    return p["success"] if protocol == PAIRED else p["GSR"]


def table(out: Path) -> list[str]:
    """The validity table's lines from the run directories under ``out``."""
    from grare_sim.rundir import load_records
    from grare_sim.bench.report import summarize_run

    recs = {p: load_records(out / p) for p in PROTOCOLS}
    cfg = recs[EPISODES].config
    orders = [o for o in cfg["orders"] if o != "detector"]
    summ = {p: summarize_run(r.config, r.episodes, errors=r.errors, skipped=r.skipped()) for p, r in recs.items()}
    wall = {p: _wall(recs[p], p) for p in PROTOCOLS}
    units = {EPISODES: summ[EPISODES]["paired"].get("units", 0) if summ[EPISODES]["paired"] else 0,
             PAIRED: summ[PAIRED]["units"]}
    L = [f"suite {cfg['suite']}, seed {cfg['seed']}, detector {cfg['detector']}, max cycles {cfg['max_cycles']}; "
         f"GSR difference against the detector order, pts (episodes: paired over scene-episodes; paired-state: "
         f"per decision, resampling scene-episodes)", "",
         f"{'protocol':<14}{'order':<10}{'units':>6}{'wall s':>9}   {'difference [95 % interval]':<28}"
         f"{'width':>7}{'width at equal wall time':>26}"]
    widths, found = {}, {}
    for o in orders:
        for p in PROTOCOLS:
            r = _interval(summ[p], p, o)
            if r is None or not r["n"]:
                L.append(f"{p:<14}{o:<10}{units[p]:>6}{wall[p]:>9.0f}   no paired units")
                continue
            found[(p, o)] = r
            w = r["high"] - r["low"]
            scaled = w * math.sqrt(wall[p] / wall[EPISODES]) if wall[EPISODES] > 0 else float("nan")
            widths[(p, o)] = scaled
            L.append(f"{p:<14}{o:<10}{units[p]:>6}{wall[p]:>9.0f}   "
                     f"{r['mean']:+6.2f} [{r['low']:+6.2f}, {r['high']:+6.2f}]{'':<7}{w:>7.2f}{scaled:>26.2f}")
        if (EPISODES, o) in widths and (PAIRED, o) in widths and widths[(EPISODES, o)] > 0:
            L.append(f"{'':<14}{o:<10}paired-state / episodes width at equal wall time: "
                     f"{widths[(PAIRED, o)] / widths[(EPISODES, o)]:.2f} (target at most 0.33)")
        if (EPISODES, o) in found and (PAIRED, o) in found:  # the two measure on different states past cycle 1
            a, b = found[(EPISODES, o)], found[(PAIRED, o)]
            overlap = a["low"] <= b["high"] and b["low"] <= a["high"]
            L.append(f"{'':<14}{o:<10}estimates {a['mean']:+.2f} (episodes) and {b['mean']:+.2f} (paired-state): "
                     f"intervals {'overlap' if overlap else 'do not overlap: the protocols disagree'}")
    # the first cycle of a scene-episode starts from the same state under both protocols
    first = {(e["order"], e["scene"], e["episode"]): e["attempts"][0] for e in recs[EPISODES].episodes
             if e["attempts"]}
    same = total = 0
    for e in recs[PAIRED].episodes:
        ref = first.get((e["order"], e["scene"], e["episode"]))
        if ref is not None and e["attempts"]:
            total += 1
            same += _first_decision(ref) == _first_decision(e["attempts"][0])
    L += ["", f"first decisions equal in both runs (same state, same order): {same} of {total}"]
    return L


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--suite", default="sim100")
    ap.add_argument("--seed", type=int, required=True, help="pick a fresh seed once, before looking at results")
    ap.add_argument("--orders", default="detector,grare", help="comma list; the first compared is the detector order")
    ap.add_argument("--scenes", default=None, help="comma list of 1-based scene indices (default: all)")
    ap.add_argument("--max-cycles", type=int, default=None, help="cycles per episode (default: the paper's 30)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", required=True, help="folder for the two run directories")
    ap.add_argument("--table-only", action="store_true", help="only read the stored run directories")
    args = ap.parse_args(argv)
    out = Path(args.out)
    try:
        if not args.table_only:
            from grare_sim.orders.base import parse_orders
            from grare_sim.bench.config import BenchConfig
            from grare_sim.bench.run import run_bench

            kw = {"max_cycles": args.max_cycles} if args.max_cycles is not None else {}
            scenes = tuple(int(s) for s in args.scenes.split(",")) if args.scenes else ()
            for p in PROTOCOLS:
                cfg = BenchConfig(suite=args.suite, seed=args.seed, orders=tuple(parse_orders(args.orders)),
                                  scenes=scenes, protocol=p, **kw)
                run_bench(cfg, out / p, workers=args.workers, log=lambda m: print(m, file=sys.stderr))
        print("\n".join(table(out)))
    except (GrareSimError, ValueError) as exc:
        print(f"paired_validity: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
