"""First attempt at which two bench run directories part ways.

    python scripts/diff_runs.py RUN_A RUN_B

Compares attempts.jsonl record by record (episode key, cycle) on what decides an
episode: the executed slot, the gripper gap, the candidate counts and the outcome
(timings and scores left out) and prints, per episode, the first differing cycle.
"""

import json
import sys
from pathlib import Path

FIELDS = ("executed_slot", "gap", "num_candidates", "num_filtered", "outcome", "object", "label")


def _attempts(run: Path) -> dict:
    out = {}
    for line in (run / "attempts.jsonl").read_text().splitlines():
        r = json.loads(line)
        out[(r["episode_key"], r["cycle"])] = r
    return out


def first_divergences(a: Path, b: Path) -> list[str]:
    A, B = _attempts(a), _attempts(b)
    seen, lines = set(), []
    for k in sorted(set(A) | set(B)):
        if k[0] in seen:
            continue
        ra, rb = A.get(k), B.get(k)
        if ra is None or rb is None:
            lines.append(f"{k[0]} cycle {k[1]}: only in {a if rb is None else b}")
            seen.add(k[0])
            continue
        diff = [f"{f} {ra.get(f)!r} / {rb.get(f)!r}" for f in FIELDS if ra.get(f) != rb.get(f)]
        if diff:
            lines.append(f"{k[0]} cycle {k[1]}: " + "; ".join(diff))
            seen.add(k[0])
    return lines


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python scripts/diff_runs.py RUN_A RUN_B", file=sys.stderr)
        return 2
    a, b = map(Path, argv)
    lines = first_divergences(a, b)
    n = len({k[0] for k in _attempts(a)} | {k[0] for k in _attempts(b)})
    print(f"{len(lines)} of {n} episodes part ways" + (":" if lines else " (records equal)"))
    for line in lines:
        print("  " + line)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
