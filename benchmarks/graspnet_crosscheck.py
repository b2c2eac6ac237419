"""Cross-check of the ``graspnet`` label mode against the official GraspNet evaluator.

For frames of test-seen, test-similar and test-novel (hard piles included) this exports, per
frame, the object poses, the cell's static points and the antipodal detector's candidates, and
runs graspnetAPI's own ``eval_grasp`` (NMS, assignment, collision / empty, dex-net force closure)
on them in a separate virtual environment, twice:

* **same inputs** (the logic test): the evaluator is handed grare-sim's own object models (SDF
  grid and dense surface points); its AP must equal ours exactly.
* **independent**: the evaluator's models are built from the exported meshes (the boolean union
  of each object's convex collision parts, object frame) with the reference's own tools: the SDF
  by dex-net's SDFGen (100^3, padding 5) read back by dex-net's ``SdfFile``, the surface points by
  open3d's ``sample_points_uniformly`` (one point per mm^2, seeded). Its per-frame |dAP| against
  ours is compared with the frame's noise floor (:mod:`grare_sim.labels.graspnet_noise`: the
  spread of our AP under sub-cell grid offsets, re-sampled surfaces and float32 poses).

    python benchmarks/graspnet_crosscheck.py --sdfgen /tmp/SDFGen [--frames 8] [--seed 0] [--json out.json] \\
        [--only test-novel-s001-v0,...] [--work DIR] [--reference-seeds 8]

For a frame-order outside its floor, the table names the grasps the two models score differently (rank in
the evaluator's order, both scores, the official AP on ours had that grasp alone been scored as on the
reference's models), and the range of the reference's AP with its surface re-sampled under
``--reference-seeds`` other open3d seeds: the spread the reference's own sampling leaves. ``--from-json
OUT --work DIR`` reprints (and re-measures that) from a finished run's table and export folder.

Install (the venv is built by the script on first use, into ``~/.cache/grare-sim/venv-graspnetapi``;
``--venv`` moves it):

    apt-get install -y libusb-1.0-0          # open3d needs it
    python3 -m venv ~/.cache/grare-sim/venv-graspnetapi
    V=~/.cache/grare-sim/venv-graspnetapi/bin
    $V/pip install --upgrade pip wheel setuptools  # grasp_nms' build below needs wheel
    $V/pip install -c <(echo numpy==1.23.4) numpy==1.23.4 'scipy<1.12' transforms3d==0.3.1 \\
        open3d==0.18.0 trimesh tqdm Pillow matplotlib scikit-image scikit-learn autolab_core \\
        cvxopt dill h5py ipython Cython 'opencv-python-headless<4.9'
    $V/pip install -c <(echo numpy==1.23.4) --no-build-isolation grasp_nms==1.0.2
    $V/pip install --no-deps graspnetAPI==1.2.11

SDFGen is dex-net's fork (github.com/jeffmahler/SDFGen, the one dex-net's install script
clones; ``SDFGen <obj> <dim> <padding>``), built outside this repository:

    git clone https://github.com/jeffmahler/SDFGen /tmp/SDFGen-src
    g++ -O3 -msse4.2 -mfpmath=sse -o /tmp/SDFGen /tmp/SDFGen-src/main.cpp /tmp/SDFGen-src/makelevelset3.cpp

graspnetAPI pins numpy 1.23.4 (its dex-net code uses ``np.int``) and lists the deprecated
``sklearn`` package, which pip refuses; hence ``--no-deps`` and its imports installed by name.
Nothing of graspnetAPI or SDFGen is copied into this repository: the runner half of this file
(``--runner``, run by the venv's python) imports graspnetAPI and calls its functions and the
SDFGen binary. ``--record-fixtures`` and ``--record-sdfgen`` write the figures the unit tests
compare with.
"""

from __future__ import annotations

import argparse
import contextlib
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
_REFERENCE_MODELS: dict = {}


