"""EconomicGrasp parity: upstream code on MinkowskiEngine (CPU) vs our pure-torch port, stage by stage.

Random weights in the official state-dict layout (``random_state_dict``, one
generator per tensor name, so our tests rebuild them without this harness),
the same camera-frame cloud into both, every stage compared; ``--record``
writes the upstream activations as test fixtures (``tests/fixtures/eg/``)
that ``tests/test_eg.py`` compares against without MinkowskiEngine.

Reference environment (once; the build took 54 minutes here on 2 cores under a load average of ~16):

    apt-get install -y libopenblas-dev ninja-build          # Debian packages
    python3 -m venv /tmp/me-venv
    /tmp/me-venv/bin/pip install torch==2.13.0 setuptools==59.8.0 numpy==1.26.4 wheel ninja
    cd /tmp/me-build && /tmp/me-venv/bin/pip download --no-deps --no-binary :all: MinkowskiEngine==0.5.4
    tar xzf MinkowskiEngine-0.5.4.tar.gz && cd MinkowskiEngine-0.5.4
    MAX_JOBS=2 nice -n 10 /tmp/me-venv/bin/python setup.py install --cpu_only --blas=openblas
    # then, in the installed package, `Sequence` comes from collections.abc (five files; in
    # MinkowskiKernelGenerator.py the line also imports namedtuple, which stays in collections):
    cd /tmp/me-venv/lib/python3.11/site-packages/MinkowskiEngine-0.5.4-*.egg/MinkowskiEngine
    sed -i 's/from collections import Sequence, namedtuple/from collections import namedtuple\\nfrom collections.abc import Sequence/; s/from collections import Sequence$/from collections.abc import Sequence/' \\
        *.py utils/*.py

Upstream code (iSEE-Laboratory/EconomicGrasp, any checkout), unpacked e.g. with
``git -C MIRROR archive HEAD | tar -x -C /tmp/eg-upstream``. Its pointnet2 CUDA
ops are replaced here by CPU stand-ins with the kernels' semantics (plain
numpy loops, written apart from :mod:`grare_sim.nets.pointops` so that the two
check each other); ``utils.arguments`` (an argparse call at import) by a
namespace with upstream's defaults; ``.cuda()`` is a no-op.

Steps:

    # 1. frames (system python: MuJoCo scenes -> upstream input clouds)
    python3 benchmarks/parity_eg.py frames --out /tmp/eg_frames.npz
    # 2. compare (and record fixtures) in the reference environment
    /tmp/me-venv/bin/python benchmarks/parity_eg.py compare --frames /tmp/eg_frames.npz \\
        --upstream /tmp/eg-upstream [--record tests/fixtures/eg]

    # 3. latency of our port per frame (system python, 2 threads)
    nice -n 10 python3 benchmarks/parity_eg.py latency --frames /tmp/eg_frames.npz --threads 2

Prints, per configuration and stage, the largest absolute difference, the
largest value, and PASS when the difference is within 1e-5 of the scale.
"""

from __future__ import annotations
from grare_sim.robots import ur3

import argparse
import sys
import types
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

#: Fixture configurations: (name, cloud points, seed width, TDUnet init dim, TDUnet planes, seeds kept).
CONFIGS = {
    "narrow": dict(points=2048, seed_feat_dim=32, init_dim=8, planes=(8, 16, 32, 64, 24, 24, 24, 24), m_point=256),
    "full": dict(points=600, seed_feat_dim=512, init_dim=32, planes=(32, 64, 128, 256, 192, 192, 192, 192),
                 m_point=64),
    # upstream's own sizes (utils/arguments.py); compared on demand, too big for a fixture
    "upstream": dict(points=20000, seed_feat_dim=512, init_dim=32, planes=(32, 64, 128, 256, 192, 192, 192, 192),
                     m_point=1024),
}
#: Configurations recorded as fixtures by default.
FIXTURE_CONFIGS = ("narrow", "full")
#: Largest number of floats kept per stage in a fixture (rows are thinned by a stride beyond it).
FIXTURE_FLOATS = 8_000
TOL = 1e-5
WEIGHT_SEED = 13


