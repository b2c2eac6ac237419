"""Training-seed stability of a GraRe recipe: test AP per seed, mean and standard deviation.

Evaluate each seed's checkpoint with one command (only ``--checkpoint`` and ``--json`` differ),
then pass the JSON files as SEED=PATH::

    grare-sim eval --detector antipodal --suite test-seen,test-similar,test-novel --frames 30 --seed 0 \\
        --orders detector,grare --lam 1 --checkpoint CKPT_S --json eval-sS.json
    python benchmarks/seed_stability.py 7=eval-s7.json 11=eval-s11.json 13=eval-s13.json \\
        [--card policies/grare-antipodal.md]

``--card`` writes the table into the model card (replacing an earlier one).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from grare_sim.errors import GrareSimError
from grare_sim.rerank.seed_stability import card_section, load_eval, stability, table, write_card_section


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("evals", nargs="+", metavar="SEED=EVAL_JSON", help="training seed and its eval --json file")
    ap.add_argument("--card", type=Path, help="model card to write the table into")
    args = ap.parse_args(argv)
    try:
        evals = {}
        for item in args.evals:
            seed, sep, path = item.partition("=")
            if not sep or not seed.strip().lstrip("-").isdigit():
                print(f"seed_stability: {item!r} is not SEED=EVAL_JSON (e.g. 7=eval-s7.json)", file=sys.stderr)
                return 2
            evals[int(seed)] = load_eval(path)
        st = stability(evals)
    except GrareSimError as exc:
        print(f"seed_stability: {exc}", file=sys.stderr)
        return 2
    print(table(st))
    if args.card:
        cmd = ("`grare-sim eval` of each checkpoint with one command, then `python benchmarks/seed_stability.py "
               + " ".join(args.evals) + "`.")
        write_card_section(args.card, card_section(st, cmd))
        print(f"wrote the table into {args.card}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
