"""Mask quality and speed of the own segmenter (``--masks own``) against the simulator's segmentation.

Frames come from :class:`grare_sim.labelled_frames.FrameSource` with depth noise on, as
``grare-sim eval`` renders them; the prompts are the projected grasp points of
the antipodal detector's candidates, as GraRe uses them. For each prompt the
reference is the true object at the prompt pixel (where that pixel is
background: the object the ground-truth provider's 30 mm vote picks; prompts
with neither are left out and counted). IoU per prompt is against that
object's full true mask; a prompt that gets no mask scores 0.

The own provider sees a copy of each frame without its segmentation. Time per
frame = one ``assign`` call for the whole candidate set, segmentation
included, given the voxelised scene cloud that ``prepare_frame`` builds
anyway; wall and CPU time (process time: on a shared machine wall time also
counts other jobs' load).

    python3 benchmarks/bench_segmenter.py --frames 20

``--bin-check`` also measures the stopping rule's test
(:func:`grare_sim.perception.bin_contents.observed_objects`): views of an
empty tray that see an object (false "not empty"; jittered observation poses,
fresh depth noise each), and one-object trays, one per cached YCB object,
where it sees none (false "empty").

    python3 benchmarks/bench_segmenter.py --frames 0 --bin-check
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

from grare_sim.detectors import make_detector
from grare_sim.labelled_frames import FrameSource, frame_slots
from grare_sim.perception.segmenter import GeometricMaskProvider
from grare_sim.rerank.config import GraReConfig
from grare_sim.geometry.pointcloud import project_points, vote_object_ids
from grare_sim.geometry.pointcloud import voxel_grid as voxel_downsample
from grare_sim.perception.masks import SegmentationMaskProvider
from grare_sim.robots import ur3


def frame_inputs(frame, cands, cfg):
    """Prompts and the voxelised scene cloud, exactly as ``prepare_frame`` builds them."""
    points, rc = frame.point_cloud(stride=cfg.cloud_stride, max_depth=cfg.max_depth)
    scene, first, _ = voxel_downsample(points, cfg.voxel_size)
    uv, ok = project_points(cands.translations, frame.intrinsics, frame.depth.shape)
    return uv[ok], cands.translations[ok], (scene, rc[first])


def reference_ids(seg, uv, centers, cloud, cfg):
    """True object id per prompt: the id at the prompt pixel, else the ground-truth provider's vote."""
    col = np.rint(uv[:, 0]).astype(np.int64)
    row = np.rint(uv[:, 1]).astype(np.int64)
    ref = seg[row, col].astype(np.int64)
    scene, rc = cloud
    vote = vote_object_ids(scene, seg[rc[:, 0], rc[:, 1]], centers, cfg.prompt_radius)
    return np.where(ref >= 0, ref, vote)


def prompt_ious(masks, index, seg, ref):
    """(K,) IoU of each prompt's mask with its reference object's true mask (nan: no reference)."""
    out = np.full(len(ref), np.nan)
    cache = {}
    for k in np.flatnonzero(ref >= 0):
        key = (int(index[k]), int(ref[k]))
        if key not in cache:
            truth = seg == ref[k]
            if index[k] < 0:
                cache[key] = 0.0
            else:
                m = masks[index[k]]
                cache[key] = float(np.count_nonzero(m & truth) / max(np.count_nonzero(m | truth), 1))
        out[k] = cache[key]
    return out


def timed_assign(provider, frame, uv, centers, cloud, repeats):
    """Best-of-``repeats`` wall and CPU seconds of one assign call on a fresh frame copy (no cached labels)."""
    walls, cpus, result = [], [], None
    for _ in range(repeats):
        fresh = dataclasses.replace(frame)  # new object: the provider's per-frame cache misses
        t0, c0 = time.perf_counter(), time.process_time()
        result = provider.assign(fresh, uv, centers, cloud=cloud)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus), result


def run_split(suite, frames, seed, repeats, cfg):
    det = make_detector("antipodal")
    src = FrameSource(suite, seed, det, depth_noise=True)
    own, truth = GeometricMaskProvider(cfg), SegmentationMaskProvider(cfg)
    ious, walls, cpus, truth_walls, prompts, no_ref, no_mask = [], [], [], [], 0, 0, 0
    try:
        for index, view in sorted(frame_slots(src.suite.num_scenes, frames)):
            lf = src.get(index, view)
            frame, seg = lf.frame, np.asarray(lf.frame.segmentation)
            uv, centers, cloud = frame_inputs(frame, lf.candidates, cfg)
            blind = dataclasses.replace(frame, segmentation=None)  # the own provider never gets the truth
            w, c, (masks, idx) = timed_assign(own, blind, uv, centers, cloud, repeats)
            walls.append(w)
            cpus.append(c)
            t0 = time.perf_counter()
            truth.assign(frame, uv, centers, cloud=cloud)
            truth_walls.append(time.perf_counter() - t0)
            ref = reference_ids(seg, uv, centers, cloud, cfg)
            iou = prompt_ious(masks, idx, seg, ref)
            prompts += len(ref)
            no_ref += int(np.sum(ref < 0))
            no_mask += int(np.sum((ref >= 0) & (idx < 0)))
            ious.append(iou[ref >= 0])
    finally:
        src.close()
    iou = np.concatenate(ious) if ious else np.zeros(0)
    ms = lambda a, q: 1000.0 * float(np.percentile(a, q))  # noqa: E731
    return {"suite": suite, "frames": len(walls), "prompts": prompts, "scored": len(iou), "no_reference": no_ref,
            "no_mask": no_mask, "mIoU": float(np.mean(iou)) if len(iou) else float("nan"),
            "iou50": float(np.mean(iou >= 0.5)) if len(iou) else float("nan"),
            "wall_med_ms": ms(walls, 50), "wall_p90_ms": ms(walls, 90), "cpu_med_ms": ms(cpus, 50),
            "cpu_p90_ms": ms(cpus, 90), "truth_med_ms": ms(truth_walls, 50)}