# ---------------------------------------------------------------------------
# frames (system python)
# ---------------------------------------------------------------------------
def make_frames(out: str, suite: str, indices, seed: int) -> None:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from grare_sim.detectors import upstream_io as IO

    from grare_sim.detectors import upstream_io as UI
    from grare_sim.labelled_frames import FrameSource
    from grare_sim.sim import robot

    src = FrameSource(suite, seed, detector=None)
    clouds = {}
    for i in indices:
        src._load(i)  # the scene and camera of FrameSource.get, without detection or labels
        scene, data = src._scene, src._data
        data.qpos[:] = scene.qpos0
        for j, qj in zip(robot.ARM_JOINTS, ur3.OBSERVE_Q):
            data.qpos[scene.model.joint(j).qposadr[0]] = qj
        mujoco.mj_forward(scene.model, data)
        frame = src._camera.render(data, rng=np.random.default_rng([seed, i]))
        cloud = UI.upstream_cloud(frame, IO.sampling_rng(0, frame), 20000)
        clouds[f"{suite}_{i}"] = cloud
        print(f"{suite} scene {i}: {len(cloud)} points, z {cloud[:, 2].min():.3f}..{cloud[:, 2].max():.3f} m")
    src.close()
    np.savez_compressed(out, **clouds)
    print(f"wrote {out}")


# ---------------------------------------------------------------------------
# upstream stand-ins (reference environment)
# ---------------------------------------------------------------------------
def _fps(xyz, npoint):
    import torch

    out = np.zeros((xyz.shape[0], npoint), dtype=np.int32)
    for b, p in enumerate(xyz.detach().cpu().numpy().astype(np.float32)):
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        valid = (x * x + y * y + z * z) > np.float32(1e-3)  # sampling_gpu.cu skips |p|^2 <= 1e-3
        temp = np.full(len(p), 1e10, dtype=np.float32)
        old = 0
        for j in range(1, npoint):
            d = (x - x[old]) ** 2 + (y - y[old]) ** 2 + (z - z[old]) ** 2
            temp = np.where(valid, np.minimum(d, temp), temp)
            old = int(np.argmax(np.where(valid, temp, np.float32(-1))))
            out[b, j] = old
    return torch.from_numpy(out)


def _gather(features, idx):
    import torch

    i = idx.long()
    return torch.stack([features[b][:, i[b]] for b in range(features.shape[0])])


def _group(features, idx):
    import torch

    i = idx.long()
    return torch.stack([features[b][:, i[b]] for b in range(features.shape[0])])  # (C, M, S) per batch


def _cylinder(new_xyz, xyz, rot, radius, hmin, hmax, nsample):
    import torch

    B, M, _ = new_xyz.shape
    out = np.zeros((B, M, nsample), dtype=np.int32)
    P = xyz.detach().numpy().astype(np.float32)
    C = new_xyz.detach().numpy().astype(np.float32)
    R = rot.detach().numpy().astype(np.float32).reshape(B, M, 9)
    r2, lo, hi = np.float32(radius) ** 2, np.float32(hmin), np.float32(hmax)
    for b in range(B):
        for j in range(M):
            d = P[b] - C[b, j]
            r = R[b, j]
            xr = r[0] * d[:, 0] + r[3] * d[:, 1] + r[6] * d[:, 2]
            yr = r[1] * d[:, 0] + r[4] * d[:, 1] + r[7] * d[:, 2]
            zr = r[2] * d[:, 0] + r[5] * d[:, 1] + r[8] * d[:, 2]
            hits = np.nonzero((yr * yr + zr * zr < r2) & (xr > lo) & (xr < hi))[0][:nsample]
            if len(hits):  # first hits in index order, padded with the first (cylinder_query_gpu.cu)
                out[b, j, :] = hits[0]
                out[b, j, :len(hits)] = hits
    return torch.from_numpy(out)


