"""The probe run: its result file (JSONL, resumable) and the loop over frames and sampled grasps."""

from __future__ import annotations

import json
import os
import time

import numpy as np

from grare_sim.detectors.common import DEFAULT_DETECTOR
from grare_sim.errors import ConfigError
from grare_sim.probe.physics import HOLD_SECONDS, GraspProbe
from grare_sim.probe.sample import _label_dict, _ranked, frame_sample, label_class, probe_frames


def read_results(path: str) -> list:
    """Records of a result file; a torn last line (a killed write) is dropped."""
    if not os.path.exists(path):
        return []
    out = []
    with open(path) as f:
        lines = f.read().split("\n")
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            if i < len(lines) - 2:
                raise ConfigError(f"{path}: line {i + 1} is not JSON; the result file is damaged") from None
    return out


def _drop_torn_tail(path: str) -> None:
    """Cut a killed write's unterminated last line, so that appended records start on a line of their own."""
    if not os.path.exists(path):
        return
    with open(path, "rb+") as f:
        data = f.read()
        if data and not data.endswith(b"\n"):
            f.truncate(data.rfind(b"\n") + 1)


def _append(f, rec: dict) -> None:
    f.write(json.dumps(rec, sort_keys=True) + "\n")
    f.flush()


def _detector_digest(digest, src, pkg: str, detector_file: str | None) -> str | None:
    """A built-in detector's code spans modules (its helpers, the ported nets, the geometry layer):
    hash them all; a third-party detector's own module otherwise."""
    if not detector_file:
        return None
    if os.path.abspath(detector_file).startswith(pkg + os.sep):
        return digest(src("detectors") + src("nets") + src("geometry"))
    return digest([detector_file])


def probe_config(detector: str, seed: int, top_k: int, per_frame: int, checkpoint: str | None,
                 detector_file: str | None = None) -> dict:
    """What a result file's records depend on (a resume with another config is refused)."""
    import hashlib
    import inspect

    from grare_sim.version import __version__
    from grare_sim.rerank.checkpoint import default_checkpoint

    ck = checkpoint or default_checkpoint(detector)
    def digest(paths) -> str:
        h = hashlib.blake2b(digest_size=8)
        for p in sorted(paths):
            with open(p, "rb") as f:
                h.update(f.read())
        return h.hexdigest()

    pkg = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the grare_sim package
    src = lambda sub: [os.path.join(pkg, sub, n) for n in os.listdir(os.path.join(pkg, sub)) if n.endswith(".py")]  # noqa: E731
    from grare_sim.environment import environment
    from grare_sim.bench.config import physics_fingerprint

    # the detector's module, the labels, the cell, the executor, the loop's grasp code and GraspProbe may
    # change between a run and its resume: a resume over other code is refused (the tables' code may change)
    return {"kind": "config", "detector": detector, "seed": int(seed), "top_k": int(top_k),
            "per_frame": int(per_frame), "hold_s": HOLD_SECONDS, "checkpoint": os.path.basename(str(ck)),
            "checkpoint_hash": digest([ck]),
            "detector_source": _detector_digest(digest, src, pkg, detector_file),
            "labels_source": digest(src("labels")),
            "physics_source": physics_fingerprint()  # the cell, robot, loop (grasp code included), planners
            + "-" + hashlib.blake2b(inspect.getsource(GraspProbe).encode(), digest_size=8).hexdigest(),
            "version": __version__, "environment": environment()}


def _rank_and_sample(orders: dict, lf, seed: int, index: int, view: int, top_k: int, per_frame: int):
    """Each order's top ``top_k`` of a frame, and the stratified sample of candidates to probe (row -> weight)."""
    modes = lf.label_modes
    assert modes is not None  # FrameSource.get labels every mode it was asked for
    gn, pad = modes["graspnet"], modes["pad"]
    cands = lf.candidates
    n = len(cands)
    orders["random"].reset([seed, index, view, 29])  # each frame its own draw, resumable
    scores = {"detector": orders["detector"].score(lf.frame, cands),
              "grare": orders["grare"].score(lf.frame, cands) if n else np.zeros(0),
              "random": orders["random"].score(lf.frame, cands),
              "oracle[graspnet]": orders["oracle"].score(lf.frame, cands, gn),
              "oracle[pad]": orders["oracle"].score(lf.frame, cands, pad)}
    ranked = {o: _ranked(cands, s, gn, top_k) for o, s in scores.items()}
    strata = [(label_class(float(gn.mu[r]), bool(gn.collision[r]), bool(gn.empty[r])),
               label_class(float(pad.mu[r]), bool(pad.collision[r]), bool(pad.empty[r])))
              for r in range(n)]
    census = {r for rows in ranked.values() for r in rows}
    return ranked, frame_sample(strata, census, per_frame, np.random.default_rng([seed, index, view, 31]))


def _world_poses(lf, weights: dict) -> dict:
    """The sampled grasps in the world, as executed: a resume probes these recorded numbers (the
    detector's last bits may differ between processes; contact dynamics would amplify them)."""
    cands, T = lf.candidates, lf.frame.T_world_cam
    tcps = cands.tcp_positions() @ T[:3, :3].T + T[:3, 3]
    return {str(r): [*(T[:3, :3] @ cands.rotations[r]).ravel().tolist(), *tcps[r].tolist(),
                     float(cands.widths[r])] for r in sorted(weights)}


