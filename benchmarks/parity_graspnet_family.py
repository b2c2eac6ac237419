"""Record upstream GraspNet-baseline / Scale-Balanced-Grasp activations on random weights, as parity fixtures.

Runs the *upstream* model code (graspnet/graspnet-baseline and
mahaoxiang822/Scale-Balanced-Grasp ``models/``) on
the CPU, with its compiled ``pointnet2._ext`` ops replaced by the plain numpy
stand-ins below (written from the CUDA kernels' semantics, independently of
``grare_sim.nets.pointops``), on seeded random weights in the official
state-dict layout, for two simulated frames; stores the official key ->
shape layout and slices of every stage's activations under
``tests/fixtures/gn/`` and ``tests/fixtures/sbg/``. ``tests/test_gn.py`` and
``tests/test_sbg.py`` then compare our ports with them, without the upstream
code.

Install (nothing to build: upstream's model code needs only torch + numpy,
both in the system python; its CUDA extensions are not built)::

    git clone https://github.com/graspnet/graspnet-baseline /tmp/graspnet-baseline
    # recorded at commit 280c215129f759ed8649cb4e89fc5dfee55f4f80 (2025-02-17)
    git clone https://github.com/mahaoxiang822/Scale-Balanced-Grasp /tmp/sbg
    # recorded at commit 995d6f892474c91fbfcdf58f7d79589be4cbb41c (2023-05-26)
    MUJOCO_GL=egl python3 benchmarks/parity_graspnet_family.py --gn /tmp/graspnet-baseline --sbg /tmp/sbg

``--graspnetapi-python PY`` also records demo.py's post-processing of frame
0's grasps (upstream's ModelFreeCollisionDetector, graspnetAPI's nms() and
sort_by_score()) with a python that has graspnetAPI and open3d, e.g. the
venv of ``benchmarks/graspnet_crosscheck.py``
(``~/.cache/grare-sim/venv-graspnetapi/bin/python``); ``--post-only`` skips
re-recording the model stages.

SBG's ``models/graspnet.py`` imports open3d (unused at inference): a stub
module stands in. Both repositories share module names (``graspnet``,
``modules``, ``pointnet2_utils``): the harness forgets one's modules before
importing the other's.

What is recorded per frame (``frame<i>.npz``): the input cloud, the FPS
indices of sa1 and sa2 (whole), and the first ``--keep`` seeds of sa1/sa4/fp2
features, objectness, view scores and top views, the crop features (first
64 channels), the operation / tolerance outputs, and the decoded grasp
array (SBG: sa1 and fp2 indices, the transformer-1 output and each of the
four crops instead of sa2 / sa4). ``meta.json`` holds the weight seed, the
objectness shift, point counts and decoded grasps.

Stand-in semantics (pointnet2/_ext_src/src/*_gpu.cu): FPS from index 0,
distances from 1e10, points with |p|^2 <= 1e-3 skipped, equal maxima to the
lowest (k % block, k); ball / cylinder query: the first n hits in index
order padded with the first, zeros for none; three_nn: the three nearest in
(distance, index) order, squared distances (ThreeNN takes the sqrt).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import types
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from grare_sim.detectors import upstream_io as IO  # noqa: E402

from grare_sim.detectors import upstream_io as UI  # noqa: E402

from grare_sim.detectors import upstream_weights as UW  # noqa: E402
from grare_sim.detectors.base import synthetic_tabletop_frame  # noqa: E402


# --------------------------------------------------------------------------
# numpy stand-ins for pointnet2._ext (one query at a time, as the kernels)
# --------------------------------------------------------------------------
def _opt_n_threads(n: int) -> int:
    import math

    return max(min(1 << int(math.log(float(n)) / math.log(2.0)), 512), 1)


def _fps(points, npoint):
    pts = points[0].numpy()
    n = len(pts)
    bs = _opt_n_threads(n)
    order = np.lexsort((np.arange(n), np.arange(n) % bs))  # the reduction's preference among equal maxima
    mag = (pts[:, 0] * pts[:, 0] + pts[:, 1] * pts[:, 1]) + pts[:, 2] * pts[:, 2]
    live = order[mag[order] > np.float32(1e-3)]
    temp = np.full(n, 1e10, np.float32)
    out = np.zeros(npoint, np.int32)
    old = 0
    for j in range(1, npoint):
        if len(live):
            q = pts[live]
            d = ((q[:, 0] - pts[old, 0]) ** 2 + (q[:, 1] - pts[old, 1]) ** 2) + (q[:, 2] - pts[old, 2]) ** 2
            temp[live] = np.minimum(d.astype(np.float32), temp[live])
            old = int(live[int(np.argmax(temp[live]))])
        out[j] = old
    return torch.from_numpy(out)[None]


def _first(hit, ns):
    k = np.flatnonzero(hit)[:ns]
    row = np.zeros(ns, np.int32)
    if len(k):
        row[:] = k[0]
        row[: len(k)] = k
    return row


def _ball_query(new_xyz, xyz, radius, nsample):
    c, p = new_xyz[0].numpy(), xyz[0].numpy()
    r2 = np.float32(radius) * np.float32(radius)
    rows = [_first(((q[0] - p[:, 0]) ** 2 + (q[1] - p[:, 1]) ** 2) + (q[2] - p[:, 2]) ** 2 < r2, nsample) for q in c]
    return torch.from_numpy(np.stack(rows))[None]


def _cylinder_query(new_xyz, xyz, rot, radius, hmin, hmax, nsample):
    c, p, R = new_xyz[0].numpy(), xyz[0].numpy(), rot[0].numpy()
    f = np.float32
    rows = []
    for q, r in zip(c, R):
        x, y, z = p[:, 0] - q[0], p[:, 1] - q[1], p[:, 2] - q[2]
        xr = (r[0] * x + r[3] * y) + r[6] * z
        yr = (r[1] * x + r[4] * y) + r[7] * z
        zr = (r[2] * x + r[5] * y) + r[8] * z
        rows.append(_first((yr * yr + zr * zr < f(radius) * f(radius)) & (xr > f(hmin)) & (xr < f(hmax)), nsample))
    return torch.from_numpy(np.stack(rows))[None]


def _gather_points(features, idx):
    return features[:, :, idx[0].long()]


def _group_points(features, idx):
    return features[:, :, idx[0].long()]  # (B, C, M, S)


def _three_nn(unknown, known):
    u, k = unknown[0].numpy(), known[0].numpy()
    d_all, i_all = [], []
    for q in u:
        d = ((q[0] - k[:, 0]) ** 2 + (q[1] - k[:, 1]) ** 2) + (q[2] - k[:, 2]) ** 2
        i = np.argsort(d, kind="stable")[:3]
        d_all.append(d[i])
        i_all.append(i)
    dist2 = torch.from_numpy(np.stack(d_all).astype(np.float32))[None]
    return dist2, torch.from_numpy(np.stack(i_all).astype(np.int32))[None]


def _three_interpolate(features, idx, weight):
    f = features[0]
    i, w = idx[0].long(), weight[0]
    out = (f[:, i[:, 0]] * w[:, 0] + f[:, i[:, 1]] * w[:, 1]) + f[:, i[:, 2]] * w[:, 2]
    return out[None]


def install_stand_ins() -> None:
    """Register ``pointnet2._ext`` and ``knn_modules`` stand-ins before upstream code imports them."""
    ext = types.ModuleType("pointnet2._ext")
    ext.furthest_point_sampling = _fps
    ext.gather_points = _gather_points
    ext.ball_query = _ball_query
    ext.cylinder_query = _cylinder_query
    ext.group_points = _group_points
    ext.three_nn = _three_nn
    ext.three_interpolate = _three_interpolate
    pkg = types.ModuleType("pointnet2")
    pkg.__path__ = []
    pkg._ext = ext
    sys.modules["pointnet2"] = pkg
    sys.modules["pointnet2._ext"] = ext
    knn = types.ModuleType("knn_modules")

    def _no_knn(*a, **k):
        raise RuntimeError("knn is only used for training labels")

    knn.knn = _no_knn
    sys.modules["knn_modules"] = knn
    sys.modules["knn_pytorch"] = types.ModuleType("knn_pytorch")


_UPSTREAM_NAMES: set = set()


def _import_upstream(repo: Path, module: str):
    """Import ``module`` from ``repo/models`` with upstream's sys.path; forget earlier upstream imports first
    (graspnet-baseline and Scale-Balanced-Grasp share module names)."""
    for name in list(_UPSTREAM_NAMES):
        sys.modules.pop(name, None)
    install_stand_ins()
    sys.modules.setdefault("open3d", types.ModuleType("open3d"))  # imported by SBG's graspnet.py, unused at inference
    before = set(sys.modules)
    paths = [str(repo / sub) for sub in ("", "models", "pointnet2", "utils")]
    sys.path[:0] = paths
    try:
        mod = __import__(module)
    finally:
        for p in paths:
            sys.path.remove(p)
    _UPSTREAM_NAMES.update(set(sys.modules) - before)
    return mod


def upstream_graspnet(repo: Path):
    """Upstream GraspNet (demo.py settings) and its pred_decode, from a checkout of graspnet-baseline."""
    up = _import_upstream(repo, "graspnet")
    net = up.GraspNet(input_feature_dim=0, num_view=300, num_angle=12, num_depth=4, cylinder_radius=0.05,
                      hmin=-0.02, hmax_list=[0.01, 0.02, 0.03, 0.04], is_training=False)
    return net.eval(), up.pred_decode


def upstream_sbg(repo: Path):
    """Upstream Scale-Balanced-Grasp (test.py: GraspNet_MSCQ, radius 0.08) and its pred_decode."""
    up = _import_upstream(repo, "graspnet")
    net = up.GraspNet_MSCQ(input_feature_dim=0, num_view=300, num_angle=12, num_depth=4, cylinder_radius=0.08,
                           hmin=-0.02, hmax_list=[0.01, 0.02, 0.03, 0.04], is_training=False)
    return net.eval(), up.pred_decode


# --------------------------------------------------------------------------
# frames
# --------------------------------------------------------------------------
def simulated_frames():
    """Two frames: the ray-cast tabletop and a rendered bin scene (paper10 scene 1, view 0)."""
    frames = [("tabletop", synthetic_tabletop_frame())]
    try:
        from grare_sim.detectors.antipodal import AntipodalDetector
        from grare_sim.labelled_frames import FrameSource

        src = FrameSource("paper10", 0, AntipodalDetector(max_candidates=16))
        frames.append(("paper10-1", src.get(1, 0).frame))
        src.close()
    except Exception as exc:  # no renderer: a second ray-cast scene
        print(f"rendered frame unavailable ({type(exc).__name__}: {exc}); using a second tabletop")
        frames.append(("tabletop2", synthetic_tabletop_frame(
            boxes=((0.03, -0.02, 0.05, 0.03, 0.04, 1.0), (-0.06, 0.04, 0.04, 0.06, 0.09, 0.2)))))
    return frames


#: The bias of the objectness / view logits (rows 0, 1: not-object, object).
OBJECTNESS_BIAS = "view_estimator.vpmodule.conv3.bias"

def gn_slices(ep: dict, keep: int) -> dict:
    """The recorded part of each GN stage (seed axis cut to ``keep``), numpy."""
    out = {f"sa{i}_inds": ep[f"sa{i}_inds"][0].long() for i in (1, 2)}
    out["sa1_features"] = ep["sa1_features"][0, :, :keep]
    out["sa4_features"] = ep["sa4_features"][0, :, :keep]
    out.update(_head_slices(ep, keep))
    return _np(out)


def sbg_slices(ep: dict, keep: int) -> dict:
    """The recorded part of each SBG stage: GN's head stages, the transformer outputs, the four crops."""
    out = {"sa1_inds": ep["sa1_inds"][0].long(), "fp2_inds": ep["fp2_inds"][0].long()}
    out["sa1_features"] = ep["sa1_features"][0, :, :keep]  # after transformer1
    for i, crop in enumerate(ep["crop_features"], start=1):
        out[f"crop{i}_features"] = crop[0, :64, :keep]
    out.update(_head_slices(ep, keep))
    return _np(out)