def reference_model(obj_path: str, sdfgen: str, seed: int):
    """An object model as GraspNet's tools make it from a mesh: open3d's surface samples (one per mm^2)
    and SDFGen's SDF (100^3, padding 5) read by dex-net's SdfFile. Cached per mesh file."""
    key = (obj_path, seed)
    if key in _REFERENCE_MODELS:
        return _REFERENCE_MODELS[key]
    import open3d as o3d
    from graspnetAPI.utils.dexnet.grasping.meshpy.sdf_file import SdfFile

    mesh = o3d.io.read_triangle_mesh(obj_path)
    o3d.utility.random.seed(seed)
    n = int(np.ceil(mesh.get_surface_area() / 1e-6))
    dense = np.asarray(mesh.sample_points_uniformly(number_of_points=n).points)
    sdf_path = obj_path[:-4] + ".sdf"
    if not os.path.exists(sdf_path):
        subprocess.run([sdfgen, obj_path, "100", "5"], check=True, capture_output=True)
    _REFERENCE_MODELS[key] = (dense, SdfFile(sdf_path).read())
    return _REFERENCE_MODELS[key]


def run_official(in_dir: Path, out_path: Path, sdfgen: str = "") -> None:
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
            if f"mesh_{i}" in z.files:
                dense, sdf = reference_model(str(z[f"mesh_{i}"]), sdfgen, int(z["sample_seed"]))
            else:
                dense = z[f"dense_{i}"]
                sdf = Sdf3D(z[f"sdf_{i}"].astype(np.float64), z[f"origin_{i}"], float(z[f"res_{i}"]))
            models.append(voxel_sample_points(dense, 0.008))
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
        raise SystemExit(f"graspnetAPI does not import in {venv} "
                         "(open3d needs libusb-1.0-0: apt-get install -y libusb-1.0-0)")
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


@contextlib.contextmanager
def strict_nms():
    """Our NMS without its tie band (the C++'s strict comparisons on this CPU's last bit)."""
    from grare_sim import grasps as M

    saved = M.NMS_TIE_M, M.NMS_TIE_RAD
    M.NMS_TIE_M = M.NMS_TIE_RAD = 0.0
    try:
        yield
    finally:
        M.NMS_TIE_M, M.NMS_TIE_RAD = saved


def union_obj(asset, folder: Path) -> Path:
    """The object's convex collision parts as one watertight mesh (manifold3d's boolean union), object
    frame, written as an OBJ for SDFGen and open3d (cached by object)."""
    import trimesh

    from grare_sim.sim import objects

    path = folder / (asset.object_id.replace("/", "_") + ".obj")
    if not path.exists():
        parts = trimesh.graph.split(objects.collision_mesh(asset), only_watertight=False)
        mesh = trimesh.boolean.union(list(parts), engine="manifold") if len(parts) > 1 else parts[0]
        with open(path, "w") as fh:
            fh.writelines(f"v {x!r} {y!r} {z!r}\n" for x, y, z in np.asarray(mesh.vertices, dtype=float).tolist())
            fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in np.asarray(mesh.faces).tolist())
    return path