def _tray(object_ids, seed=0):
    """(scene, data, camera) of a tray holding ``object_ids`` at the observation pose."""
    from grare_sim.sim import cell as cellmod
    from grare_sim.sim import robot
    from grare_sim.sim.camera import DepthNoise, WristCamera
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import SceneRecipe

    scene = build_scene(SceneRecipe(suite="smoke", index=1, seed=seed, difficulty="easy", mode="packed",
                                    split="seen", object_ids=tuple(object_ids)))
    cam = WristCamera(scene.model, robot.CAMERA, scene.geom_to_object, noise=DepthNoise(),
                      workspace=cellmod.grasp_workspace())
    return scene, scene.make_data(), cam


def bin_check(views: int) -> dict:
    """False 'not empty' over ``views`` empty-tray views; false 'empty' over one-object trays."""
    import mujoco

    from grare_sim.labelled_frames import VIEW_JITTER
    from grare_sim.paths import cache_dir
    from grare_sim.perception.bin_contents import observed_objects
    from grare_sim.sim import robot

    scene, data, cam = _tray(["ycb/025_mug"])
    m = scene.model
    seen_empty, cpus = 0, []
    try:
        for v in range(views):
            rng = np.random.default_rng([v, 23])
            data.qpos[:] = scene.qpos0
            adr = m.jnt_qposadr[m.body_jntadr[scene.body_ids[0]]]
            data.qpos[adr:adr + 3] = [2.0, 2.0, 0.5]  # the mug far off the cell: an empty tray
            q = ur3.OBSERVE_Q + (rng.uniform(-1, 1, 6) * VIEW_JITTER if v else 0.0)
            for j, qj in zip(robot.ARM_JOINTS, q):
                data.qpos[m.joint(j).qposadr[0]] = qj
            mujoco.mj_forward(m, data)
            frame = dataclasses.replace(cam.render(data, rng=rng), segmentation=None)
            c0 = time.process_time()
            seen_empty += bool(observed_objects(frame))
            cpus.append(time.process_time() - c0)
    finally:
        cam.close()
    ids = sorted("ycb/" + p.name[len("ycb__"):] for p in (cache_dir() / "objects").glob("ycb__*"))
    missed = []
    for oid in ids:
        scene, data, cam = _tray([oid])
        try:
            frame = dataclasses.replace(cam.render(data, rng=np.random.default_rng(0)), segmentation=None)
        finally:
            cam.close()
        if not observed_objects(frame):
            missed.append(oid)
    return {"views": views, "seen_in_empty": seen_empty, "cpu_med_ms": 1000.0 * float(np.median(cpus)),
            "objects": len(ids), "missed": missed}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--suites", default="test-seen,test-similar,test-novel")
    ap.add_argument("--frames", type=int, default=20, help="frames per split")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3, help="timed assign calls per frame (best of)")
    ap.add_argument("--bin-check", action="store_true", help="also measure observed_objects (the stopping "
                    "rule's test) on empty and one-object trays")
    ap.add_argument("--empty-views", type=int, default=40, help="empty-tray views of --bin-check")
    ap.add_argument("--max-cpu-ms", type=float, default=None,
                    help="exit 1 if a split's median CPU time per frame exceeds this (the budget: 20)")
    args = ap.parse_args(argv)
    if args.frames < 0 or args.repeats < 1 or args.empty_views < 1:
        print("bench_segmenter: --frames must be at least 0, --repeats and --empty-views at least 1",
              file=sys.stderr)
        return 2
    cfg = GraReConfig()
    load0 = os.getloadavg()[0]
    rows = [run_split(s.strip(), args.frames, args.seed, args.repeats, cfg) for s in args.suites.split(",")
            if s.strip()] if args.frames else []
    if rows:
        hdr = (f"{'split':<13}{'frames':>7}{'prompts':>8}{'scored':>7}{'no mask':>8}{'mIoU':>7}{'IoU>=.5':>8}"
               f"{'wall med':>9}{'p90':>7}{'cpu med':>8}{'p90':>7}{'truth':>7}")
        print(f"own segmenter vs ground truth; antipodal prompts; depth noise on; seed {args.seed}; "
              f"times [ms] per frame, whole candidate set, best of {args.repeats}")
        print(hdr)
        for r in rows:
            print(f"{r['suite']:<13}{r['frames']:>7}{r['prompts']:>8}{r['scored']:>7}{r['no_mask']:>8}"
                  f"{r['mIoU']:>7.3f}{r['iou50']:>8.1%}{r['wall_med_ms']:>9.1f}{r['wall_p90_ms']:>7.1f}"
                  f"{r['cpu_med_ms']:>8.1f}{r['cpu_p90_ms']:>7.1f}{r['truth_med_ms']:>7.1f}")
        print(f"(scored = prompts with a reference object; 'truth' = the ground-truth provider's wall time; "
              f"load average {load0:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    if args.bin_check:
        b = bin_check(args.empty_views)
        print(f"observed_objects: {b['seen_in_empty']}/{b['views']} empty-tray views see an object (CPU median "
              f"{b['cpu_med_ms']:.1f} ms); {len(b['missed'])}/{b['objects']} one-object trays (YCB) seen empty"
              + (f": {', '.join(b['missed'])}" if b["missed"] else ""))
    if args.max_cpu_ms is not None and any(r["cpu_med_ms"] > args.max_cpu_ms for r in rows):
        print(f"FAIL: median CPU time per frame above {args.max_cpu_ms:g} ms")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
