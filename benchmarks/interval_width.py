"""How wide the paired 95 % interval of the GSR / CR gain is against the number of scene-episodes.

Pools bench run directories in the order given (one per seed, say) and prints, after each run is
added, the scene-episodes so far, the mean gain of every order over the detector order, its paired
bootstrap interval (10,000 resamples over scene-episodes, seeded) and its width, and the
scene-episodes an interval would need to exclude zero at the measured mean and spread::

    python benchmarks/interval_width.py runs/a-s211 runs/a-s212 runs/a-s213
"""

from __future__ import annotations

import argparse
import sys

from grare_sim.errors import GrareSimError
from grare_sim.bench.report import paired_stats
from grare_sim.rundir import RunDir


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="bench run directories, pooled in this order")
    ap.add_argument("--metrics", default="GSR,CR", help="comma list of GSR, CR, MCF (default GSR,CR)")
    args = ap.parse_args(argv)
    metrics = [m.strip() for m in args.metrics.split(",") if m.strip()]
    episodes, errors, orders, suites = [], [], None, []
    print(f"{'runs':>4} {'pairs':>5}  order     metric   gain   95 % interval        width  pairs to decide")
    for k, path in enumerate(args.runs, 1):
        try:
            recs = RunDir(path).read()
        except GrareSimError as exc:
            print(f"interval_width: {exc}", file=sys.stderr)
            return 2
        orders = orders or list(recs.config["orders"])
        if list(recs.config["orders"]) != orders:
            print(f"interval_width: {path} has orders {','.join(recs.config['orders'])}, the first run "
                  f"{','.join(orders)}: pool runs of the same orders", file=sys.stderr)
            return 2
        suites.append(f"{recs.config['suite']} seed {recs.config['seed']}")
        episodes += recs.episodes
        errors += getattr(recs, "errors", [])
        st = paired_stats(orders, episodes, errors)
        for o in orders[1:]:
            for m in metrics:
                r = st[o][m]
                lo, hi = r["low"], r["high"]
                need = r["units_to_decide"]
                print(f"{k:>4} {st['units']:>5}  {o:<9} {m:<6} {r['mean']:+6.1f}   [{lo:+6.1f}, {hi:+6.1f}]   "
                      f"{hi - lo:6.1f}  {need if need is not None else 'n/a'}")
    # runs of different suites pool per scene-episode: say what went in
    print(f"pooled: {'; '.join(suites)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
