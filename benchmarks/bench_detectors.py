"""Time the grasp detectors per frame.

Prints, per detector, the median (and min / max) milliseconds per frame and
the candidates per frame, on the synthetic two-box table-top frame or on
recorded frames::

    python benchmarks/bench_detectors.py
    python benchmarks/bench_detectors.py --detectors antipodal --repeats 15
    python benchmarks/bench_detectors.py --frame frame0.npz --frame frame1.npz

A ``--frame`` file is an ``.npz`` with ``depth`` (H, W) [m], ``intrinsics``
(3, 3) and ``T_world_cam`` (4, 4); ``rgb`` (H, W, 3) is optional, and so is
the tray workspace (``workspace_lo`` / ``workspace_hi`` (3,), ``workspace_planes``
(P, 4), as ``RGBDFrame.meta["workspace"]``); ``--save-frames DIR`` writes such
files from paper10 observations (``--scenes``, seed 0). Times are wall and CPU
(``time.process_time``) per frame: on a shared machine the CPU figure is the
one that carries over.

``--reach`` prints, instead, the UR3's reach by approach tilt and azimuth
(mink IK of the pre-grasp pose from the observation pose over a 3 x 3 grid on
the tray floor), the evidence behind the antipodal detector's ``MAX_TILT``. ``cgn`` is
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
from grare_sim.robots import ur3


def load_frame(path: str) -> RGBDFrame:
    """An RGBDFrame from an .npz with depth / intrinsics / T_world_cam (rgb optional)."""
    data = np.load(path)
    missing = [k for k in ("depth", "intrinsics", "T_world_cam") if k not in data.files]
    if missing:
        raise SystemExit(f"{path}: missing arrays {missing}; has {sorted(data.files)}")
    depth = np.asarray(data["depth"], dtype=np.float32)
    rgb = data["rgb"] if "rgb" in data.files else np.zeros(depth.shape + (3,), np.uint8)
    meta = {}
    if "workspace_lo" in data.files:
        meta["workspace"] = (data["workspace_lo"], data["workspace_hi"],
                             data["workspace_planes"] if "workspace_planes" in data.files else None)
    return RGBDFrame(rgb=rgb, depth=depth, intrinsics=np.asarray(data["intrinsics"], float),
                     T_world_cam=np.asarray(data["T_world_cam"], float), meta=meta)


def save_frames(out_dir: str, scenes) -> None:
    """One .npz per paper10 scene (seed 0): the first observation of the settled pile."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from grare_sim.bench.worker import scene_seed
    from grare_sim.loop.pick_loop import PickLoop
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import recipe

    Path(out_dir).mkdir(parents=True, exist_ok=True)
    for idx in scenes:
        sseed = scene_seed(0, idx, 0)
        loop = PickLoop(build_scene(recipe("paper10", idx, sseed)), make_detector("antipodal"), seed=sseed,
                        label=False)
        f = loop.camera.render(loop.data, rng=loop.rng)
        lo, hi, planes = f.meta["workspace"]
        path = Path(out_dir) / f"paper10-s{idx}.npz"
        np.savez_compressed(path, depth=f.depth, intrinsics=f.intrinsics, T_world_cam=f.T_world_cam, rgb=f.rgb,
                            workspace_lo=lo, workspace_hi=hi, workspace_planes=np.asarray(planes))
        loop.close()
        print(path)


