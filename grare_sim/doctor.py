"""``grare-sim doctor``: is this machine the same instrument as the one that recorded the golden references?

Each layer of the pipeline is rebuilt from an empty object cache and measured:
objects (one YCB mesh and one procedural object per family), the settled pose of
one scene, its first RGB-D frame, the antipodal candidates of that frame,
GraRe's scores on them, and one short episode per order. The measurements are
compared with ``golden/reference.json``, layer by layer, so a mismatch names
the layer that moved first and its first differing value. Exact fields
(counts, outcomes, hashes of integer data) must be equal; float fields must
agree within the layer's tolerance (:data:`TOLERANCE`); a layer whose float
bytes are also equal is reported "same, bit for bit".

``python -m grare_sim.doctor --write`` records a new reference (after a lock
refresh whose changes were checked).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
from pathlib import Path
from typing import cast

import numpy as np

REFERENCE = Path(__file__).parent / "golden" / "reference.json"
LAYERS = ("objects", "settling", "rendering", "detector", "grare", "loop")
#: One YCB object and one procedural object per family: hull and coacd builds, seconds each.
OBJECTS = ("ycb/031_spoon", "ycb/009_gelatin_box", "proc/box/0", "proc/cylinder/1018", "proc/ellipsoid/1023",
           "proc/superquadric/19", "proc/blob/1023", "proc/cup/1011", "proc/bowl/15")
SUITE, SCENE, SEED = "smoke", 1, 0
ORDERS = ("detector", "grare")
MAX_CYCLES = 2
#: Absolute tolerance of a layer's float fields, in the layer's units (m, kg, rad, 8-bit levels, scores).
TOLERANCE = {"objects": 1e-9, "settling": 1e-9, "rendering": 1e-5, "detector": 1e-7, "grare": 1e-4, "loop": 1e-7}
#: Rendering's colour tolerance [8-bit levels]: rasterisation may differ by one level at an edge.
RGB_LEVELS = 1.0


def _sha(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()[:16]


def _floats(a) -> list:
    return [float(x) for x in np.asarray(a, dtype=np.float64).ravel()]


# --------------------------------------------------------------------------- measuring
def _objects() -> dict:
    import trimesh

    from grare_sim.sim import objects

    out = {}
    for oid in OBJECTS:
        a = objects.get_object(oid)
        parts = [cast(trimesh.Trimesh, trimesh.load(p, force="mesh", process=False)) for p in a.collision_paths]
        out[oid] = {"parts": len(parts), "faces": [len(p.faces) for p in parts],
                    "mass": float(a.mass), "extents": _floats(a.extents),
                    "part_volumes": [float(p.volume) for p in parts],
                    "bytes": _sha(*[np.asarray(p.vertices) for p in parts])}
    return out


def _observation(progress):
    """(scene, first observation, GraRe order) of the reference scene's first cycle."""
    from grare_sim.detectors.base import make_detector
    from grare_sim.loop.pick_loop import PickLoop
    from grare_sim.orders import make_order
    from grare_sim.bench.worker import scene_seed
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import recipe

    sseed = scene_seed(SEED, SCENE, 0)
    scene = build_scene(recipe(SUITE, SCENE, sseed))
    progress("settling")
    loop = PickLoop(scene, make_detector("antipodal"), seed=sseed, max_cycles=MAX_CYCLES)
    obs = loop.observe()
    loop.close()
    grare = make_order("grare", seed=SEED, detector="antipodal")
    grare.reset([SEED, SCENE, 0])
    return scene, obs, grare.score(obs.frame, obs.candidates)


def _episodes() -> dict:
    from grare_sim.bench.config import BenchConfig
    from grare_sim.bench.run import EpisodeTask
    from grare_sim.bench.worker import run_episode

    cfg = BenchConfig(suite=SUITE, scenes=(SCENE,), orders=ORDERS, seed=SEED, max_cycles=MAX_CYCLES)
    out = {}
    for order in ORDERS:
        rec = run_episode(cfg, EpisodeTask(order, SCENE, 0))
        out[order] = {"attempts": [[a["cycle"], a["outcome"], a["executed_slot"], a["num_candidates"],
                                    a["num_filtered"], a["object"]] for a in rec["attempts"]],
                      "gaps": [float(a["gap"]) if a.get("gap") is not None else -1.0 for a in rec["attempts"]],
                      "placed": rec["objects_placed"], "left": rec["objects_left"], "end": rec["end_reason"]}
    return out


