"""Soak benchmark (issue #17): memory, file descriptors and lost work over many resets and episodes.

Phase 1 resets ``GraRePick-v0`` over random paper10 scenes and steps each once
(detector order); phase 2 runs bench episodes (``grare_sim.bench.run.run_bench``,
one in-process worker) into a temporary run directory. Each phase prints RSS
and open descriptors over time; it passes when the median RSS of its last
quarter is within 10 % of the median over the first quarter after warm-up,
descriptors do not grow, and every task ends in a record or a counted error
(none silently dropped).

    python benchmarks/soak.py [--resets 300] [--episodes 100] [--max-cycles 3] [--suite smoke]

Exit status 1 when a check fails.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import threading
import time

import numpy as np

import grare_sim  # noqa: F401
from grare_sim.errors import GrareSimError

GROWTH_LIMIT = 0.10  # relative RSS growth allowed after warm-up
WARMUP = 0.10  # fraction of a phase's samples before RSS counts (caches filling, first scenes)


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


class Sampler:
    """(elapsed s, done, RSS MB, fds) rows, one per call or every ``period`` s from a thread."""

    def __init__(self):
        self.t0 = time.perf_counter()
        self.rows: list[tuple[float, int, float, int]] = []

    def sample(self, done: int) -> None:
        self.rows.append((time.perf_counter() - self.t0, done, rss_mb(), open_fds()))

    def every(self, period: float, done_fn) -> threading.Event:
        stop = threading.Event()

        def loop():
            while not stop.wait(period):
                self.sample(done_fn())

        threading.Thread(target=loop, daemon=True).start()
        return stop


def verdict(rows, total: int) -> dict:
    """RSS growth after warm-up and descriptor growth of one phase."""
    after = [r for r in rows if r[1] >= max(1, math.ceil(WARMUP * total))] or rows
    q = max(1, len(after) // 4)
    first, last = np.median([r[2] for r in after[:q]]), np.median([r[2] for r in after[-q:]])
    fds = [r[3] for r in after]
    return {"rss_first": float(first), "rss_last": float(last), "rss_max": max(r[2] for r in rows),
            "growth": float(last / first - 1.0), "fd_first": fds[0], "fd_last": fds[-1], "fd_max": max(fds)}


def print_table(title: str, rows, total: int, lines: int = 11) -> None:
    print(f"\n{title}")
    print(f"{'done':>9} {'elapsed s':>10} {'RSS MB':>8} {'open fds':>9}")
    marks = sorted({round(i * total / (lines - 1)) for i in range(lines)})
    shown, j = [], 0
    for m in marks:  # the first sample at or after each mark
        while j < len(rows) - 1 and rows[j][1] < m:
            j += 1
        if not shown or rows[j] is not shown[-1]:
            shown.append(rows[j])
    for t, done, rss, fds in shown:
        print(f"{done:>4}/{total:<4} {t:>10.0f} {rss:>8.0f} {fds:>9d}")


def built_objects() -> int:
    """Objects in the asset cache: building one (coacd) leaves native memory behind, so a phase
    that builds many measures the builds, not the env (``grare-sim assets`` builds them up front)."""
    from grare_sim.paths import cache_dir

    d = cache_dir() / "objects"
    return sum(1 for p in d.iterdir() if (p / "meta.json").is_file()) if d.is_dir() else 0


def env_phase(resets: int, seed: int, suite: str) -> dict:
    import gymnasium as gym

    built0 = built_objects()
    env = gym.make("GraRePick-v0", suite=suite)
    s = Sampler()
    s.sample(0)
    done, errors, steps, rewards = 0, {}, 0, 0.0
    for i in range(resets):
        try:
            obs, info = env.reset(seed=seed + i)
            rank = obs["detector_rank"].astype(np.float64)
            action = np.where(obs["valid"] == 1, 1.0 - 2.0 * rank / max(1, env.unwrapped.n), -1.0)
            obs, r, term, trunc, info = env.step(action.astype(np.float32))
            steps, rewards = steps + 1, rewards + r
            done += 1
        except Exception as exc:  # a counted outcome, never a silent one; not ours is a bug
            tag = "" if isinstance(exc, GrareSimError) else "NOT A PROJECT ERROR "
            key = f"{tag}{type(exc).__name__}: {' '.join(str(exc).split())[:120]}"
            errors[key] = errors.get(key, 0) + 1
        s.sample(i + 1)
        if (i + 1) % max(1, resets // 10) == 0:  # progress on stderr; the table comes at the end
            print(f"  env {i + 1}/{resets}: RSS {s.rows[-1][2]:.0f} MB, {sum(errors.values())} errors",
                  file=sys.stderr, flush=True)
    env.close()
    return {"rows": s.rows, "total": resets, "finished": done, "errors": errors,
            "dropped": resets - done - sum(errors.values()), "steps": steps, "rewards": rewards,
            "built": built_objects() - built0}


def read_episode_lines(path) -> list[dict]:
    """Every parseable line of episodes.jsonl (the bench's own reader may skip damaged ones)."""
    out = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                out.append({"key": None, "error": "unparseable line"})
    return out


def bench_phase(episodes: int, max_cycles: int, seed: int, suite: str, orders: tuple, keep: bool) -> dict:
    from pathlib import Path

    from grare_sim.bench.config import BenchConfig

    from grare_sim.bench.run import run_bench, tasks_for
    from grare_sim.sim.suites import load_suite

    num_scenes = load_suite(suite).num_scenes
    per_scene = max(1, math.ceil(episodes / (num_scenes * len(orders))))
    cfg = BenchConfig(suite=suite, orders=orders, seed=seed, episodes_per_scene=per_scene,
                      max_cycles=max_cycles, max_candidates=300)
    expected = [t.key for t in tasks_for(cfg, num_scenes)]
    out = Path(tempfile.mkdtemp(prefix="grare-soak-")) / "run"
    episodes_file = out / "episodes.jsonl"

    def lines_done() -> int:
        try:
            with open(episodes_file) as f:
                return sum(1 for _ in f)
        except OSError:
            return 0

    s = Sampler()
    s.sample(0)
    stop = s.every(2.0, lines_done)
    crashed = None
    try:
        run_bench(cfg, out, workers=1, progress=False)
    except GrareSimError as exc:
        crashed = f"{type(exc).__name__}: {exc}"
    stop.set()
    s.sample(lines_done())
    lines = read_episode_lines(episodes_file)
    finished = {e["key"] for e in lines if e.get("key") and "error" not in e}
    errored = {e["key"]: e["error"] for e in lines if e.get("key") and "error" in e}
    keys = [e.get("key") for e in lines]
    missing = [k for k in expected if k not in finished and k not in errored]
    errors: dict = {}
    for msg in errored.values():
        errors[msg[:120]] = errors.get(msg[:120], 0) + 1
    if not keep:
        shutil.rmtree(out.parent, ignore_errors=True)
    return {"rows": s.rows, "total": len(expected), "finished": len(finished), "errors": errors,
            "dropped": len(missing), "duplicates": len(keys) - len(set(keys)), "crashed": crashed,
            "out": str(out) if keep else None}


def report(name: str, res: dict) -> bool:
    v = verdict(res["rows"], res["total"])
    print_table(f"{name}: RSS and open file descriptors over time", res["rows"], res["total"])
    ok_rss = v["growth"] <= GROWTH_LIMIT
    ok_fd = v["fd_last"] <= v["fd_first"] + 2  # a log file or two may open late; a leak grows with the count
    ok_drop = (res["dropped"] == 0 and not res.get("crashed") and not res.get("duplicates")
               and not any(m.startswith("NOT A PROJECT ERROR") for m in res["errors"]))
    print(f"  RSS after warm-up: {v['rss_first']:.0f} MB -> {v['rss_last']:.0f} MB "
          f"({100 * v['growth']:+.1f} %, limit +{100 * GROWTH_LIMIT:.0f} %), max {v['rss_max']:.0f} MB: "
          f"{'ok' if ok_rss else 'FAIL'}")
    print(f"  open fds after warm-up: {v['fd_first']} -> {v['fd_last']} (max {v['fd_max']}): "
          f"{'ok' if ok_fd else 'FAIL'}")
    print(f"  tasks {res['total']}: finished {res['finished']}, errors {sum(res['errors'].values())}, "
          f"silently dropped {res['dropped']}" + (f", duplicate records {res['duplicates']}" if "duplicates" in res
                                                  else "") + f": {'ok' if ok_drop else 'FAIL'}")
    if res.get("built"):
        print(f"  {res['built']} objects were built during the phase (their builds are in the RSS figures)")
    for msg, n in sorted(res["errors"].items(), key=lambda kv: -kv[1]):
        print(f"    {n} x {msg}")
    if res.get("crashed"):
        print(f"  the bench stopped: {res['crashed']}")
    return ok_rss and ok_fd and ok_drop


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resets", type=int, default=300, help="env resets (+ one step each); 0 skips the phase")
    ap.add_argument("--episodes", type=int, default=100, help="bench episodes (at least); 0 skips the phase")
    ap.add_argument("--env-suite", default="paper10", help="suite of the env phase's random scenes")
    ap.add_argument("--suite", default="smoke", help="suite of the bench phase")
    ap.add_argument("--orders", default="detector,grare", help="bench orders (episodes are split over them)")
    ap.add_argument("--max-cycles", type=int, default=3, help="cycles per bench episode")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", action="store_true", help="keep the bench run directory")
    args = ap.parse_args(argv)
    for name in ("resets", "episodes", "max_cycles"):
        if getattr(args, name) < (1 if name == "max_cycles" else 0):
            ap.error(f"--{name.replace('_', '-')} must be a non-negative integer"
                     + (" (at least 1)" if name == "max_cycles" else ""))
    print(f"soak: {args.resets} env resets ({args.env_suite}), {args.episodes} bench episodes ({args.suite}, "
          f"{args.orders}, at most {args.max_cycles} cycles), seed {args.seed}; pid {os.getpid()}", flush=True)
    t0 = time.perf_counter()
    ok = True
    if args.resets:
        ok &= report(f"env: {args.resets} resets + steps over random {args.env_suite} scenes",
                     env_phase(args.resets, args.seed, args.env_suite))
        sys.stdout.flush()
    if args.episodes:
        res = bench_phase(args.episodes, args.max_cycles, args.seed, args.suite,
                          tuple(o for o in args.orders.split(",") if o), args.keep)
        ok &= report(f"bench: {res['total']} episodes ({args.suite})", res)
        if res["out"]:
            print(f"  run directory kept: {res['out']}")
    print(f"\nsoak {'passed' if ok else 'FAILED'} in {time.perf_counter() - t0:.0f} s")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