def _probe_grasps(probe, f, records: list, done: set, suite: str, fi: int, weights: dict, poses: dict, gn, pad) -> None:
    """Execute the frame's sampled grasps not yet probed, appending each record as it is made."""
    for r in [r for r in sorted(weights) if (suite, fi, r) not in done]:
        pose = np.asarray(json.loads(json.dumps(poses[str(r)])), dtype=np.float64)  # as recorded
        c0, w0 = time.process_time(), time.perf_counter()
        res = probe.run(pose[:9].reshape(3, 3), pose[9:12], float(pose[12]))
        rec = dict(res, kind="grasp", suite=suite, frame=fi, candidate=int(r), weight=weights[r],
                   labels={"graspnet": _label_dict(gn, r), "pad": _label_dict(pad, r)},
                   cpu_s=time.process_time() - c0, wall_s=time.perf_counter() - w0)
        _append(f, rec)
        records.append(rec)
        done.add((suite, fi, r))


def _frame_plan(sources: dict, frames: int) -> list:
    """(suite, frame) pairs: round robin over the suites, each alternating its easy-to-hard spread (a stopped
    run covers all)."""
    plan = []
    for suite, src in sources.items():
        picked = probe_frames(src.suite.num_scenes, frames)
        plan.append([(suite, fi) for fi in picked[::2] + picked[1::2]])
    return [x for rnd in zip(*plan) for x in rnd] + [x for p in plan for x in p[min(map(len, plan)):]]


def _check_same_config(out: str, records: list, cfg: dict) -> None:
    if records:
        old = records[0]
        diff = sorted(k for k in cfg if old.get(k) != cfg[k])
        if old.get("kind") != "config" or diff:
            raise ConfigError(f"{out} was probed with other settings ({', '.join(diff) or 'no config line'}); "
                              f"use another --out or the same options")


def run_probe(suites: list, frames: int, *, out: str, detector: str = DEFAULT_DETECTOR, seed: int = 0, top_k: int = 10,
              per_frame: int = 16, checkpoint: str | None = None, progress: bool = True,
              detector_kwargs: dict | None = None) -> list:
    """Probe ``frames`` frames of each suite, appending to ``out``; returns all records."""
    from grare_sim.detectors.base import make_detector
    from grare_sim.labelled_frames import FrameSource, frame_slots
    from grare_sim.orders.base import make_order

    import sys

    det = make_detector(detector, **(detector_kwargs or {}))
    cfg = probe_config(detector, seed, top_k, per_frame, checkpoint,
                       getattr(sys.modules.get(type(det).__module__), "__file__", None))
    if detector_kwargs:  # only when given, so files probed before the option keep their identity
        cfg["detector_kwargs"] = dict(sorted(detector_kwargs.items()))
    records = read_results(out)
    _check_same_config(out, records, cfg)
    _drop_torn_tail(out)
    done = {(r["suite"], r["frame"], r["candidate"]) for r in records if r.get("kind") == "grasp"}
    framed = {(r["suite"], r["frame"]) for r in records if r.get("kind") == "frame"}
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    orders = {n: make_order(n, detector=detector, checkpoint=checkpoint) for n in ("detector", "grare", "random",
                                                                                   "oracle")}
    sources = {suite: FrameSource(suite, seed, det, label_modes=("graspnet", "pad")) for suite in suites}
    plan = _frame_plan(sources, frames)
    probe, probe_key = None, None
    try:
        with open(out, "a") as f:
            if not records:
                _append(f, cfg)
                records.append(cfg)
            for suite, fi in plan:
                frame_recs = [r for r in records if r.get("kind") == "frame" and r["suite"] == suite
                              and r["frame"] == fi]
                if frame_recs and all((suite, fi, int(c)) in done for c in frame_recs[0]["weights"]):
                    continue
                src = sources[suite]
                index, view = frame_slots(src.suite.num_scenes, fi + 1)[fi]
                lf = src.get(index, view)
                assert lf.label_modes is not None
                gn, pad = lf.label_modes["graspnet"], lf.label_modes["pad"]
                cands = lf.candidates
                n = len(cands)
                ranked, weights = _rank_and_sample(orders, lf, seed, index, view, top_k, per_frame)
                if frame_recs and (frame_recs[0]["ranked"] != ranked
                                   or frame_recs[0]["weights"] != {str(r): w for r, w in sorted(weights.items())}):
                    raise ConfigError(f"{out}: {suite} frame {fi} now ranks or samples other candidates than it "
                                      f"recorded (the frame, detector or orders changed); use another --out")
                poses = _world_poses(lf, weights)
                if frame_recs:
                    poses = frame_recs[0].get("poses", poses)
                if (suite, fi) not in framed:
                    rec = {"kind": "frame", "suite": suite, "frame": fi, "scene": index, "view": view,
                           "difficulty": lf.difficulty, "candidates": n, "ranked": ranked,
                           "weights": {str(r): w for r, w in sorted(weights.items())}, "poses": poses}
                    _append(f, rec)
                    records.append(rec)
                    framed.add((suite, fi))
                if probe_key != (suite, index):
                    if probe is not None:
                        probe.close()
                    probe, probe_key = GraspProbe(src.scene), (suite, index)
                _probe_grasps(probe, f, records, done, suite, fi, weights, poses, gn, pad)
                if progress:
                    ok = sum(1 for r in records if r.get("kind") == "grasp" and r["suite"] == suite
                             and r["frame"] == fi and r["success"])
                    print(f"probe {suite} frame {fi} (scene {index} view {view}, {lf.difficulty}): "
                          f"{len(weights)} grasps, {ok} held", flush=True)
    finally:
        if probe is not None:
            probe.close()
        for src in sources.values():
            src.close()
    return records
