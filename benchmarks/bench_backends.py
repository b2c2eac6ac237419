"""Wall time of the same bench episodes on 1 and 2 local workers and on a local Ray instance.

    python benchmarks/bench_backends.py [--episodes-per-scene 5] [--max-cycles 2]

Runs the `smoke` suite (2 scenes) with orders detector,random, so the default
is 2 scenes x 2 orders x 5 episodes = 20 episodes per backend, each into a
fresh run directory, and checks that every backend gives the records of one
local worker (timing fields aside). All three run in this one process, one
after the other, so their ratios are comparable on a noisy machine.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import grare_sim  # noqa: F401  (sets MUJOCO_GL)
from grare_sim.bench.config import BenchConfig
from grare_sim.bench.run import comparable, run_bench


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes-per-scene", type=int, default=5)
    ap.add_argument("--max-cycles", type=int, default=2)
    args = ap.parse_args()
    cfg = BenchConfig(suite="smoke", orders=("detector", "random"), episodes_per_scene=args.episodes_per_scene,
                      max_cycles=args.max_cycles, max_candidates=100)
    runs = (("local, 1 worker", 1, "local"), ("local, 2 workers", 2, "local"), ("ray, 2 CPUs", 2, "ray"))
    rows, ref = [], None
    with tempfile.TemporaryDirectory() as tmp:
        for name, workers, backend in runs:
            t = time.perf_counter()
            eps = run_bench(cfg, Path(tmp) / name.replace(" ", "_").replace(",", ""), workers=workers,
                            progress=False, backend=backend)
            wall = time.perf_counter() - t
            same = ref is None or comparable(eps) == ref
            ref = ref if ref is not None else comparable(eps)
            rows.append((name, len(eps), wall, same))
    base = rows[0][2]
    print(f"{'backend':<18}{'episodes':>9}{'wall s':>9}{'speed-up':>10}  records equal to 1 worker")
    for name, n, wall, same in rows:
        print(f"{name:<18}{n:>9}{wall:>9.1f}{base / wall:>9.2f}x  {'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
