"""Label time per frame on a synthetic 10-object bin scene.

Usage: python benchmarks/bench_labels.py [--repeats N] [--objects M] [--probe N]

Prints the median wall time of :func:`grare_sim.labels.label_grasps` (and of
the per-frame GraspNet AP) for K = 165 and 1024 candidates. The first call
per scene also samples the meshes; it is reported separately ("cold").

``--probe N``: also executes N grasps of test-seen frame 0 in physics with
:class:`grare_sim.probe.GraspProbe` (restore, pre-grasp, guarded approach,
close, lift 15 cm, hold 2 s) and prints CPU and wall seconds per grasp (the
target: well under a second of wall time on a quiet machine; CPU time is the
figure to quote on a loaded one).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import trimesh

from grare_sim.labels import label_grasps
from grare_sim.metrics.offline import graspnet_ap_frame
from grare_sim.types import GraspCandidates, SceneGeometry


def _box(T, half):
    return (np.asarray(T, dtype=np.float64), np.asarray(half, dtype=np.float64))


def synthetic_scene(n_objects: int = 10, seed: int = 0) -> SceneGeometry:
    """A table, an open bin (floor + 4 walls) and n random primitives on its floor.

    Objects are boxes, cylinders, spheres, capsules and two-part L shapes
    (concatenated convex parts, like the simulated collision geometry).
    """
    rng = np.random.default_rng(seed)
    table = np.eye(4)
    table[2, 3] = -0.02
    boxes = [_box(table, [0.6, 0.6, 0.02])]
    hx, hy, wall_h, wall_t = 0.2, 0.15, 0.06, 0.005
    floor = np.eye(4)
    floor[2, 3] = 0.005
    boxes.append(_box(floor, [hx, hy, 0.005]))
    for sx, sy, ex, ey in [(hx, 0, wall_t, hy), (-hx, 0, wall_t, hy), (0, hy, hx, wall_t), (0, -hy, hx, wall_t)]:
        T = np.eye(4)
        T[:3, 3] = [sx, sy, 0.01 + wall_h / 2]
        boxes.append(_box(T, [ex, ey, wall_h / 2]))
    meshes, placed = {}, []
    z0 = 0.01
    for oid in range(n_objects):
        kind = oid % 5
        if kind == 0:
            ext = rng.uniform([0.03, 0.03, 0.03], [0.08, 0.06, 0.10])
            m = trimesh.creation.box(ext)
            h = ext[2]
        elif kind == 1:
            r, h = rng.uniform(0.02, 0.04), rng.uniform(0.04, 0.12)
            m = trimesh.creation.cylinder(radius=r, height=h, sections=32)
        elif kind == 2:
            r = rng.uniform(0.025, 0.04)
            m = trimesh.creation.icosphere(subdivisions=3, radius=r)
            h = 2 * r
        elif kind == 3:
            r, L = rng.uniform(0.015, 0.025), rng.uniform(0.04, 0.08)
            m = trimesh.creation.capsule(height=L, radius=r)
            m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
            h = 2 * r
        else:
            a = trimesh.creation.box([0.08, 0.03, 0.03])
            b = trimesh.creation.box([0.03, 0.03, 0.06])
            b.apply_translation([0.025, 0, 0.015])
            a.apply_translation([0, 0, -0.015])
            m = trimesh.util.concatenate([a, b])
            h = 0.06
        m.apply_translation(-m.bounds.mean(axis=0))
        m.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0, 2 * np.pi), [0, 0, 1]))
        rad = np.linalg.norm(m.extents[:2]) / 2
        for _ in range(200):
            xy = rng.uniform([-hx + rad, -hy + rad], [hx - rad, hy - rad])
            if all(np.linalg.norm(xy - p) > rad + q for p, q in placed):
                break
        placed.append((xy, rad))
        m.apply_translation([xy[0], xy[1], z0 + h / 2 - m.bounds.mean(axis=0)[2] + (m.extents[2] - h) / 2])
        meshes[oid] = m
    return SceneGeometry(object_meshes=meshes, boxes=boxes)


def camera_pose(height: float = 0.6) -> np.ndarray:
    """T_world_cam of a camera looking straight down from ``height`` [m]."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = height
    return T