def load_upstream(upstream: str, cfg: dict):
    """Import upstream's model with the stand-ins; return (module, network class factory)."""
    import torch

    up = Path(upstream)
    sys.path.insert(0, str(up))
    sys.path.insert(0, str(up / "libs" / "pointnet2"))
    ext = types.ModuleType("pointnet2._ext")
    ext.furthest_point_sampling = _fps
    ext.gather_points = _gather
    ext.group_points = _group
    ext.cylinder_query = _cylinder
    pkg = types.ModuleType("pointnet2")
    pkg._ext = ext
    sys.modules.update({"pointnet2": pkg, "pointnet2._ext": ext})
    knn = types.ModuleType("libs.knn.knn_modules")
    knn.knn = None  # training-time label matching only
    sys.modules["libs.knn.knn_modules"] = knn
    # One namespace for every import of ``cfgs`` (modules bind it at import), updated per configuration.
    args = sys.modules.get("utils.arguments") or types.ModuleType("utils.arguments")
    if not hasattr(args, "cfgs"):
        args.cfgs = argparse.Namespace()
    vars(args.cfgs).update(num_point=cfg["points"], grasp_max_width=0.1, graspness_threshold=0.1, num_view=300,
                           num_angle=12, num_depth=4, m_point=cfg["m_point"], voxel_size=0.005)
    import utils  # upstream's package

    sys.modules["utils.arguments"] = args
    utils.arguments = args
    torch.Tensor.cuda = lambda self, *a, **k: self  # CPU only
    import models.backbone as ub
    import models.economicgrasp as ueg

    class Narrow(ub.TDUnet):
        PLANES = tuple(cfg["planes"])
        INIT_DIM = cfg["init_dim"]

    ueg.TDUnet = Narrow
    return ueg


# ---------------------------------------------------------------------------
# comparison
# ---------------------------------------------------------------------------
def _sorted_rows(coords, feats):
    from grare_sim.nets.sparse import pack_keys

    order = np.argsort(pack_keys(coords).numpy(), kind="stable")
    return coords.numpy()[order], feats.detach().numpy()[order]


def run_upstream(ueg, cfg, cloud, seed, bias=None):
    """Upstream end points and backbone stages (sorted by coordinate) for one cloud."""
    import MinkowskiEngine as ME  # noqa: F401  (fails here when the reference env is missing)
    import torch

    from grare_sim.nets.economicgrasp import random_state_dict

    net = ueg.economicgrasp(seed_feat_dim=cfg["seed_feat_dim"], is_training=False).eval()
    state = random_state_dict(net.state_dict(), seed)
    if bias is not None:
        state["graspable.conv_graspable.bias"] = torch.tensor(bias, dtype=torch.float32)
    net.load_state_dict(state, strict=True)
    stages = {}
    names = {"bn0": "p1", "block1": "b1p2", "block2": "b2p4", "block3": "b3p8", "block4": "b4p16",
             "block5": "b5p8", "block6": "b6p4", "block7": "b7p2", "block8": "b8p1", "final": "final"}

    def hook(name):
        def fn(_m, _i, out):
            feats = torch.relu(out.F) if name == "p1" else out.F  # p1 is relu(bn0(conv0))
            stages[name] = _sorted_rows(out.C, feats)
        return fn

    for mod, name in names.items():
        getattr(net.backbone, mod).register_forward_hook(hook(name))
    net.cy_group.register_forward_hook(lambda _m, _i, out: stages.__setitem__("group_features", out))
    pts = cloud.astype(np.float32)
    end = {"point_clouds": torch.from_numpy(pts)[None],
           "coordinates_for_voxel": [torch.from_numpy(pts / 0.005)]}  # upstream: cloud / voxel_size, float32
    import time

    with torch.no_grad():
        c0 = time.process_time()
        end = net(end)
        grasps = ueg.pred_decode(end)[0].numpy()
        end["cpu_seconds"] = time.process_time() - c0
    return end, stages, grasps, state