def _head_slices(ep: dict, keep: int) -> dict:
    out = {"fp2_features": ep["fp2_features"][0, :, :keep], "objectness_score": ep["objectness_score"][0],
           "view_score": ep["view_score"][0, :keep], "grasp_top_view_inds": ep["grasp_top_view_inds"][0].long(),
           "grasp_top_view_xyz": ep["grasp_top_view_xyz"][0, :keep], "vp_features": ep["vp_features"][0, :64, :keep]}
    for k in ("grasp_score_pred", "grasp_angle_cls_pred", "grasp_width_pred", "grasp_tolerance_pred"):
        out[k] = ep[k][0, :, :keep]
    return out


def _np(d: dict) -> dict:
    return {k: (v.detach().numpy() if torch.is_tensor(v) else v) for k, v in d.items()}


def record(kind: str, repo: Path, out_dir: Path, points: list[int], keep: int, seed: int) -> None:
    """Run upstream ``kind`` ("gn" or "sbg") on the simulated frames; write layout, meta and frame<i>.npz."""
    net, decode = (upstream_graspnet if kind == "gn" else upstream_sbg)(repo)
    layout = {k: list(v.shape) for k, v in net.state_dict().items()}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "layout.json").write_text(json.dumps(layout, indent=0))
    state = UW.random_state_dict(layout, seed)
    net.load_state_dict(state, strict=True)
    # locals of upstream's forward, captured by hooks: the crop features and the fused vp_features
    store = {}
    stage2 = net.grasp_generator
    if kind == "gn":
        stage2.crop.register_forward_hook(lambda m, i, o: store.__setitem__("vp_features", o))
    else:
        crops = [getattr(stage2, f"crop{i}") for i in range(1, 5)]
        for j, c in enumerate(crops):
            c.register_forward_hook(lambda m, i, o, j=j: store.__setitem__(f"crop{j}", o))
        bb = net.view_estimator.backbone
        bb.sa1.register_forward_hook(lambda m, i, o: store.__setitem__("sa1_inds", o[2]))
        bb.transformer1.register_forward_hook(lambda m, i, o: store.__setitem__("sa1_features", o))
        # vp_features = fused + gated seed features: the operation net's input
        stage2.operation.register_forward_pre_hook(lambda m, a: store.__setitem__("vp_features", a[0]))
    frames = simulated_frames()
    # Random weights call every seed an object (or none); shift the objectness logit so that about half
    # of frame 0's seeds are, and both branches of the decode run. The tests apply the same shift.
    with torch.no_grad():
        ep = net({"point_clouds": torch.from_numpy(UI.upstream_cloud(frames[0][1], IO.sampling_rng(0, frames[0][1]),
                                                                     points[0]))[None]})
        d = torch.sort(ep["objectness_score"][0, 1] - ep["objectness_score"][0, 0]).values
        # the midpoint of the widest gap among the middle 10 %: no seed sits near the decision boundary,
        # where a last-bit difference would flip it
        lo = len(d) // 2 - len(d) // 20
        gaps = d[lo + 1:len(d) - lo] - d[lo:len(d) - lo - 1]
        j = lo + int(torch.argmax(gaps))
        shift = float((d[j] + d[j + 1]) / 2)
        state[OBJECTNESS_BIAS][1] -= shift
        net.load_state_dict(state, strict=True)
    meta = {"upstream": {"gn": "graspnet/graspnet-baseline", "sbg": "mahaoxiang822/Scale-Balanced-Grasp"}[kind],
            "weight_seed": seed, "objectness_bias_shift": shift, "keep": keep, "frames": []}
    for i, ((name, frame), n) in enumerate(zip(frames, points)):
        cloud = UI.upstream_cloud(frame, IO.sampling_rng(0, frame), n)
        with torch.no_grad():
            ep = net({"point_clouds": torch.from_numpy(cloud)[None]})
            ep["vp_features"] = store["vp_features"]
            if kind == "sbg":
                ep["crop_features"] = [store[f"crop{j}"] for j in range(4)]
                ep["sa1_inds"], ep["sa1_features"] = store["sa1_inds"], store["sa1_features"]
            grasps = decode(ep)[0].numpy()
        rec = (gn_slices if kind == "gn" else sbg_slices)(ep, keep)
        rec["point_clouds"] = cloud
        rec["grasps"] = grasps
        np.savez_compressed(out_dir / f"frame{i}.npz", **rec)
        pos = int((ep["objectness_score"][0].argmax(0) == 1).sum())
        meta["frames"].append({"name": name, "points": n, "grasps": len(grasps), "objectness_positive": pos})
        print(f"{kind} frame {i} ({name}, {n} points): {len(grasps)} grasps, {pos}/1024 seeds positive")
    (out_dir / "meta.json").write_text(json.dumps(meta, indent=1))