def measure(progress=lambda layer: None) -> dict:
    """Every layer's measurements, rebuilt from an empty object cache (a temporary ``GRARE_SIM_CACHE``)."""
    import torch

    torch.set_num_threads(1)  # as bench workers run
    old = os.environ.get("GRARE_SIM_CACHE")
    with tempfile.TemporaryDirectory(prefix="grare-sim-doctor-") as tmp:
        os.environ["GRARE_SIM_CACHE"] = tmp
        try:
            out = {"objects": _objects()}
            progress("objects")
            scene, obs, grare_scores = _observation(progress)
            out["settling"] = {"qpos0": _floats(scene.qpos0), "bytes": _sha(scene.qpos0),
                               "objects": list(scene.recipe.object_ids)}
            f, c = obs.frame, obs.candidates
            depth = np.asarray(f.depth, dtype=np.float64)
            out["rendering"] = {"shape": list(f.depth.shape), "depth_grid": _floats(depth[::24, ::32]),
                                "depth_sum": float(depth.sum()), "valid": int((f.depth > 0).sum()),
                                "rgb_mean": _floats(f.rgb.reshape(-1, 3).mean(axis=0)),
                                "rgb_grid": _floats(f.rgb[::24, ::32]), "bytes": _sha(f.depth, f.rgb)}
            progress("rendering")
            out["detector"] = {"count": len(c.scores), "scores": _floats(c.scores), "widths": _floats(c.widths),
                               "translations": _floats(c.translations), "rotations": _floats(c.rotations),
                               "bytes": _sha(c.scores, c.widths, c.translations, c.rotations)}
            progress("detector")
            top = np.argsort(-np.asarray(grare_scores, dtype=np.float64), kind="stable")[:10]
            out["grare"] = {"scores": _floats(grare_scores), "top10": [int(i) for i in top],
                            "bytes": _sha(np.asarray(grare_scores))}
            progress("grare")
            out["loop"] = _episodes()
            progress("loop")
        finally:
            if old is None:
                os.environ.pop("GRARE_SIM_CACHE", None)
            else:
                os.environ["GRARE_SIM_CACHE"] = old
    return out


# --------------------------------------------------------------------------- comparing
def _first_difference(ref, got, tol: float, path: str, layer: str) -> str | None:
    """The first value at which ``got`` leaves ``ref`` (floats within ``tol``), or None."""
    if isinstance(ref, dict) and isinstance(got, dict):
        for k in sorted(set(ref) | set(got)):
            if k == "bytes":
                continue
            if k not in ref or k not in got:
                return f"{path}{k}: {'missing here' if k not in got else 'not in the reference'}"
            d = _first_difference(ref[k], got[k], tol, f"{path}{k}.", layer)
            if d:
                return d
        return None
    if isinstance(ref, list) and isinstance(got, list):
        if len(ref) != len(got):
            return f"{path.rstrip('.')}: {len(ref)} values in the reference, {len(got)} here"
        t = RGB_LEVELS if path.startswith("rgb") else tol
        for i, (a, b) in enumerate(zip(ref, got)):
            d = _first_difference(a, b, t, f"{path.rstrip('.')}[{i}].", layer)
            if d:
                return d
        return None
    if isinstance(ref, float) and isinstance(got, (int, float)) and not isinstance(ref, bool):
        t = RGB_LEVELS if path.startswith("rgb") else tol
        if abs(ref - got) <= t:
            return None
        return f"{path.rstrip('.')}: {ref!r} in the reference, {got!r} here"
    if ref != got:
        return f"{path.rstrip('.')}: {ref!r} in the reference, {got!r} here"
    return None


def _all_bytes(d) -> list:
    if isinstance(d, dict):
        return [v for k, v in sorted(d.items()) if k == "bytes"] + [b for k, v in sorted(d.items())
                                                                     if k != "bytes" for b in _all_bytes(v)]
    return []


def compare(reference: dict, measured: dict) -> dict:
    """layer -> (verdict, first difference or None): verdict 'same, bit for bit', 'same' or 'differs'."""
    out: dict[str, tuple[str, str | None]] = {}
    for layer in LAYERS:
        ref, got = reference.get("layers", {}).get(layer), measured.get(layer)
        if ref is None or got is None:
            out[layer] = ("differs", "not measured" if got is None else "not in the reference")
            continue
        diff = _first_difference(ref, got, TOLERANCE[layer], "", layer)
        if diff:
            out[layer] = ("differs", diff)
        else:
            exact = _all_bytes(ref) == _all_bytes(got) and (layer != "loop" or ref == got)
            out[layer] = ("same, bit for bit" if exact else "same", None)
    return out


def read_reference(path: Path = REFERENCE) -> dict:
    return json.loads(path.read_text())


