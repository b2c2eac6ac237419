"""Cross-check of the ``graspnet`` label mode against the official GraspNet evaluator.

For frames of test-seen, test-similar and test-novel (hard piles included)
this exports, per frame, the exact object models (our SDF grid and dense
surface points, object frame), the object poses, the cell's static points and
the antipodal detector's candidates, runs graspnetAPI's own ``eval_grasp``
(NMS, assignment, collision / empty, dex-net force closure) on them in a
separate virtual environment, and prints per frame the official AP, ours in
``graspnet`` mode and |dAP|, with the maximum per split.

    python benchmarks/graspnet_crosscheck.py [--frames 3] [--seed 0] [--work DIR]

Install (done by the script itself on first use, into
``~/.cache/grare-sim/venv-graspnetapi``; ``--venv`` moves it):

    apt-get install -y libusb-1.0-0          # open3d needs it
    python3 -m venv ~/.cache/grare-sim/venv-graspnetapi
    V=~/.cache/grare-sim/venv-graspnetapi/bin
    $V/pip install -c <(echo numpy==1.23.4) numpy==1.23.4 'scipy<1.12' transforms3d==0.3.1 \\
        open3d==0.18.0 trimesh tqdm Pillow matplotlib scikit-image scikit-learn autolab_core \\
        cvxopt dill h5py ipython Cython 'opencv-python-headless<4.9'
    $V/pip install -c <(echo numpy==1.23.4) --no-build-isolation grasp_nms==1.0.2
    $V/pip install --no-deps graspnetAPI==1.2.11

graspnetAPI pins numpy 1.23.4 (its dex-net code uses ``np.int``) and lists the
deprecated ``sklearn`` package, which pip refuses; hence ``--no-deps`` and its
imports installed by name. Nothing of graspnetAPI is copied into this
repository: the runner half of this file (``--runner``, run by the venv's
python) imports it and calls its functions.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

VENV = Path.home() / ".cache" / "grare-sim" / "venv-graspnetapi"
PIP_BASE = ["numpy==1.23.4", "scipy<1.12", "transforms3d==0.3.1", "open3d==0.18.0", "trimesh", "tqdm", "Pillow",
            "matplotlib", "scikit-image", "scikit-learn", "autolab_core", "cvxopt", "dill", "h5py", "ipython",
            "Cython", "opencv-python-headless<4.9"]
SPLITS = ("test-seen", "test-similar", "test-novel")
TOP_K = 50
MU_LIST = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)


# --------------------------------------------------------------------------
# Runner: executed by the venv's python; imports graspnetAPI, never grare_sim
# --------------------------------------------------------------------------
def run_official(in_dir: Path, out_path: Path) -> None:
    import logging
    import warnings

    warnings.filterwarnings("ignore")
    logging.disable(logging.CRITICAL)
    from graspnetAPI.grasp import GraspGroup
    from graspnetAPI.utils.config import get_config
    from graspnetAPI.utils.dexnet.grasping.graspable_object import GraspableObject3D
    from graspnetAPI.utils.dexnet.grasping.meshpy.mesh import Mesh3D
    from graspnetAPI.utils.dexnet.grasping.meshpy.sdf import Sdf3D
    from graspnetAPI.utils.eval_utils import eval_grasp, voxel_sample_points

    results = {}
    for path in sorted(in_dir.glob("*.npz")):
        z = np.load(path)
        n_obj = int(z["n_objects"])
        models, dexmodels, poses = [], [], []
        for i in range(n_obj):
            # what eval_scene builds from nontextured.ply and the dex-net model of each object
            models.append(voxel_sample_points(z[f"dense_{i}"], 0.008))
            sdf = Sdf3D(z[f"sdf_{i}"].astype(np.float64), z[f"origin_{i}"], float(z[f"res_{i}"]))
            dexmodels.append(GraspableObject3D(sdf, Mesh3D(np.zeros((3, 3)), np.array([[0, 1, 2]]))))
            poses.append(z[f"pose_{i}"])
        frame = {}
        for order in [k[len("grasps_"):] for k in z.files if k.startswith("grasps_")]:
            gg = GraspGroup(z[f"grasps_{order}"].copy())
            arr = gg.grasp_group_array  # eval_scene: widths clipped to [0, max_width]
            arr[arr[:, 1] < 0, 1] = 0
            arr[arr[:, 1] > 0.1, 1] = 0.1
            gg.grasp_group_array = arr
            grasp_list, score_list, coll_list = eval_grasp(gg, models, dexmodels, poses, get_config(),
                                                           table=z["table"], voxel_size=0.008, TOP_K=TOP_K)
            grasp_list = [x for x in grasp_list if len(x) != 0]
            score_list = [x for x in score_list if len(x) != 0]
            acc = np.zeros((TOP_K, len(MU_LIST)))
            rows = []
            if grasp_list:
                # eval_scene's AP arithmetic on eval_grasp's output
                g = np.concatenate(grasp_list)
                s = np.concatenate(score_list)
                idx = np.argsort(-g[:, 0])
                g, s = g[idx], s[idx]
                for f, fric in enumerate(MU_LIST):
                    for k in range(TOP_K):
                        top = s if k + 1 > len(s) else s[: k + 1]
                        acc[k, f] = np.sum(((top <= fric) & (top > 0)).astype(int)) / (k + 1)
                rows = [[float(v) for v in r[13:16]] + [float(r[0]), float(sc)] for r, sc in zip(g, s)]
            frame[order] = {"AP": float(100.0 * acc.mean()), "graspnet_score": rows}
        results[path.stem] = frame
    out_path.write_text(json.dumps(results))


def run_official_fixtures(in_path: Path, out_path: Path) -> None:
    """The official figures behind tests/test_labels_graspnet.py (see ``record_fixtures``)."""
    import logging
    import warnings

    warnings.filterwarnings("ignore")
    logging.disable(logging.CRITICAL)
    from grasp_nms import nms_grasp
    from graspnetAPI.utils.config import get_config
    from graspnetAPI.utils.dexnet.grasping.grasp import ParallelJawPtGrasp3D
    from graspnetAPI.utils.dexnet.grasping.grasp_quality_config import GraspQualityConfigFactory
    from graspnetAPI.utils.dexnet.grasping.graspable_object import GraspableObject3D
    from graspnetAPI.utils.dexnet.grasping.meshpy.mesh import Mesh3D
    from graspnetAPI.utils.dexnet.grasping.meshpy.sdf import Sdf3D
    from graspnetAPI.utils.eval_utils import get_grasp_score, voxel_sample_points

    z = np.load(in_path)
    out = {}
    # force closure of free grasps on one model, as eval_grasp scores each grasp
    sdf = Sdf3D(z["cyl_sdf"].astype(np.float64), z["cyl_origin"], float(z["cyl_res"]))
    obj = GraspableObject3D(sdf, Mesh3D(np.zeros((3, 3)), np.array([[0, 1, 2]])))
    config, fc_list, qc = get_config(), np.array([1.2, 1.0, 0.8, 0.6, 0.4, 0.2]), {}
    for v in fc_list:
        v = round(v, 2)
        config["metrics"]["force_closure"]["friction_coef"] = v
        qc[v] = GraspQualityConfigFactory.create_config(config["metrics"]["force_closure"])
    scores = []
    for c, ax, w in zip(z["cyl_centres"], z["cyl_axes"], z["cyl_widths"]):
        g = ParallelJawPtGrasp3D(ParallelJawPtGrasp3D.configuration_from_params(c, ax, w, 0.0), 0.02)
        scores.append(float(get_grasp_score(g, obj, fc_list, qc)))
    out["cylinder"] = {"centres": z["cyl_centres"].tolist(), "axes": z["cyl_axes"].tolist(),
                       "widths": z["cyl_widths"].tolist(), "official": scores}
    out["nms_30deg_kept"] = [int(len(nms_grasp(p, 0.03, 30.0 / 180 * np.pi))) for p in z["nms_pairs"]]
    out["voxel"] = {"seed": int(z["voxel_seed"]), "n": int(z["voxel_n"]),
                    "open3d": voxel_sample_points(z["voxel_points"], 0.008).tolist()}
    out_path.write_text(json.dumps(out))


# --------------------------------------------------------------------------
# Harness: grare_sim side
# --------------------------------------------------------------------------
def ensure_venv(venv: Path) -> Path:
    py = venv / "bin" / "python"
    probe = [str(py), "-c", "import graspnetAPI, open3d, grasp_nms, autolab_core"]
    if py.exists() and subprocess.run(probe, capture_output=True).returncode == 0:
        return py
    print(f"building {venv} (graspnetAPI 1.2.11 and its pins; a few minutes)", file=sys.stderr)
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    pip = [str(venv / "bin" / "pip"), "install", "-q"]
    cons = venv / "constraints.txt"
    cons.write_text("numpy==1.23.4\n")
    subprocess.run(pip + ["--upgrade", "pip", "wheel", "setuptools"], check=True)
    subprocess.run(pip + ["-c", str(cons)] + PIP_BASE, check=True)
    subprocess.run(pip + ["-c", str(cons), "--no-build-isolation", "grasp_nms==1.0.2"], check=True)
    subprocess.run(pip + ["--no-deps", "graspnetAPI==1.2.11"], check=True)
    if subprocess.run(probe, capture_output=True).returncode != 0:
        raise SystemExit(f"graspnetAPI does not import in {venv} (open3d needs libusb-1.0-0: apt-get install -y libusb-1.0-0)")
    return py


def grasp_array(cands, scores) -> np.ndarray:
    """The evaluator's (K, 17) array: score, width, height, depth, rotation (row-major), translation, object id."""
    k = len(cands)
    return np.concatenate([np.asarray(scores, dtype=np.float64)[:, None], cands.widths[:, None],
                           np.full((k, 1), 0.02), cands.depths[:, None], cands.rotations.reshape(k, 9),
                           cands.translations, np.full((k, 1), -1.0)], axis=1)