_POSTPROCESS = r"""
import sys
import numpy as np
sys.path.insert(0, sys.argv[1] + "/utils")
from collision_detector import ModelFreeCollisionDetector
from graspnetAPI import GraspGroup
d = np.load(sys.argv[2])
gg = GraspGroup(d["grasps"])
mask = ModelFreeCollisionDetector(d["scene"].astype(np.float32), voxel_size=0.01).detect(
    gg, approach_dist=0.05, collision_thresh=0.01)
kept = gg[~mask].nms().sort_by_score()
nms_all = GraspGroup(d["grasps"]).nms().sort_by_score()
np.savez_compressed(sys.argv[3], collision=mask, kept=kept.grasp_group_array, nms_all=nms_all.grasp_group_array)
"""


def record_postprocess(repo: Path, python: str, out_dir: Path) -> None:
    """demo.py's post-processing on frame 0's decoded GN grasps, by upstream's collision_detector.py and
    graspnetAPI (GraspGroup.nms, sort_by_score) in their own venv (they need open3d): ``postprocess.npz``."""
    import subprocess
    import tempfile

    rec = np.load(out_dir / "frame0.npz")
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "in.npz"
        np.savez(src, grasps=rec["grasps"], scene=rec["point_clouds"])
        script = Path(tmp) / "post.py"
        script.write_text(_POSTPROCESS)
        subprocess.run([python, str(script), str(repo), str(src), str(out_dir / "postprocess.npz")], check=True)
    post = np.load(out_dir / "postprocess.npz")
    print(f"gn post-processing: {int(post['collision'].sum())} of {len(post['collision'])} grasps collide, "
          f"{len(post['kept'])} kept after NMS; NMS alone keeps {len(post['nms_all'])}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--gn", type=Path, help="checkout of graspnet/graspnet-baseline")
    ap.add_argument("--sbg", type=Path, help="checkout of mahaoxiang822/Scale-Balanced-Grasp")
    ap.add_argument("--graspnetapi-python", default=None,
                    help="python of a venv with graspnetAPI + open3d: also record the demo's collision filter and NMS")
    ap.add_argument("--post-only", action="store_true", help="with --gn: only the post-processing, on the "
                    "recorded frame 0")
    ap.add_argument("--out", type=Path, default=ROOT / "tests" / "fixtures")
    ap.add_argument("--points", default="20000,8192", help="input points of the two frames")
    ap.add_argument("--keep", type=int, default=64, help="seeds recorded per stage")
    ap.add_argument("--seed", type=int, default=1, help="weight seed")
    args = ap.parse_args(argv)
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    points = [int(p) for p in args.points.split(",")]
    if args.gn and not args.post_only:
        record("gn", args.gn, args.out / "gn", points, args.keep, args.seed)
    if args.gn and args.graspnetapi_python:
        record_postprocess(args.gn, args.graspnetapi_python, args.out / "gn")
    if args.sbg:
        record("sbg", args.sbg, args.out / "sbg", points, args.keep, args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