def run_ours(cfg, cloud, state):
    import torch

    from grare_sim.nets.economicgrasp import EconomicGrasp, decode, official_rename

    net = EconomicGrasp(seed_feat_dim=cfg["seed_feat_dim"], planes=cfg["planes"], init_dim=cfg["init_dim"],
                        m_point=cfg["m_point"]).eval()
    net.load_state_dict({official_rename(k): v for k, v in state.items()}, strict=True)
    import time

    stages = {}
    with torch.no_grad():
        c0 = time.process_time()
        end = net(torch.from_numpy(cloud.astype(np.float32)), stages)
        seconds = time.process_time() - c0
    if end is not None:
        end["cpu_seconds"] = seconds
    ours = {k: _sorted_rows(v.C, v.F) for k, v in stages.items()}
    return end, ours, (decode(end) if end is not None and "grasp_score_pred" in end else None)


def upstream_arrays(end, stages, grasps) -> dict:
    """The upstream stage outputs as named float arrays (what the fixtures keep)."""
    out = {}
    for name, stage in stages.items():
        if name == "group_features":
            continue
        coords, feats = stage
        out[f"coords_{name}"] = coords.astype(np.int32)
        out[f"stage_{name}"] = feats.astype(np.float32)
    out["objectness_score"] = end["objectness_score"][0].numpy().T
    out["graspness_score"] = end["graspness_score"][0].numpy().reshape(-1, 1)
    out["xyz_graspable"] = end["xyz_graspable"][0].numpy()
    out["view_score"] = end["view_score"][0].numpy()
    out["grasp_top_view_inds"] = end["grasp_top_view_inds"][0].numpy().astype(np.int32).reshape(-1, 1)
    out["group_features"] = stages["group_features"][0].numpy().T
    for k in ("grasp_angle_pred", "grasp_depth_pred", "grasp_width_pred", "grasp_score_pred"):
        out[k] = end[k][0].numpy().T
    out["grasps"] = grasps
    return out


def our_arrays(end, stages, grasps) -> dict:
    out = {}
    for name, (coords, feats) in stages.items():
        out[f"coords_{name}"] = coords.astype(np.int32)
        out[f"stage_{name}"] = feats.astype(np.float32)
    out["objectness_score"] = end["objectness_score"][0].numpy().T
    out["graspness_score"] = end["graspness_score"][0].numpy().reshape(-1, 1)
    if grasps is not None:
        out["xyz_graspable"] = end["xyz_graspable"][0].numpy()
        out["view_score"] = end["view_score"][0].numpy()
        out["grasp_top_view_inds"] = end["grasp_top_view_inds"][0].numpy().astype(np.int32).reshape(-1, 1)
        out["group_features"] = end["group_features"][0].numpy().T
        for k in ("grasp_angle_pred", "grasp_depth_pred", "grasp_width_pred", "grasp_score_pred"):
            out[k] = end[k][0].numpy().T
        out["grasps"] = grasps
    return out


def compare(ref: dict, ours: dict) -> list[tuple[str, float, float, bool]]:
    """(name, max |diff|, max |ref|, within TOL of the scale) for every array in ``ref``."""
    rows = []
    for name, a in ref.items():
        b = ours.get(name)
        if b is None or np.shape(b) != np.shape(a):
            rows.append((name, float("inf"), float(np.abs(a).max()) if np.size(a) else 0.0, False))
            continue
        if name.startswith("coords_") or name == "grasp_top_view_inds":
            ok = bool(np.array_equal(a, b))
            rows.append((name, 0.0 if ok else float("inf"), 0.0, ok))
            continue
        diff = float(np.abs(a.astype(np.float64) - b).max()) if np.size(a) else 0.0
        scale = float(np.abs(a).max()) if np.size(a) else 0.0
        rows.append((name, diff, scale, diff <= TOL * max(1.0, scale)))
    return rows