def pick_frames(split: str, frames: int):
    """The first frames of the split plus its hard piles (scene index, view)."""
    from grare_sim.labelled_frames import frame_slots
    from grare_sim.sim.suites import load_suite, recipe

    suite = load_suite(split)
    slots = frame_slots(suite.num_scenes, frames)
    hard = [i for i in range(1, suite.num_scenes + 1) if recipe(split, i, 0).difficulty == "hard"]
    for i in hard[:2]:
        if (i, 0) not in slots:
            slots.append((i, 0))
    return slots


def export(split: str, slots, seed: int, work: Path) -> dict:
    import grare_sim  # noqa: F401  (sets MUJOCO_GL)
    from grare_sim.detectors import make_detector
    from grare_sim.labelled_frames import FrameSource
    from grare_sim.labels import offline_metrics as M
    from grare_sim.labels.graspnet import label_graspnet, scene_from_sim

    src = FrameSource(split, seed, make_detector("antipodal"), label_modes=("graspnet",))
    ours = {}
    rng = np.random.default_rng([seed, 4242])
    for index, view in slots:
        lf = src.get(index, view)
        gs = scene_from_sim(src._scene, src._data, lf.frame.T_world_cam)
        cands = lf.candidates
        labels = label_graspnet(cands, gs)
        orders = {"detector": cands.scores, "random": rng.random(len(cands))}
        name = f"{split}-s{index:03d}-v{view}"
        arrays = {"n_objects": np.array(len(gs.models)), "table": gs.table}
        for i, (m, p) in enumerate(zip(gs.models, gs.poses)):
            arrays.update({f"dense_{i}": m.dense, f"sdf_{i}": m.sdf.astype(np.float32), f"origin_{i}": m.origin,
                           f"res_{i}": np.array(m.res), f"pose_{i}": p})
        entry = {"difficulty": lf.difficulty, "candidates": len(cands)}
        for order, s in orders.items():
            arrays[f"grasps_{order}"] = grasp_array(cands, s)
            res = M.graspnet_ap_frame(cands, s, labels)
            entry[order] = {"AP": res["AP"], "ranked": res["ranked"].tolist()}
        entry["mu"] = np.where(np.isfinite(labels.mu), labels.mu, -1).tolist()
        entry["score"] = labels.graspnet_score().tolist()
        np.savez(work / f"{name}.npz", **arrays)
        ours[name] = entry
    src.close()
    return ours


