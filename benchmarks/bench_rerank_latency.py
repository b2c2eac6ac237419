"""GraRe latency: feature construction + forward pass on a synthetic 640x480 frame.

Scene: a bin floor plane 0.55 m below the camera plus a few boxes, ray-cast
into a depth image with a segmentation image; candidates lie on visible
surfaces with approach axes roughly along the viewing ray. Times (median over
repeats, ``torch.set_num_threads(2)``) are printed for K = 165 (GN's mean
candidate count on RealSense) and K = 1024 (EG's), for the feature step
(:func:`grare_sim.rerank.features.build_features`) and the model forward
(eval mode, ``torch.inference_mode``) separately, and their total.

Targets: total <= 20 ms at K = 165 (the paper's RTX 2060 figure is 15.3 ms) and <= 150 ms at K = 1024
(2 CPU cores).

``--compare REV`` runs this script and git revision REV's (checked out in a temporary worktree) in
turn, ``--rounds`` times each, and prints the medians of both and the new / old ratios: on a shared
machine only ratios measured side by side mean anything.

Usage::

    python benchmarks/bench_rerank_latency.py [--repeats 15] [--voxel-mm 8] [--threads 2] [--strict]
    python benchmarks/bench_rerank_latency.py --compare REV [--rounds 5]
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from grare_sim.types import GraspCandidates, RGBDFrame  # noqa: E402

#: D435-like colour intrinsics at 640x480 (fx = fy ~ 615 px).
INTRINSICS = np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])


def synthetic_frame(seed: int = 0, height: int = 480, width: int = 640) -> RGBDFrame:
    """A floor plane at z = 0.55 m (camera looking down) and five boxes, ray-cast."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    dx = (u - INTRINSICS[0, 2]) / INTRINSICS[0, 0]
    dy = (v - INTRINSICS[1, 2]) / INTRINSICS[1, 1]
    dirs = np.stack([dx, dy, np.ones_like(dx)], axis=-1)  # z-component 1 -> t is depth
    floor = 0.55 + 0.03 * dx  # slightly tilted floor
    depth = floor.copy()
    seg = np.full((height, width), -1, dtype=np.int32)
    for oid in range(5):
        cx, cy = rng.uniform(-0.12, 0.12, size=2)
        hx, hy = rng.uniform(0.02, 0.06, size=2)
        hz = rng.uniform(0.02, 0.08)
        lo = np.array([cx - hx, cy - hy, 0.55 - 2 * hz])
        hi = np.array([cx + hx, cy + hy, 0.55])
        with np.errstate(divide="ignore", invalid="ignore"):
            t0 = (lo - 0.0) / dirs
            t1 = (hi - 0.0) / dirs
        tn = np.nanmax(np.minimum(t0, t1), axis=-1)
        tf = np.nanmin(np.maximum(t0, t1), axis=-1)
        hit = (tn <= tf) & (tf > 0) & (tn < depth)
        depth[hit] = tn[hit]
        seg[hit] = oid
    depth = depth.astype(np.float32)
    rgb = np.zeros((height, width, 3), dtype=np.uint8)
    return RGBDFrame(rgb=rgb, depth=depth, intrinsics=INTRINSICS.copy(), T_world_cam=np.eye(4), segmentation=seg)


