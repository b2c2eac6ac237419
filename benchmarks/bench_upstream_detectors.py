"""Latency per frame of the ported GraspNet-family detectors (gn, sbg, eg) at upstream's point count.

    python benchmarks/bench_upstream_detectors.py                       # random weights, 1 and 2 threads
    python benchmarks/bench_upstream_detectors.py --detectors gn --threads 2 --repeats 5
    python benchmarks/bench_upstream_detectors.py --checkpoint gn=~/checkpoint-rs.tar

Weights: ``--checkpoint NAME=PATH``, else the published file in the weights
folder (``~/.cache/grare-sim/weights/<name>/``), else (``--random`` or no file)
seeded random tensors in the official layout recorded under
``tests/fixtures/<name>/layout.json`` (latency does not depend on the values,
the candidate count does: for gn / sbg the objectness bias is raised so that
every seed is an object, the decode at its largest; the demo's collision
filter then drops most random-weight grasps, ``--collision-thresh 0`` sends
all 1024 through NMS). Frames: the ray-cast two-box table top (640 x 480,
all of it in view) and, with ``--scenes``, rendered paper10 observations.

Prints per detector and thread count: median / min wall ms and median CPU ms
(``time.process_time``, all threads) per frame, candidates per frame, and the
load average while it ran: on a shared machine wall time is noisy. The first
call (imports, model load) is left out.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from grare_sim.detectors import available_detectors, make_detector, synthetic_tabletop_frame  # noqa: E402
from grare_sim.detectors import upstream_weights as UW  # noqa: E402

DETECTORS = ("gn", "sbg", "eg")
#: GN / SBG objectness logits (row 1: object).
OBJECTNESS_BIAS = "view_estimator.vpmodule.conv3.bias"


def _frames(scenes: list[int]):
    frames = [("tabletop", synthetic_tabletop_frame())]
    if scenes:
        from grare_sim.detectors.antipodal import AntipodalDetector
        from grare_sim.labelled_frames import FrameSource

        src = FrameSource("paper10", 0, AntipodalDetector(max_candidates=16))
        frames += [(f"paper10-{i}", src.get(i, 0).frame) for i in scenes]
        src.close()
    return frames


def _checkpoint(name: str, given: dict, random: bool, tmp: Path) -> str | None:
    """The file to load: given, the weights folder's, or a random-weight one in the official layout."""
    if name in given:
        return os.path.expanduser(given[name])
    if not random:
        mod = __import__(f"grare_sim.detectors.{name}", fromlist=["WEIGHTS"])
        weights = getattr(mod, "WEIGHTS", None)
        if weights is not None:
            path = UW.weights_dir(name) / next(iter(weights.files.values()))
            if path.is_file():
                return str(path)
    layout = ROOT / "tests" / "fixtures" / name / "layout.json"
    if not layout.is_file():
        return None
    import torch

    shapes = {k: tuple(v) for k, v in json.loads(layout.read_text()).items()}
    state = UW.random_state_dict(shapes, 0)
    if OBJECTNESS_BIAS in state:  # every seed an object: the decode and the NMS at their largest
        state[OBJECTNESS_BIAS][1] += 100.0
    path = tmp / f"{name}-random.tar"
    torch.save({"epoch": 0, "model_state_dict": state}, path)
    return str(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--detectors", default=",".join(DETECTORS))
    ap.add_argument("--threads", default="1,2", help="torch thread counts to time")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenes", default="", help="paper10 scene indices to render, e.g. 1,2")
    ap.add_argument("--checkpoint", action="append", default=[], help="NAME=PATH (repeatable)")
    ap.add_argument("--random", action="store_true", help="random weights even where the published file exists")
    ap.add_argument("--collision-thresh", type=float, default=None,
                    help="detector collision_thresh (default: the detector's, the demo's 0.01; 0 = off)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    import torch

    given = dict(kv.split("=", 1) for kv in args.checkpoint)
    scenes = [int(s) for s in args.scenes.split(",") if s]
    frames = _frames(scenes)
    known = set(available_detectors())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in [d for d in args.detectors.split(",") if d]:
            if name not in known:
                print(f"{name}: not registered, skipped")
                continue
            ck = _checkpoint(name, given, args.random, Path(tmp))
            if ck is None:
                print(f"{name}: no checkpoint and no recorded layout, skipped")
                continue
            for th in [int(t) for t in args.threads.split(",")]:
                torch.set_num_threads(th)
                kw = {} if args.collision_thresh is None else {"collision_thresh": args.collision_thresh}
                det = make_detector(name, seed=0, max_candidates=300, checkpoint=ck, **kw)
                det.detect(frames[0][1])  # warm-up
                wall, cpu, counts = [], [], []
                load0 = os.getloadavg()[0]
                for _ in range(args.repeats):
                    for _, frame in frames:
                        t, c = time.perf_counter(), time.process_time()
                        out = det.detect(frame)
                        wall.append(time.perf_counter() - t)
                        cpu.append(time.process_time() - c)
                        counts.append(len(out))
                load = (load0 + os.getloadavg()[0]) / 2
                row = {"detector": name, "threads": th, "points": getattr(det, "num_points", None),
                       "wall_ms_median": 1e3 * statistics.median(wall), "wall_ms_min": 1e3 * min(wall),
                       "cpu_ms_median": 1e3 * statistics.median(cpu), "candidates": statistics.median(counts),
                       "load_avg": load, "frames": [f for f, _ in frames], "random_weights": "random" in ck}
                rows.append(row)
                print(f"{name} threads={th} points={row['points']}: wall {row['wall_ms_median']:.0f} ms "
                      f"(min {row['wall_ms_min']:.0f}), cpu {row['cpu_ms_median']:.0f} ms, "
                      f"{row['candidates']:.0f} candidates/frame, load avg {load:.1f} on {os.cpu_count()} cores")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
