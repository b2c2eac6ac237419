"""Time the grasp detectors per frame.

Prints, per detector, the median (and min / max) milliseconds per frame and
the candidates per frame, on the synthetic two-box table-top frame or on
recorded frames::

    python benchmarks/bench_detectors.py
    python benchmarks/bench_detectors.py --detectors antipodal --repeats 15
    python benchmarks/bench_detectors.py --frame frame0.npz --frame frame1.npz

A ``--frame`` file is an ``.npz`` with ``depth`` (H, W) [m], ``intrinsics``
(3, 3) and ``T_world_cam`` (4, 4); ``rgb`` (H, W, 3) is optional. ``cgn`` is
included by default only when cgn-pytorch is installed. The first call of each
detector (imports, model load, allocator warm-up) is reported separately and
left out of the statistics.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from grare_sim.detectors import make_detector, synthetic_tabletop_frame, validate_candidates  # noqa: E402
from grare_sim.detectors.cgn import cgn_available  # noqa: E402
from grare_sim.types import RGBDFrame  # noqa: E402


def load_frame(path: str) -> RGBDFrame:
    """An RGBDFrame from an .npz with depth / intrinsics / T_world_cam (rgb optional)."""
    data = np.load(path)
    missing = [k for k in ("depth", "intrinsics", "T_world_cam") if k not in data.files]
    if missing:
        raise SystemExit(f"{path}: missing arrays {missing}; has {sorted(data.files)}")
    depth = np.asarray(data["depth"], dtype=np.float32)
    rgb = data["rgb"] if "rgb" in data.files else np.zeros(depth.shape + (3,), np.uint8)
    return RGBDFrame(rgb=rgb, depth=depth, intrinsics=np.asarray(data["intrinsics"], float),
                     T_world_cam=np.asarray(data["T_world_cam"], float))


def bench(name: str, frames: list[tuple[str, RGBDFrame]], repeats: int, kwargs: dict) -> dict:
    t0 = time.perf_counter()
    det = make_detector(name, **kwargs)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    det.detect(frames[0][1])
    first_s = time.perf_counter() - t0
    times, counts, rejected = [], [], 0
    for _ in range(repeats):
        for _, frame in frames:
            t0 = time.perf_counter()
            cands = det.detect(frame)
            times.append(time.perf_counter() - t0)
            counts.append(len(cands))
            rejected += sum(validate_candidates(cands)[1].values())
    ms = [1e3 * t for t in times]
    return {
        "detector": name, "frames": len(frames), "calls": len(times),
        "build_s": round(build_s, 3), "first_call_ms": round(1e3 * first_s, 1),
        "median_ms": round(statistics.median(ms), 1), "min_ms": round(min(ms), 1), "max_ms": round(max(ms), 1),
        "candidates_per_frame": round(statistics.mean(counts), 1), "rejected_rows": rejected,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--detectors", default=None,
                    help="comma-separated names (default: antipodal, plus cgn when installed)")
    ap.add_argument("--frame", action="append", default=[], help=".npz frame file (repeatable)")
    ap.add_argument("--repeats", type=int, default=7, help="timed passes over the frames")
    ap.add_argument("--max-candidates", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print one JSON object per detector")
    args = ap.parse_args(argv)

    names = args.detectors.split(",") if args.detectors else ["antipodal"] + (["cgn"] if cgn_available() else [])
    frames = [(p, load_frame(p)) for p in args.frame] or [("synthetic two-box table top", synthetic_tabletop_frame())]
    kwargs = {"seed": args.seed}
    if args.max_candidates is not None:
        kwargs["max_candidates"] = args.max_candidates
    h, w = frames[0][1].depth.shape
    if not args.json:
        print(f"frames: {', '.join(p for p, _ in frames)} ({w}x{h}); repeats: {args.repeats}")
        print(f"{'detector':<10} {'median ms':>10} {'min ms':>8} {'max ms':>8} {'first ms':>9} {'cands/frame':>12}")
    for name in names:
        res = bench(name.strip(), frames, max(1, args.repeats), kwargs)
        if args.json:
            print(json.dumps(res))
        else:
            print(f"{res['detector']:<10} {res['median_ms']:>10.1f} {res['min_ms']:>8.1f} {res['max_ms']:>8.1f} "
                  f"{res['first_call_ms']:>9.1f} {res['candidates_per_frame']:>12.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