def export(split: str, slots, seed: int, work: Path, noise_variants: int, only=None) -> dict:
    """Both inputs of every frame (``work/same``, ``work/independent``) and grare-sim's side of it;
    with ``only`` (frame names), the other frames only draw their random order (the same draws)."""
    import grare_sim  # noqa: F401  (sets MUJOCO_GL)
    from grare_sim.detectors import make_detector
    from grare_sim.labelled_frames import FrameSource
    from grare_sim.labels import graspnet_noise as N
    from grare_sim.metrics import offline as M
    from grare_sim.labels import graspnet as G
    from grare_sim.labels.graspnet import label_graspnet, scene_from_sim
    from grare_sim.labels.labeler import label_grasps

    for sub in ("same", "independent", "meshes"):
        (work / sub).mkdir(parents=True, exist_ok=True)
    src = FrameSource(split, seed, make_detector("antipodal"), label_modes=("graspnet",))
    variants = N.perturbations(noise_variants, seed)
    ours = {}
    rng = np.random.default_rng([seed, 4242])
    names = [f"{split}-s{index:03d}-v{view}" for index, view in slots]
    last = max([k for k, n in enumerate(names) if only is None or n in only], default=-1)
    for (index, view), name in zip(slots[: last + 1], names):
        lf = src.get(index, view)
        if only is not None and name not in only:
            rng.random(len(lf.candidates))
            continue
        gs = scene_from_sim(src.scene, src._data, lf.frame.T_world_cam)
        cands = lf.candidates
        labels = label_graspnet(cands, gs)
        noisy = N.perturbed_labels(cands, src.scene, src._data, lf.frame.T_world_cam, variants)
        # what dex-net's 1e-10 rule decides: the labels with the rule off, per family of the assigned object
        free = label_graspnet(cands, gs, min_a=0.0)
        fam = np.array([src.scene.assets[i].family if i >= 0 else "-" for i in labels.object_id])
        decided = labels.graspnet_score() != free.graspnet_score()
        # float32 poses alone, in both label modes (pad: the camera pose rounded, the same relative change)
        g32 = G.GraspnetScene(gs.object_ids, gs.models, gs.poses.astype(np.float32).astype(np.float64), gs.table)
        lab32 = label_graspnet(cands, g32)
        T32 = lf.frame.T_world_cam.astype(np.float32).astype(np.float64)
        pad = label_grasps(cands, lf.frame.T_world_cam, src.scene.geometry(src._data))
        pad32 = label_grasps(cands, T32, src.scene.geometry(src._data))
        orders = {"detector": cands.scores, "random": rng.random(len(cands))}
        same = {"n_objects": np.array(len(gs.models)), "table": gs.table}
        indep = {"n_objects": np.array(len(gs.models)), "table": gs.table, "sample_seed": np.array(seed)}
        for i, (m, p, a) in enumerate(zip(gs.models, gs.poses, src.scene.assets)):
            same.update({f"dense_{i}": m.dense, f"sdf_{i}": m.sdf, f"origin_{i}": m.origin,
                         f"res_{i}": np.array(m.res), f"pose_{i}": p})
            indep.update({f"mesh_{i}": np.array(str(union_obj(a, work / "meshes"))), f"pose_{i}": p})
        entry = {"difficulty": lf.difficulty, "candidates": len(cands),
                 "families": sorted({a.family for a in src.scene.assets}),
                 "rule": {f: [int(np.sum(fam == f)), int(np.sum(decided & (fam == f)))] for f in sorted(set(fam))},
                 "pad_labels_changed_f32": int(np.sum(pad.graspnet_score() != pad32.graspnet_score())),
                 "graspnet_labels_changed_f32": int(np.sum(labels.graspnet_score() != lab32.graspnet_score()))}
        for order, sc in orders.items():
            same[f"grasps_{order}"] = indep[f"grasps_{order}"] = grasp_array(cands, sc)
            res = M.graspnet_ap_frame(cands, sc, labels)
            var = [M.graspnet_ap_frame(cands, sc, lab)["AP"] for lab in noisy]
            with strict_nms():
                strict = M.graspnet_ap_frame(cands, sc, labels)["AP"]
            op = lf.object_points
            entry[order] = {"AP": res["AP"], "AP_strict_nms": strict, "ranked": res["ranked"].tolist(),
                            "AP_variants": var, "floor": N.spread([res["AP"], *var]),
                            "AP_rule_off": M.graspnet_ap_frame(cands, sc, free)["AP"],
                            "AP_f32": M.graspnet_ap_frame(cands, sc, lab32)["AP"],
                            "AP_pad": M.graspnet_ap_frame(cands, sc, pad, object_points=op)["AP"],
                            "AP_pad_f32": M.graspnet_ap_frame(cands, sc, pad32, object_points=op)["AP"]}
        entry["score"] = labels.graspnet_score().tolist()
        entry["translations"] = cands.translations.tolist()
        np.savez(work / "same" / f"{name}.npz", **same)
        np.savez(work / "independent" / f"{name}.npz", **indep)
        ours[name] = entry
    src.close()
    return ours


