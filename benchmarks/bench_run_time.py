"""Wall time of the default ``grare-sim bench``, from an empty cache and warm.

Runs ``grare-sim bench`` (paper10, the default orders and workers) as a user would, each run in a
fresh run directory: first with an empty temporary ``GRARE_SIM_CACHE`` (objects and scenes are
built), then again with that cache filled, ``--warm`` more times. Prints each wall time, the
cold / warm ratio and whether the records of every run are equal (they must be: a cache changes
speed, never results).

Targets: warm <= 60 s on 2 cores; the first run from an empty cache <= 2x the warm one.

``--compare REV`` also times git revision REV (checked out in a temporary worktree, sharing the
warm cache), alternating old and new warm runs, and prints the new / old ratio of the medians:
on a shared machine only ratios measured side by side mean anything.

    python benchmarks/bench_run_time.py [--seed 0] [--warm 1] [--compare REV] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
WARM_TARGET = 60.0  # s, default bench on 2 cores
COLD_RATIO_TARGET = 2.0  # first run from an empty cache / warm run


def _bench(repo: Path, out: Path, cache: Path, seed: int) -> float:
    env = dict(os.environ, GRARE_SIM_CACHE=str(cache), PYTHONPATH=str(repo))
    cmd = [sys.executable, "-m", "grare_sim.cli", "bench", "--seed", str(seed), "--out", str(out), "--quiet"]
    t = time.perf_counter()
    proc = subprocess.run(cmd, cwd=repo, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - t
    if proc.returncode != 0:
        sys.exit(f"bench_run_time: `{' '.join(cmd)}` in {repo} failed:\n{proc.stderr[-2000:]}")
    return seconds


def _records(out: Path) -> list:
    """The run's episodes as equal runs must share them, without the config hash (another revision's differs)."""
    sys.path.insert(0, str(REPO))
    from grare_sim.bench.run import comparable
    from grare_sim.rundir import load_run

    eps = comparable(load_run(out)[1])
    return [dict({k: v for k, v in e.items() if k != "run"},
                 attempts=[{k: v for k, v in a.items() if k != "run"} for a in e["attempts"]]) for e in eps]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0, help="bench seed (default 0, the default bench's)")
    ap.add_argument("--warm", type=int, default=1, help="warm runs after the cold one (default 1)")
    ap.add_argument("--compare", metavar="REV", help="also time git revision REV's warm runs, alternating")
    ap.add_argument("--keep", metavar="DIR", help="keep the run directories under DIR")
    args = ap.parse_args(argv)
    if args.warm < 1:
        sys.exit("bench_run_time: --warm must be at least 1")
    tmp = Path(tempfile.mkdtemp(prefix="grare-run-time-"))
    runs = Path(args.keep) if args.keep else tmp / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    cache = tmp / "cache"
    old_repo = None
    try:
        if args.compare:
            old_repo = tmp / "old"
            subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(old_repo), args.compare],
                           check=True)
        print(f"default grare-sim bench, seed {args.seed}, {os.cpu_count()} CPUs, load average "
              f"{os.getloadavg()[0]:.2f}")
        cold = _bench(REPO, runs / "cold", cache, args.seed)
        print(f"  from an empty cache: {cold:6.1f} s")
        warm, old = [], []
        for i in range(args.warm):
            pairs = [("new", REPO)] + ([("old", old_repo)] if old_repo else [])
            if i % 2:
                pairs.reverse()
            for name, repo in pairs:
                s = _bench(repo, runs / f"{name}-warm{i}", cache, args.seed)
                (warm if name == "new" else old).append(s)
                print(f"  warm ({name}{'' if name == 'new' else ' ' + args.compare}): {s:6.1f} s")
        w = statistics.median(warm)
        print(f"warm median {w:.1f} s, target <= {WARM_TARGET:.0f} s: {'ok' if w <= WARM_TARGET else 'MISSED'}")
        ratio = cold / w
        print(f"empty cache / warm {ratio:.2f}, target <= {COLD_RATIO_TARGET:.0f}: "
              f"{'ok' if ratio <= COLD_RATIO_TARGET else 'MISSED'}")
        if old:
            print(f"warm new / old ({args.compare}) {w / statistics.median(old):.2f} (medians of runs alternated)")
        ref = _records(runs / "cold")
        dirs = sorted(p for p in runs.iterdir() if p.name != "cold")
        same = [d.name for d in dirs if _records(d) == ref]
        print(f"records equal to the cold run's: {len(same)} of {len(dirs)} runs"
              + ("" if len(same) == len(dirs) else f" (differ: {sorted(set(d.name for d in dirs) - set(same))})"))
    finally:
        if old_repo is not None:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(old_repo)], check=False)
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