def synthetic_candidates(frame: RGBDFrame, k: int, seed: int = 0) -> GraspCandidates:
    """K grasps on visible surfaces, ~70 % on objects, approach ~ along the view ray."""
    rng = np.random.default_rng(seed)
    pts, rc = frame.point_cloud(stride=1)
    on_obj = frame.segmentation[rc[:, 0], rc[:, 1]] >= 0
    n_obj = int(round(0.7 * k))
    idx = np.r_[rng.choice(np.flatnonzero(on_obj), n_obj), rng.choice(np.flatnonzero(~on_obj), k - n_obj)]
    t = pts[idx] + rng.normal(0.0, 0.005, size=(k, 3))
    # Approach axis x ~ +z of the camera, tilted up to ~30 degrees; random roll.
    approach = np.c_[rng.normal(0, 0.3, size=(k, 2)), np.ones(k)]
    approach /= np.linalg.norm(approach, axis=1, keepdims=True)
    ref = np.where(np.abs(approach[:, 1:2]) < 0.9, np.array([[0.0, 1.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
    y = np.cross(approach, ref)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    z = np.cross(approach, y)
    roll = rng.uniform(0, 2 * np.pi, size=k)
    y2 = np.cos(roll)[:, None] * y + np.sin(roll)[:, None] * z
    z2 = np.cross(approach, y2)
    rotations = np.stack([approach, y2, z2], axis=2)
    return GraspCandidates(
        rotations=rotations, translations=t, widths=rng.uniform(0.02, 0.08, k), heights=np.full(k, 0.02),
        depths=np.full(k, 0.02), scores=rng.uniform(0.0, 1.0, k))


def _median_ms(fn, repeats: int) -> tuple[float, object]:
    out = fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t0) * 1000.0)
    return statistics.median(times), out


_LINE = re.compile(r"K=\s*(\d+): features\s+([\d.]+) ms \| forward\s+([\d.]+) ms \| total\s+([\d.]+) ms")


def _run_script(repo: Path, args: list) -> dict:
    """{K: (features, forward, total) ms} printed by ``repo``'s copy of this script."""
    cmd = [sys.executable, str(repo / "benchmarks" / Path(__file__).name), *args]
    proc = subprocess.run(cmd, cwd=repo, env=dict(os.environ, PYTHONPATH=str(repo)), capture_output=True,
                          text=True)
    if proc.returncode != 0:
        sys.exit(f"bench_rerank_latency: `{' '.join(cmd)}` failed:\n{proc.stderr[-2000:]}")
    return {int(m[1]): tuple(float(x) for x in m.groups()[1:]) for m in _LINE.finditer(proc.stdout)}


def compare(rev: str, rounds: int, passthrough: list) -> int:
    """This tree against revision ``rev``, alternating whole runs; medians and new / old ratios."""
    repo = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory(prefix="grare-latency-") as tmp:
        old_repo = Path(tmp) / "old"
        subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", "-q", str(old_repo), rev], check=True)
        try:
            runs: dict = {"old": [], "new": []}
            pair = [("old", old_repo), ("new", repo)]
            for r in range(rounds):
                for name, tree in pair if r % 2 == 0 else pair[::-1]:
                    runs[name].append(_run_script(tree, passthrough))
        finally:
            subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(old_repo)], check=False)
    print(f"{rev} (old) vs this tree (new), {rounds} alternating runs each; medians [ms]")
    for k in sorted(runs["new"][0]):
        med = {n: [statistics.median(run[k][i] for run in runs[n]) for i in range(3)] for n in runs}
        ratio = " ".join(f"{part} {new / old:.2f}" for part, new, old in
                         zip(("features", "forward", "total"), med["new"], med["old"]))
        print(f"K={k:5d}: old total {med['old'][2]:7.2f} | new total {med['new'][2]:7.2f} "
              f"(features {med['new'][0]:.2f}, forward {med['new'][1]:.2f}) | new / old: {ratio}")
    return 0


def main(argv=None) -> int:
    import torch

    from grare_sim.rerank import GraReConfig, GraReModel, build_features, count_parameters

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--voxel-mm", type=float, default=None, help="override cfg.voxel_size_mm")
    ap.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (default 2)")
    ap.add_argument("--strict", action="store_true", help="exit 1 when a target is missed")
    ap.add_argument("--compare", metavar="REV", help="also time git revision REV, alternating whole runs")
    ap.add_argument("--rounds", type=int, default=5, help="runs of each tree with --compare (default 5)")
    args = ap.parse_args(argv)
    if args.compare:
        passthrough = ["--repeats", str(args.repeats), "--threads", str(args.threads)]
        if args.voxel_mm is not None:
            passthrough += ["--voxel-mm", str(args.voxel_mm)]
        return compare(args.compare, max(1, args.rounds), passthrough)

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg = GraReConfig() if args.voxel_mm is None else GraReConfig(voxel_size_mm=args.voxel_mm)
    model = GraReModel(cfg).eval()
    load = os.getloadavg()[0]
    print(f"GraRe full model: {count_parameters(model):,} trainable parameters; "
          f"voxel {cfg.voxel_size_mm} mm, cloud stride {cfg.cloud_stride}, threads {torch.get_num_threads()}, "
          f"load average {load:.2f} on {os.cpu_count()} CPUs")
    if load > 0.5 * (os.cpu_count() or 1):
        print("note: the machine is busy; multi-threaded torch timings suffer most (try --threads 1)")
    frame = synthetic_frame(0)
    targets = {165: 20.0, 1024: 150.0}
    ok = True
    for k, target in targets.items():
        cands = synthetic_candidates(frame, k, seed=1)
        t_feat, feats = _median_ms(lambda: build_features(frame, cands, cfg), args.repeats)

        def forward():
            with torch.inference_mode():
                return model(feats)

        t_fwd, _ = _median_ms(forward, args.repeats)
        total = t_feat + t_fwd
        valid = feats["local_valid"].sum(1).float()
        n_obj = int(len(feats["object_patches"]))
        with_obj = float((feats["object_index"] >= 0).float().mean())
        print(f"K={k:5d}: features {t_feat:7.2f} ms | forward {t_fwd:7.2f} ms | total {total:7.2f} ms "
              f"(target <= {target:.0f} ms: {'ok' if total <= target else 'MISSED'}) | "
              f"local points/cand mean {valid.mean():.0f} max {valid.max():.0f}; "
              f"{n_obj} objects, {100 * with_obj:.0f}% candidates with object context")
        ok &= total <= target
    return 0 if ok or not args.strict else 1


if __name__ == "__main__":
    sys.exit(main())