def record_fixtures(py: Path, work: Path, out: Path) -> None:
    """Run the official code on the synthetic cases of tests/test_labels_graspnet.py; write its figures."""
    import importlib.util

    import trimesh

    from grare_sim.labels import graspnet as G

    test_file = Path(__file__).parents[1] / "tests" / "test_labels_graspnet.py"
    spec = importlib.util.spec_from_file_location("tlg", test_file)
    tlg = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tlg)
    (work / "synthetic").mkdir(parents=True, exist_ok=True)
    gs, c = tlg.synthetic_scene(), tlg.synthetic_grasps()
    arrays = {"n_objects": np.array(len(gs.models)), "table": gs.table, "grasps_detector": grasp_array(c, c.scores)}
    for i, (m, p) in enumerate(zip(gs.models, gs.poses)):
        arrays.update({f"dense_{i}": m.dense, f"sdf_{i}": m.sdf, f"origin_{i}": m.origin,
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
    np.savez(work / "fixtures.npz", cyl_sdf=cyl.sdf, cyl_origin=cyl.origin, cyl_res=cyl.res,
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


def read_sdf_file(path: Path):
    """An SDFGen .sdf text file: (values (ni, nj, nk) with i fastest in the file, origin, dx), as dex-net's
    SdfFile reads it."""
    lines = path.read_text().split()
    dims = [int(x) for x in lines[:3]]
    origin = np.array([float(x) for x in lines[3:6]])
    vals = np.array([float(x) for x in lines[7:]]).reshape(dims[::-1]).transpose(2, 1, 0)
    return vals, origin, float(lines[6])


def fixture_mesh():
    """A tilted, off-centre heptagonal prism: no extent, centre or face aligned with the grid."""
    import trimesh

    m = trimesh.creation.cylinder(radius=0.0213, height=0.0517, sections=7)
    m.apply_transform(trimesh.transformations.rotation_matrix(0.4, [0.3, 1, 0.2]))
    m.apply_translation([0.00123, -0.00211, 0.00057])
    return m


def record_sdfgen(sdfgen: Path, work: Path, out: Path, nodes: int = 3000) -> None:
    """SDFGen's header and values on :func:`fixture_mesh` (100^3, padding 5), for tests/test_sdfgen_grid.py."""
    m = fixture_mesh()
    obj = work / "prism.obj"
    with open(obj, "w") as fh:
        fh.writelines(f"v {x!r} {y!r} {z!r}\n" for x, y, z in np.asarray(m.vertices, dtype=float).tolist())
        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in np.asarray(m.faces).tolist())
    subprocess.run([str(sdfgen), str(obj), "100", "5"], check=True, capture_output=True)
    vals, origin, dx = read_sdf_file(work / "prism.sdf")
    near = np.argwhere(np.abs(vals) < 3 * dx)  # the nodes the force-closure test reads
    pick = near[np.random.default_rng(7).choice(len(near), nodes, replace=False)]
    out.write_text(json.dumps({
        "source": "SDFGen (github.com/jeffmahler/SDFGen, dex-net's fork), SDFGen prism.obj 100 5",
        "vertices": np.asarray(m.vertices, dtype=float).tolist(), "faces": np.asarray(m.faces).tolist(),
        "dims": list(vals.shape), "origin": origin.tolist(), "dx": dx, "nodes": pick.tolist(),
        "values": [float(vals[tuple(n)]) for n in pick]}))
    print(f"wrote {out}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runner", nargs=2, metavar=("IN_DIR", "OUT_JSON"), help=argparse.SUPPRESS)
    ap.add_argument("--sdfgen", type=Path, default=Path("/tmp/SDFGen"), help="dex-net's SDFGen binary")
    ap.add_argument("--noise-variants", type=int, default=8, help="perturbed relabellings behind each frame's floor")
    ap.add_argument("--record-sdfgen", type=Path, default=None,
                    help="instead: write SDFGen's grid and values on a small mesh to this JSON")
    ap.add_argument("--runner-fixtures", nargs=2, metavar=("IN_NPZ", "OUT_JSON"), help=argparse.SUPPRESS)
    ap.add_argument("--record-fixtures", type=Path, default=None,
                    help="instead: write the official figures of the unit tests' cases to this JSON")
    ap.add_argument("--frames", type=int, default=8, help="frames per split (plus up to two hard piles)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--splits", default=",".join(SPLITS))
    ap.add_argument("--venv", type=Path, default=VENV)
    ap.add_argument("--work", type=Path, default=None, help="export folder (default: a temporary one)")
    ap.add_argument("--json", type=Path, default=None, help="write the per-frame table here")
    ap.add_argument("--only", default=None, help="comma-separated frame names (e.g. test-novel-s001-v0): "
                    "check these of the picked frames only (the others' random orders drawn as in a full run)")
    ap.add_argument("--reference-seeds", type=int, default=8, help="for each frame-order outside its floor: the "
                    "official AP on the reference's models re-sampled with this many other open3d seeds")
    ap.add_argument("--from-json", type=Path, default=None, help="instead of exporting and evaluating: the table "
                    "of an earlier run (its --json; --work must be that run's export folder)")
    args = ap.parse_args(argv)
    if args.runner:
        run_official(Path(args.runner[0]), Path(args.runner[1]), str(args.sdfgen))
        return 0
    if args.runner_fixtures:
        run_official_fixtures(Path(args.runner_fixtures[0]), Path(args.runner_fixtures[1]))
        return 0
    import tempfile

    work = args.work or Path(tempfile.mkdtemp(prefix="gn-crosscheck-"))
    work.mkdir(parents=True, exist_ok=True)
    if args.record_sdfgen:
        record_sdfgen(args.sdfgen, work, args.record_sdfgen)
        return 0
    if not args.sdfgen.exists():
        raise SystemExit(f"no SDFGen at {args.sdfgen}: build it as the docstring says, or pass --sdfgen")
    py = ensure_venv(args.venv)
    if args.record_fixtures:
        record_fixtures(py, work, args.record_fixtures)
        return 0
    if args.from_json:
        table = json.loads(args.from_json.read_text())["frames"]
    else:
        table = check_splits(args, py, work)
    for r in table:
        if "grasps" not in r:
            r["grasps"] = grasp_differences(work, r)
    if args.reference_seeds:
        reference_spread(py, work, table, args.reference_seeds, args.seed, args.sdfgen)
    print_table(table)
    if args.json:
        args.json.write_text(json.dumps({"frames": table, "summary": summary(table)}, indent=2))
    return 0


def check_splits(args, py: Path, work: Path) -> list:
    """Export every picked frame of each split, run the evaluator on both models, one row per frame-order."""
    table = []
    only = None if args.only is None else set(args.only.split(","))
    for split in args.splits.split(","):
        if only is not None and not any(n.startswith(split + "-s") for n in only):
            continue
        t = time.perf_counter()
        ours = export(split, pick_frames(split, args.frames), args.seed, work / split, args.noise_variants, only)
        official = {}
        for kind in ("same", "independent"):
            out = work / f"{split}-{kind}.json"
            subprocess.run([str(py), os.path.abspath(__file__), "--runner", str(work / split / kind), str(out),
                            "--sdfgen", str(args.sdfgen)], check=True)
            official[kind] = json.loads(out.read_text())
        for name, entry in ours.items():
            for order in ("detector", "random"):
                ap = entry[order]["AP"]
                same, indep = official["same"][name][order], official["independent"][name][order]
                agree = float(np.mean([abs(s_ - entry["score"][rows_index(entry, r)]) < 1e-9 for r, s_ in
                                       ((r[:3], r[4]) for r in indep["graspnet_score"])])) \
                    if indep["graspnet_score"] else float("nan")
                table.append({"frame": name, "split": split, "difficulty": entry["difficulty"], "order": order,
                              "families": entry["families"], "candidates": entry["candidates"], "AP_ours": ap,
                              "AP_official_same": same["AP"], "dAP_same": abs(same["AP"] - ap),
                              # against the official AP on our models: the same NMS code on both sides (ours keeps
                              # pairs at exactly 30 deg / 3 cm, which the C++ decides by its CPU's last bit)
                              "AP_official_independent": indep["AP"], "dAP_independent": abs(indep["AP"] - same["AP"]),
                              "dAP_independent_vs_ours": abs(indep["AP"] - ap),
                              "AP_ours_strict_nms": entry[order]["AP_strict_nms"],
                              "dAP_same_strict_nms": abs(same["AP"] - entry[order]["AP_strict_nms"]),
                              "floor": entry[order]["floor"], "AP_variants": entry[order]["AP_variants"],
                              **{k: entry[order][k] for k in ("AP_rule_off", "AP_f32", "AP_pad", "AP_pad_f32")},
                              "rule": entry["rule"], "pad_labels_changed_f32": entry["pad_labels_changed_f32"],
                              "graspnet_labels_changed_f32": entry["graspnet_labels_changed_f32"],
                              "label_agreement_independent": agree})
        print(f"{split}: {len(ours)} frames in {time.perf_counter() - t:.0f} s", file=sys.stderr)
    return table


def frame_ap(rows) -> float:
    """eval_scene's AP of one frame from the evaluator's scored grasps (rows: translation, score, graspnet score)."""
    s = np.array([r[4] for r in sorted(rows, key=lambda r: -r[3])])
    acc = [[np.sum((s[: k + 1] <= mu) & (s[: k + 1] > 0)) / (k + 1) for mu in MU_LIST] for k in range(TOP_K)]
    return float(100.0 * np.mean(acc))


def grasp_differences(work: Path, row) -> dict:
    """The grasps the two models score differently in one frame-order: [rank in the evaluator's order, score
    on our models, score on the reference's, official AP on ours with that one grasp scored as the reference
    scores it]; and the grasps scored on only one of the two (the assignment to objects moved)."""
    rows = {}
    for kind in ("same", "independent"):
        path = work / f"{row['split']}-{kind}.json"
        frame = json.loads(path.read_text()).get(row["frame"]) if path.is_file() else None
        if frame is None:
            return {}
        rows[kind] = {tuple(np.round(r[:3], 9)): r for r in frame[row["order"]]["graspnet_score"]}
    a, b = rows["same"], rows["independent"]
    ranked = sorted(a, key=lambda k: -a[k][3])
    differ = []
    for i, k in enumerate(ranked):
        if k in b and a[k][4] != b[k][4]:
            alone = [b[k] if j == k else a[j] for j in ranked]
            differ.append([i + 1, a[k][4], b[k][4], frame_ap(alone)])
    return {"differing": differ, "of": len(a), "only_ours": sum(k not in b for k in a),
            "only_reference": sum(k not in a for k in b)}


def reference_spread(py: Path, work: Path, table, n: int, seed: int, sdfgen: Path) -> None:
    """For each frame-order outside its floor: the official AP on the reference's models with the surface
    re-sampled by open3d under ``n`` other seeds (SDFGen's SDF is the same), and the spread of the
    reference's AP over those and its own seed: how much the reference's own sampling moves it."""
    out = [r for r in table if r["dAP_independent"] > r["floor"] + 1e-9]
    for split in sorted({r["split"] for r in out}):
        frames = sorted({r["frame"] for r in out if r["split"] == split})
        aps: dict = {}
        for k in range(1, n + 1):
            folder = work / split / f"reference-seed-{k}"
            folder.mkdir(parents=True, exist_ok=True)
            for f in frames:
                z = dict(np.load(work / split / "independent" / f"{f}.npz"))
                z["sample_seed"] = np.array(seed + k)
                np.savez(folder / f"{f}.npz", **z)
            subprocess.run([str(py), os.path.abspath(__file__), "--runner", str(folder), str(folder / "official.json"),
                            "--sdfgen", str(sdfgen)], check=True)
            for f, frame in json.loads((folder / "official.json").read_text()).items():
                for order, v in frame.items():
                    aps.setdefault((f, order), []).append(v["AP"])
        for r in out:
            if r["split"] == split:
                r["AP_independent_seeds"] = aps[(r["frame"], r["order"])]
                v = [r["AP_official_independent"], *r["AP_independent_seeds"]]
                r["reference_spread"] = float(max(v) - min(v))
                r["AP_same_within_reference_range"] = bool(min(v) - 1e-9 <= r["AP_official_same"] <= max(v) + 1e-9)


def rows_index(entry, translation) -> int:
    """Row of the candidate with this translation (the evaluator returns grasps, not indices)."""
    key = tuple(np.round(translation, 9))
    if "_rows" not in entry:
        entry["_rows"] = {tuple(np.round(t, 9)): i for i, t in enumerate(entry["translations"])}
    return entry["_rows"][key]


def summary(table) -> dict:
    """Per split and overall: max |dAP| of the logic test, |dAP| of the independent check (official AP on
    the reference's models against official AP on ours) against the noise floor."""
    out = {}
    for split in sorted({r["split"] for r in table}) + ["all"]:
        rows = [r for r in table if split in ("all", r["split"])]
        det = [r for r in rows if r["order"] == "detector"]
        d = np.array([r["dAP_independent"] for r in rows])
        worst = max(rows, key=lambda r: r["dAP_independent"])
        outside = [r for r in rows if r["dAP_independent"] > r["floor"] + 1e-9]
        rule: dict = {}
        for r in det:  # once per frame
            for f, (n, k) in r["rule"].items():
                rule[f] = [rule.get(f, [0, 0])[0] + n, rule.get(f, [0, 0])[1] + k]
        out[split] = {"frame_orders": len(rows), "max_dAP_same": max(r["dAP_same"] for r in rows),
                      "max_dAP_same_strict_nms": max(r["dAP_same_strict_nms"] for r in rows),
                      "rule_decided": rule,
                      "mean_abs_dAP_rule_off": float(np.mean([abs(r["AP_rule_off"] - r["AP_ours"]) for r in rows])),
                      "mean_abs_dAP_f32_graspnet": float(np.mean([abs(r["AP_f32"] - r["AP_ours"]) for r in rows])),
                      "mean_abs_dAP_f32_pad": float(np.mean([abs(r["AP_pad_f32"] - r["AP_pad"]) for r in rows])),
                      "labels_changed_f32": {"graspnet": sum(r["graspnet_labels_changed_f32"] for r in det),
                                             "pad": sum(r["pad_labels_changed_f32"] for r in det),
                                             "of": sum(r["candidates"] for r in det)},
                      "mean_dAP_independent": float(d.mean()), "median_dAP_independent": float(np.median(d)),
                      "max_dAP_independent": float(d.max()),
                      "within_floor": float(np.mean([r["dAP_independent"] <= r["floor"] + 1e-9 for r in rows])),
                      "within_floor_detector": float(np.mean([r["dAP_independent"] <= r["floor"] + 1e-9
                                                              for r in det])),
                      "within_floor_count": [int(sum(r["dAP_independent"] <= r["floor"] + 1e-9 for r in rows)),
                                             len(rows)],
                      "worst": {k: worst[k] for k in ("frame", "order", "dAP_independent", "floor")},
                      # outside the floor, the official AP on our models inside the reference's own range over
                      # open3d seeds (--reference-seeds)
                      "outside_floor_within_reference_range": [
                          int(sum(r.get("AP_same_within_reference_range", False) for r in outside)), len(outside)],
                      "mean_floor": float(np.mean([r["floor"] for r in rows])),
                      "median_floor": float(np.median([r["floor"] for r in rows]))}
    return out


def print_table(table) -> None:
    # ours: grare-sim's AP; same: official on our models (|d|: ours vs same, the NMS tie band); indep: official
    # on the reference's models (|d|: indep vs same); floor: spread of our AP under the perturbations
    head = (f"{'frame':<24}{'diff':<7}{'order':<9}{'cands':>6}{'ours':>8}{'same':>8}{'|d|':>7}{'indep':>8}"
            f"{'|d|':>7}{'floor':>7}  in")
    print(head)
    print("-" * len(head))
    for r in table:
        inside = r["dAP_independent"] <= r["floor"] + 1e-9
        print(f"{r['frame']:<24}{r['difficulty']:<7}{r['order']:<9}{r['candidates']:>6}{r['AP_ours']:>8.2f}"
              f"{r['AP_official_same']:>8.2f}{r['dAP_same']:>7.3f}{r['AP_official_independent']:>8.2f}"
              f"{r['dAP_independent']:>7.2f}{r['floor']:>7.2f}  {'yes' if inside else 'NO ' + ','.join(r['families'])}")
        if not inside:
            g = r.get("grasps") or {}
            moved = "; ".join(f"rank {k} {a:g} -> {b:g} (AP on ours {ap:.2f} with it)"
                              for k, a, b, ap in g.get("differing", []))
            print(f"    scored differently: {moved or 'none'}; scored on one model only: ours "
                  f"{g.get('only_ours', '?')}, reference {g.get('only_reference', '?')}")
            if "AP_independent_seeds" in r:
                v = [r["AP_official_independent"], *r["AP_independent_seeds"]]
                print(f"    reference re-sampled ({len(v)} open3d seeds): AP {min(v):.2f} .. {max(v):.2f} (spread "
                      f"{r['reference_spread']:.2f}); official AP on ours {r['AP_official_same']:.2f} "
                      f"{'inside' if r['AP_same_within_reference_range'] else 'OUTSIDE'} that range")
    for split, v in summary(table).items():
        print(f"{split}: {v['frame_orders']} frame-orders; same inputs max |dAP| {v['max_dAP_same']:.3f}; "
              f"independent |dAP| mean {v['mean_dAP_independent']:.2f}, median {v['median_dAP_independent']:.2f}, "
              f"max {v['max_dAP_independent']:.2f}; noise floor mean {v['mean_floor']:.2f}, median "
              f"{v['median_floor']:.2f}; within the floor {100 * v['within_floor']:.0f} % "
              f"(detector order {100 * v['within_floor_detector']:.0f} %); same inputs, strict NMS: max |dAP| "
              f"{v['max_dAP_same_strict_nms']:.3f}")
        w, (n_in, n_all) = v["worst"], v["within_floor_count"]
        n_ref, n_out = v["outside_floor_within_reference_range"]
        print(f"  within the floor {n_in}/{n_all}; worst |dAP| {w['dAP_independent']:.2f} (floor {w['floor']:.2f}, "
              f"{w['frame']} {w['order']}); outside the floor but the official AP on ours inside the reference's "
              f"own range over open3d seeds: {n_ref}/{n_out}")
        rule = ", ".join(f"{f} {k}/{n}" for f, (n, k) in v["rule_decided"].items())
        print(f"  labels decided by dex-net's 1e-10 rule (of candidates per family): {rule}; |dAP| rule off "
              f"{v['mean_abs_dAP_rule_off']:.2f}; float32 poses: labels changed graspnet "
              f"{v['labels_changed_f32']['graspnet']}, pad {v['labels_changed_f32']['pad']} of "
              f"{v['labels_changed_f32']['of']}, mean |dAP| graspnet {v['mean_abs_dAP_f32_graspnet']:.2f}, "
              f"pad {v['mean_abs_dAP_f32_pad']:.2f}")


if __name__ == "__main__":
    sys.exit(main())