def thin(arrays: dict) -> dict:
    """Rows ``[::step]`` of float arrays over FIXTURE_FLOATS values (a stage's coordinates follow it).

    The step is stored as ``step_<name>``; the tests take the same rows.
    """
    out = {}
    for name, a in arrays.items():
        if name.startswith("coords_"):
            continue
        step = max(1, int(np.ceil(a.size / FIXTURE_FLOATS))) if a.ndim == 2 and a.dtype.kind == "f" else 1
        out[name] = a[::step]
        if step > 1:
            out[f"step_{name}"] = np.array(step)
        if name.startswith("stage_"):
            coords = name.replace("stage_", "coords_")
            out[coords] = arrays[coords][::step]
    return out


def compare_cmd(args) -> int:
    ok_all = True
    clouds = np.load(args.frames)
    for cname in args.configs:
        cfg = CONFIGS[cname]
        ueg = load_upstream(args.upstream, cfg)
        for fname in clouds.files:
            cloud = clouds[fname][: cfg["points"]]
            # Random weights alone may leave no point graspable: set the graspable-head bias from the data.
            bias = choose_bias(ueg, cfg, cloud)
            end, stages, grasps, state = run_upstream(ueg, cfg, cloud, WEIGHT_SEED, bias=bias)
            ref = upstream_arrays(end, stages, grasps)
            o_end, o_stages, o_grasps = run_ours(cfg, cloud, state)
            ours = our_arrays(o_end, o_stages, o_grasps)
            print(f"== {cname} on {fname}: {len(cloud)} points, {float(end['D: Graspable Points']):.0f} graspable; "
                  f"forward CPU upstream {end['cpu_seconds']:.2f} s, ours {o_end['cpu_seconds']:.2f} s "
                  f"(with the hooks and stand-ins)")
            for name, diff, scale, ok in compare(ref, ours):
                ok_all &= ok
                print(f"  {name:24s} max|diff| {diff:.3e}  max|ref| {scale:.3e}  {'PASS' if ok else 'FAIL'}")
            if args.record:
                out = Path(args.record)
                out.mkdir(parents=True, exist_ok=True)
                path = out / f"{cname}_{fname}.npz"
                meta = dict(cloud=cloud.astype(np.float32), graspable_bias=np.array(bias, np.float32),
                            weight_seed=np.array(WEIGHT_SEED), m_point=np.array(cfg["m_point"]),
                            seed_feat_dim=np.array(cfg["seed_feat_dim"]), init_dim=np.array(cfg["init_dim"]),
                            planes=np.array(cfg["planes"]))
                np.savez_compressed(path, **meta, **thin(ref))
                print(f"  wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")
    print("ALL PASS" if ok_all else "SOME FAIL")
    return 0 if ok_all else 1


def choose_bias(ueg, cfg, cloud):
    """Graspable-head bias putting about a quarter of the points above upstream's graspable tests."""
    import torch

    from grare_sim.nets.economicgrasp import random_state_dict

    net = ueg.economicgrasp(seed_feat_dim=cfg["seed_feat_dim"], is_training=False).eval()
    state = random_state_dict(net.state_dict(), WEIGHT_SEED)
    state["graspable.conv_graspable.bias"] = torch.zeros(3)
    net.load_state_dict(state, strict=True)
    got = {}
    net.graspable.register_forward_hook(lambda _m, _i, out: got.update(out))

    class Stop(Exception):
        pass

    def stop(*_):
        raise Stop

    net.view.register_forward_pre_hook(stop)
    pts = cloud.astype(np.float32)
    end = {"point_clouds": torch.from_numpy(pts)[None], "coordinates_for_voxel": [torch.from_numpy(pts / 0.005)]}
    try:
        with torch.no_grad():
            net(end)
    except Stop:
        pass
    obj = got["objectness_score"][0]
    margin = (obj[1] - obj[0]).numpy()
    grasp = got["graspness_score"][0].numpy()
    return [0.0, float(-np.median(margin)), float(0.1 - np.median(grasp))]