def reach_table() -> None:
    """Share of a 3 x 3 grid over the tray floor where IK reaches the pre-grasp pose, per approach
    tilt off "down" and azimuth of the approach's horizontal part (0 = +x, away from the base)."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from grare_sim.robots import robotiq_2f85 as G
    from grare_sim.planning.ik import IKSolver
    from grare_sim.sim import cell as cellmod

    ik = IKSolver()
    x0, x1, y0, y1, floor = cellmod.GRASP_BIN
    grid = [(x, y, floor + 0.02) for x in np.linspace(x0 + 0.02, x1 - 0.02, 3) for y in np.linspace(y0 + 0.02, y1 - 0.02, 3)]
    azimuths = range(0, 360, 45)
    print("tilt \\ azimuth " + " ".join(f"{a:>5d}" for a in azimuths))
    for tilt in (0, 30, 45, 55, 60, 75):
        row = []
        for az in azimuths:
            th, ph = np.radians(tilt), np.radians(az)
            a = np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), -np.cos(th)])
            y = np.cross(a, [0.0, 0.0, 1.0]) if tilt else np.array([0.0, 1.0, 0.0])
            y /= np.linalg.norm(y)
            ok = 0
            for p in grid:
                for rot in (0.0, np.pi / 2):  # closing across or along the tilt
                    yy = np.cos(rot) * y + np.sin(rot) * np.cross(a, y)
                    T = np.eye(4)
                    T[:3, :3] = np.stack([a, yy, np.cross(a, yy)], axis=1)
                    T[:3, 3] = np.asarray(p) - G.PREGRASP_OFFSET * a
                    if ik.solve(T, ur3.OBSERVE_Q, symmetric=True).success:
                        ok += 1
                        break
            row.append(f"{ok}/{len(grid)}")
        print(f"{tilt:>4d} deg        " + " ".join(f"{r:>5}" for r in row), flush=True)


def bench(name: str, frames: list[tuple[str, RGBDFrame]], repeats: int, kwargs: dict) -> dict:
    t0 = time.perf_counter()
    det = make_detector(name, **kwargs)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    det.detect(frames[0][1])
    first_s = time.perf_counter() - t0
    times, cpu, counts, rejected = [], [], [], 0
    for _ in range(repeats):
        for _, frame in frames:
            t0, c0 = time.perf_counter(), time.process_time()
            cands = det.detect(frame)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            counts.append(len(cands))
            rejected += sum(validate_candidates(cands)[1].values())
    ms = [1e3 * t for t in times]
    return {
        "detector": name, "frames": len(frames), "calls": len(times),
        "build_s": round(build_s, 3), "first_call_ms": round(1e3 * first_s, 1),
        "median_ms": round(statistics.median(ms), 1), "min_ms": round(min(ms), 1), "max_ms": round(max(ms), 1),
        "median_cpu_ms": round(1e3 * statistics.median(cpu), 1),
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
    ap.add_argument("--save-frames", metavar="DIR", default=None,
                    help="write the first observation of paper10 --scenes (seed 0) as .npz frames and exit")
    ap.add_argument("--scenes", default="1,5,9,10", help="paper10 scenes for --save-frames")
    ap.add_argument("--reach", action="store_true", help="print the UR3's reach by approach tilt and exit")
    args = ap.parse_args(argv)
    if args.reach:
        reach_table()
        return 0
    if args.save_frames:
        save_frames(args.save_frames, [int(x) for x in args.scenes.split(",")])
        return 0

    names = args.detectors.split(",") if args.detectors else ["antipodal"] + (["cgn"] if cgn_available() else [])
    frames = [(p, load_frame(p)) for p in args.frame] or [("synthetic two-box table top", synthetic_tabletop_frame())]
    kwargs = {"seed": args.seed}
    if args.max_candidates is not None:
        kwargs["max_candidates"] = args.max_candidates
    h, w = frames[0][1].depth.shape
    if not args.json:
        print(f"frames: {', '.join(p for p, _ in frames)} ({w}x{h}); repeats: {args.repeats}")
        print(f"{'detector':<10} {'median ms':>10} {'min ms':>8} {'max ms':>8} {'cpu ms':>8} {'first ms':>9} "
              f"{'cands/frame':>12}")
    for name in names:
        res = bench(name.strip(), frames, max(1, args.repeats), kwargs)
        if args.json:
            print(json.dumps(res))
        else:
            print(f"{res['detector']:<10} {res['median_ms']:>10.1f} {res['min_ms']:>8.1f} {res['max_ms']:>8.1f} "
                  f"{res['median_cpu_ms']:>8.1f} {res['first_call_ms']:>9.1f} {res['candidates_per_frame']:>12.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