def code_versions() -> dict:
    """The versions of the code behind the settling and loop layers (what a run's physics fingerprint holds)."""
    from grare_sim.loop.config import LOOP_VERSION
    from grare_sim.sim.scene import SETTLE_VERSION

    return {"loop": LOOP_VERSION, "settling": SETTLE_VERSION}


#: The constant to bump when a layer's code changes its records at an unchanged environment.
VERSION_NAMES = {"loop": "grare_sim.loop.config.LOOP_VERSION", "settling": "grare_sim.sim.scene.SETTLE_VERSION"}


def check_versions(reference: dict, measured: dict, env: dict) -> None:
    """Refuse a new reference whose settling or loop layer moved in the reference's own environment
    while the code version behind it stayed: runs recorded by the old code would pass for the new."""
    from grare_sim.environment import differences
    from grare_sim.errors import ConfigError

    if not reference or differences(reference.get("environment"), env):
        return  # a new environment (a lock refresh) moves layers by itself; its versions are in the fingerprint
    old, new = reference.get("versions", {}), code_versions()
    for layer, (verdict, first) in compare(reference, measured).items():
        if layer in VERSION_NAMES and verdict == "differs" and old.get(layer) == new[layer]:
            raise ConfigError(f"the {layer} layer moved ({first}) at {VERSION_NAMES[layer]} = {new[layer]}: "
                              f"bump it, then write the reference again")


def write_reference(measured: dict, path: Path = REFERENCE) -> None:
    from grare_sim.environment import environment

    env = environment()
    check_versions(read_reference(path) if path.is_file() else {}, measured, env)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {"environment": env, "layers": measured, "versions": code_versions()}
    path.write_text(json.dumps(blob, indent=1, sort_keys=True) + "\n")


# --------------------------------------------------------------------------- the command
def report_lines(reference: dict, verdicts: dict | None) -> list[str]:
    from grare_sim.environment import LOCK_FILE, differences, environment, lock_mismatches, locked_versions

    lines = []
    env = environment()
    if LOCK_FILE.is_file():
        mism = lock_mismatches()
        more = " ..." if len(mism) > 8 else ""
        lines.append(f"lock       same: requirements.lock {env['lock']}, {len(locked_versions())} packages as pinned"
                     if not mism else f"lock       differs: requirements.lock {env['lock']}; installed / locked: "
                     f"{', '.join(mism[:8])}{more} (bash scripts/install.sh installs the lock)")
    else:
        lines.append("lock       none: an installed wheel, not a checkout (see docs/reproducibility.md)")
    diff = differences(reference.get("environment"), env)
    lines.append("environment " + ("same as the reference's" if not diff else
                                   "differs from the reference's (reference / here): " + ", ".join(diff)))
    for layer, (verdict, first) in (verdicts or {}).items():
        lines.append(f"{layer:<10} {verdict}" + (f": {first}" if first else ""))
    return lines


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="grare-sim doctor")
    add_arguments(p)
    return run(p.parse_args(argv))


def add_arguments(p) -> None:
    p.add_argument("--lock-only", action="store_true", help="only compare the installed packages with the lock")
    p.add_argument("--write", action="store_true", help="record this machine's measurements as the new reference")
    p.add_argument("--json", default=None, help="also write the measurements and verdicts to this JSON file")


def run(args) -> int:
    if args.json:
        from grare_sim.out_paths import check_out_file

        check_out_file(args.json, "--json")  # before a minute of measuring, not after
    reference = read_reference() if REFERENCE.is_file() else {}
    if args.lock_only:
        lines = report_lines(reference, None)
        print("\n".join(lines[:1]))
        return 0 if lines[0].startswith("lock       same") or "none:" in lines[0] else 1
    t0 = time.perf_counter()
    measured = measure(lambda layer: print(f"  measured {layer} ({time.perf_counter() - t0:.0f} s)", flush=True))
    if args.write:
        write_reference(measured)
        print(f"wrote {REFERENCE}")
        return 0
    verdicts = compare(reference, measured)
    print("\n".join(report_lines(reference, verdicts)))
    same = all(v != "differs" for v, _ in verdicts.values())
    print(("every layer is the same as the reference: figures from this machine are comparable with README's"
           if same else "a layer differs: figures from this machine are not comparable with README's; the first "
           "layer that differs is where to look") + f" ({time.perf_counter() - t0:.0f} s)")
    if args.json:
        from grare_sim.rundir import write_atomic

        write_atomic(Path(args.json), json.dumps({"measured": measured, "verdicts": verdicts}, indent=1))
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