def latency_cmd(args) -> int:
    """Seconds per frame of our port at upstream's widths and point count (random weights)."""
    import time

    import torch

    from grare_sim.detectors.upstream_io import candidates_from_grasp_array
    from grare_sim.nets import economicgrasp as N

    torch.set_num_threads(args.threads)
    model = N.EconomicGrasp().eval()
    state = N.random_state_dict(model.state_dict(), WEIGHT_SEED)
    clouds = np.load(args.frames)
    print(f"EconomicGrasp port, {N.count_parameters(model):,} parameters, torch {torch.__version__}, "
          f"{args.threads} thread(s), random weights with the graspable bias set from the data")
    rows = []
    for name in clouds.files:
        pts = torch.from_numpy(clouds[name][: N.NUM_POINT])
        # A graspable fraction like a trained model's on a bin scene: about a quarter of the points.
        state["graspable.conv_graspable.bias"] = torch.zeros(3)
        model.load_state_dict(state)
        with torch.no_grad():
            x, inverse = model.voxelize(pts)
            obj, grasp = model.graspable(model.backbone(x).F.T.unsqueeze(0))
        margin = (obj[0, 1] - obj[0, 0])[inverse].numpy()
        state["graspable.conv_graspable.bias"] = torch.tensor(
            [0.0, float(-np.median(margin)), float(0.1 - np.median(grasp[0][inverse].numpy()))])
        model.load_state_dict(state)
        for rep in range(args.repeats + 1):
            c0, t0 = time.process_time(), time.perf_counter()
            with torch.no_grad():
                x, inverse = model.voxelize(pts)
                model.backbone(x)
                c1, t1 = time.process_time(), time.perf_counter()
                end = model(pts)
            c2, t2 = time.process_time(), time.perf_counter()
            cands = candidates_from_grasp_array(N.decode(end), 300)
            c3, t3 = time.process_time(), time.perf_counter()
            backbone_cpu, backbone_wall = c1 - c0, t1 - t0
            total_cpu = (c2 - c1) + (c3 - c2)  # one full forward + decode + NMS
            total_wall = (t2 - t1) + (t3 - t2)
            if rep:  # the first pass warms the allocator
                rows.append((total_wall, total_cpu, backbone_wall, backbone_cpu))
            print(f"  {name} pass {rep}: {len(x.F)} voxels, {int(end['graspable_mask'].sum())} graspable, "
                  f"{len(cands)} candidates after NMS; frame {total_wall:.3f} s wall / {total_cpu:.3f} s CPU, "
                  f"backbone alone {backbone_wall:.3f} s wall / {backbone_cpu:.3f} s CPU")
    a = np.array(rows)
    print(f"median per frame: {np.median(a[:, 0]):.3f} s wall, {np.median(a[:, 1]):.3f} s CPU "
          f"(backbone {np.median(a[:, 2]):.3f} s wall, {np.median(a[:, 3]):.3f} s CPU); target <= 1.5 s")
    try:
        import os

        print(f"load average during the run: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    except OSError:
        pass
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("frames", help="render simulated frames into upstream input clouds (system python)")
    f.add_argument("--out", default="/tmp/eg_frames.npz")
    f.add_argument("--suite", default="test-seen")
    f.add_argument("--scenes", type=int, nargs="+", default=[1])
    f.add_argument("--seed", type=int, default=0)
    c = sub.add_parser("compare", help="upstream (MinkowskiEngine) vs ours; --record writes fixtures")
    c.add_argument("--frames", default="/tmp/eg_frames.npz")
    c.add_argument("--upstream", default="/tmp/eg-upstream", help="an unpacked EconomicGrasp checkout")
    c.add_argument("--configs", nargs="+", default=list(FIXTURE_CONFIGS), choices=list(CONFIGS))
    c.add_argument("--record", default=None, help="write fixtures to this folder")
    t = sub.add_parser("latency", help="seconds per frame of our port (system python)")
    t.add_argument("--frames", default="/tmp/eg_frames.npz")
    t.add_argument("--threads", type=int, default=2)
    t.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    if args.cmd == "latency":
        return latency_cmd(args)
    if args.cmd == "frames":
        make_frames(args.out, args.suite, args.scenes, args.seed)
        return 0
    return compare_cmd(args)


if __name__ == "__main__":
    raise SystemExit(main())