def synthetic_candidates(scene: SceneGeometry, T_world_cam: np.ndarray, k: int, seed: int = 0) -> GraspCandidates:
    """K candidates around the object surfaces, mostly from above, in the camera frame."""
    rng = np.random.default_rng(seed)
    meshes = list(scene.object_meshes.values())
    which = rng.integers(0, len(meshes), k)
    pts, nrm = np.zeros((k, 3)), np.zeros((k, 3))
    for i, m in enumerate(meshes):
        sel = np.flatnonzero(which == i)
        if len(sel):
            # Upward-facing surface, where a detector looking down proposes grasps.
            p, f = trimesh.sample.sample_surface(m, 8 * len(sel) + 64, seed=int(rng.integers(1 << 30)))
            up = np.flatnonzero(m.face_normals[f][:, 2] > 0.2)
            pick = up[rng.integers(0, len(up), len(sel))]
            pts[sel], nrm[sel] = p[pick], m.face_normals[f[pick]]
    down = np.array([0.0, 0.0, -1.0])
    x = -nrm * rng.uniform(0.0, 0.6, (k, 1)) + down * rng.uniform(0.6, 1.2, (k, 1))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    ref = rng.normal(size=(k, 3))
    y = ref - np.sum(ref * x, axis=1, keepdims=True) * x
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    z = np.cross(x, y)
    R_world = np.stack([x, y, z], axis=2)
    R_cam = np.einsum("ji,kjl->kil", T_world_cam[:3, :3], R_world)
    t_cam = (pts - T_world_cam[:3, 3]) @ T_world_cam[:3, :3]
    return GraspCandidates(
        rotations=R_cam,
        translations=t_cam,
        widths=rng.uniform(0.03, 0.085, k),
        heights=np.full(k, 0.02),
        depths=rng.choice([0.01, 0.02, 0.03, 0.04], k),
        scores=rng.random(k),
    )


def bench_probe(n: int) -> None:
    """CPU and wall seconds per grasp of :class:`grare_sim.probe.GraspProbe` on a real frame."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from grare_sim.detectors.base import make_detector
    from grare_sim.labelled_frames import FrameSource
    from grare_sim.probe import GraspProbe

    src = FrameSource("test-seen", 0, make_detector("antipodal"), label_modes=("pad",))
    lf = src.get(1, 0)
    probe = GraspProbe(src._scene)
    T = lf.frame.T_world_cam
    tcps = lf.candidates.tcp_positions() @ T[:3, :3].T + T[:3, 3]
    cpu, wall, sim, outcomes = [], [], [], {}
    for r in range(min(n, len(lf.candidates))):
        c0, w0 = time.process_time(), time.perf_counter()
        res = probe.run(T[:3, :3] @ lf.candidates.rotations[r], tcps[r], float(lf.candidates.widths[r]))
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
        sim.append(res["sim_s"])
        outcomes[res["outcome"]] = outcomes.get(res["outcome"], 0) + 1
    probe.close()
    src.close()
    print(f"probe: {len(cpu)} grasps of test-seen scene 1 view 0: CPU {np.mean(cpu):.3f} s/grasp "
          f"(median {np.median(cpu):.3f}, max {np.max(cpu):.3f}), wall {np.mean(wall):.3f} s/grasp "
          f"(median {np.median(wall):.3f}), simulated {np.mean(sim):.2f} s/grasp; outcomes {outcomes}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--objects", type=int, default=10)
    ap.add_argument("--probe", type=int, default=0, help="also time N grasps executed in physics")
    args = ap.parse_args()
    if args.probe:
        bench_probe(args.probe)
    scene = synthetic_scene(args.objects)
    T = camera_pose()
    for k in (165, 1024):
        cands = synthetic_candidates(scene, T, k)
        t0 = time.perf_counter()
        labels = label_grasps(cands, T, scene)
        cold = time.perf_counter() - t0
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            labels = label_grasps(cands, T, scene)
            times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        graspnet_ap_frame(cands, cands.scores, labels)
        t_ap = time.perf_counter() - t0
        print(
            f"K={k:5d}  label {np.median(times) * 1e3:7.1f} ms/frame (median of {args.repeats}; "
            f"cold {cold * 1e3:.1f} ms)  AP frame {t_ap * 1e3:.1f} ms  "
            f"collision {labels.collision.mean():.2f} empty {labels.empty.mean():.2f} "
            f"success@0.4 {labels.success().mean():.2f}"
        )


if __name__ == "__main__":
    main()