def record_fixtures(py: Path, work: Path, out: Path) -> None:
    """Run the official code on the synthetic cases of tests/test_labels_graspnet.py; write its figures."""
    import importlib.util

    import trimesh

    from grare_sim.labels import graspnet as G

    spec = importlib.util.spec_from_file_location("tlg", Path(__file__).parents[1] / "tests" / "test_labels_graspnet.py")
    tlg = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tlg)
    (work / "synthetic").mkdir(parents=True, exist_ok=True)
    gs, c = tlg.synthetic_scene(), tlg.synthetic_grasps()
    arrays = {"n_objects": np.array(len(gs.models)), "table": gs.table, "grasps_detector": grasp_array(c, c.scores)}
    for i, (m, p) in enumerate(zip(gs.models, gs.poses)):
        arrays.update({f"dense_{i}": m.dense, f"sdf_{i}": m.sdf.astype(np.float32), f"origin_{i}": m.origin,
                       f"res_{i}": np.array(m.res), f"pose_{i}": p})
    np.savez(work / "synthetic" / "synthetic.npz", **arrays)
    subprocess.run([str(py), os.path.abspath(__file__), "--runner", str(work / "synthetic"),
                    str(work / "synthetic.json")], check=True)
    synthetic = json.loads((work / "synthetic.json").read_text())["synthetic"]["detector"]
    cyl = G.graspnet_model(trimesh.creation.cylinder(radius=0.025, height=0.08, sections=48), disk_cache=False)
    rng = np.random.default_rng(2)
    axes = rng.normal(0, 0.3, (200, 3))
    axes[:, 0] += 1
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    pairs = []
    for R1, R2 in tlg.nms_pairs():
        c2 = type(c)(np.stack([R1, R2]), np.zeros((2, 3)), [0.05] * 2, [0.02] * 2, [0.02] * 2, [1.0, 0.5])
        pairs.append(grasp_array(c2, c2.scores))
    vox_seed, vox_n = 3, 4000
    np.savez(work / "fixtures.npz", cyl_sdf=cyl.sdf.astype(np.float32), cyl_origin=cyl.origin, cyl_res=cyl.res,
             cyl_centres=rng.uniform(-0.012, 0.012, (200, 3)), cyl_axes=axes, cyl_widths=rng.uniform(0.055, 0.09, 200),
             nms_pairs=np.stack(pairs), voxel_seed=vox_seed, voxel_n=vox_n,
             voxel_points=np.random.default_rng(vox_seed).uniform(-0.05, 0.05, (vox_n, 3)))
    subprocess.run([str(py), os.path.abspath(__file__), "--runner-fixtures", str(work / "fixtures.npz"),
                    str(work / "fixtures.json")], check=True)
    fx = json.loads((work / "fixtures.json").read_text())
    fx["synthetic"] = synthetic
    fx["source"] = "graspnetAPI 1.2.11 (eval_grasp, get_grasp_score), grasp_nms 1.0.2, open3d 0.18.0"
    out.write_text(json.dumps(fx, indent=0))
    print(f"wrote {out}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runner", nargs=2, metavar=("IN_DIR", "OUT_JSON"), help=argparse.SUPPRESS)
    ap.add_argument("--runner-fixtures", nargs=2, metavar=("IN_NPZ", "OUT_JSON"), help=argparse.SUPPRESS)
    ap.add_argument("--record-fixtures", type=Path, default=None,
                    help="instead: write the official figures of the unit tests' cases to this JSON")
    ap.add_argument("--frames", type=int, default=3, help="frames per split (plus up to two hard piles)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--splits", default=",".join(SPLITS))
    ap.add_argument("--venv", type=Path, default=VENV)
    ap.add_argument("--work", type=Path, default=None, help="export folder (default: a temporary one)")
    ap.add_argument("--json", type=Path, default=None, help="write the per-frame table here")
    args = ap.parse_args(argv)
    if args.runner:
        run_official(Path(args.runner[0]), Path(args.runner[1]))
        return 0
    if args.runner_fixtures:
        run_official_fixtures(Path(args.runner_fixtures[0]), Path(args.runner_fixtures[1]))
        return 0
    import tempfile

    py = ensure_venv(args.venv)
    work = args.work or Path(tempfile.mkdtemp(prefix="gn-crosscheck-"))
    work.mkdir(parents=True, exist_ok=True)
    if args.record_fixtures:
        record_fixtures(py, work, args.record_fixtures)
        return 0
    table, worst = [], {}
    for split in args.splits.split(","):
        t = time.perf_counter()
        (work / split).mkdir(exist_ok=True)
        ours = export(split, pick_frames(split, args.frames), args.seed, work / split)
        out = work / f"{split}-official.json"
        subprocess.run([str(py), os.path.abspath(__file__), "--runner", str(work / split), str(out)], check=True)
        official = json.loads(out.read_text())
        for name, entry in ours.items():
            for order in ("detector", "random"):
                a, b = official[name][order]["AP"], entry[order]["AP"]
                table.append({"frame": name, "split": split, "difficulty": entry["difficulty"], "order": order,
                              "candidates": entry["candidates"], "AP_official": a, "AP_ours": b, "dAP": abs(a - b)})
                worst[split] = max(worst.get(split, 0.0), abs(a - b))
        print(f"{split}: {len(ours)} frames in {time.perf_counter() - t:.0f} s", file=sys.stderr)
    head = f"{'frame':<26}{'difficulty':<10}{'order':<10}{'cands':>6}{'AP official':>13}{'AP ours':>10}{'|dAP|':>8}"
    print(head)
    print("-" * len(head))
    for r in table:
        print(f"{r['frame']:<26}{r['difficulty']:<10}{r['order']:<10}{r['candidates']:>6}{r['AP_official']:>13.3f}"
              f"{r['AP_ours']:>10.3f}{r['dAP']:>8.3f}")
    for split, w in worst.items():
        print(f"max |dAP| {split}: {w:.3f} points")
    print(f"max |dAP| overall: {max(worst.values()):.3f} points over {len(table)} frame-orders")
    if args.json:
        args.json.write_text(json.dumps({"frames": table, "max_dAP": worst}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
