"""``grare-sim probe``: analytic labels checked against physics.

For sampled candidates of offline frames (the frames ``grare-sim eval`` scores), the frame's
physics state is restored, the grasp is executed with the closed loop's own IK and controller
(:class:`grare_sim.loop.PickLoop`'s IK and :func:`grare_sim.loop.grasp_and_lift`: pre-grasp IK,
pre-shaped jaws, guarded straight approach, close, lift ``LIFT_HEIGHT``) and held ``HOLD_SECONDS``; success = the jaws still hold an object.
No transfer or release. The robot starts at the pre-grasp pose (placed there, as the frames place
the arm at the observation pose): the planned transit to it is not part of a grasp's outcome.

Sample of a frame (seeded, "census + stratified"):

* every candidate among the first ``top_k`` of the AP ranking (NMS, 10 per object, by score) of
  each order (detector, GraRe, random, oracle under each label mode) is probed, so each order's
  physics AP over its first ``top_k`` ranks is exact, not estimated;
* of the remaining candidates, ``per_frame`` more are drawn without replacement, stratified by the
  joint (graspnet, pad) label class (mu level, "no finite mu", collision, empty), allocated evenly
  over the non-empty strata (so rare mu levels are represented). Each record carries its weight
  (1 for the census, stratum size / drawn for the rest): calibration tables and AUC are
  Horvitz-Thompson estimates for all of the frame's candidates, not for the biased census.

Results are one JSON line per probed grasp keyed by (suite, frame, candidate), after one config
line and one line per frame (its orders' rankings, the sample's weights and the sampled grasps'
world poses, which a resume executes as recorded); a killed run resumes where it stopped and
prints the same table.
"""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np

from grare_sim.errors import ConfigError

HOLD_SECONDS = 2.0  # issue 12: lift 15 cm, hold 2 s
PROBE_ORDERS = ("detector", "grare", "random", "oracle[graspnet]", "oracle[pad]")
LABEL_CLASSES = ("0.2", "0.4", "0.6", "0.8", "1.0", "1.2", "no finite mu", "collision", "empty")
#: outcomes; 'unreachable' (no IK, approach from below, approach or lift meets the cell: the loop
#: would never execute it) is left out of calibration and AUC and counts as a failure in physics AP
OUTCOMES = ("success", "slip_lift", "slip_hold", "empty_grasp", "collision_approach", "collision_pregrasp",
            "unreachable", "physics")


# --------------------------------------------------------------------------
# One grasp in physics
# --------------------------------------------------------------------------
class GraspProbe:
    """Execute single grasps of one scene from its settled state (restored bit for bit each time).

    Args:
        scene: a built :class:`grare_sim.sim.scene.Scene`.
    """

    def __init__(self, scene):
        import mujoco

        from grare_sim.loop import PickLoop
        from grare_sim.planning.motion import CollisionChecker

        self._mj = mujoco
        self.loop = PickLoop(scene, detector=None, label=False, depth_noise=False)
        self.model, self.data = self.loop.model, self.loop.data
        self.checker = CollisionChecker(self.model, self.data, margin=0.01)
        self._spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._state = np.empty(mujoco.mj_stateSize(self.model, self._spec))
        mujoco.mj_getState(self.model, self.data, self._state, self._spec)
        self._robot = self.loop.executor.robot_geoms
        self._objects = np.zeros(self.model.ngeom, dtype=bool)
        self._objects[list(scene.geom_to_object)] = True
        self._static = np.zeros(self.model.ngeom, dtype=bool)
        self._static[list(self.loop.static_geoms)] = True

    def restore(self) -> None:
        """The scene's settled state, arm at observe, jaws open: reset every MjData field (contacts,
        warnings, sleep) and set the integration state taken at construction."""
        mj = self._mj
        mj.mj_resetData(self.model, self.data)
        mj.mj_setState(self.model, self.data, self._state, self._spec)
        mj.mj_forward(self.model, self.data)
        # the executor's clock too: its timeouts and stall timer compare differences of this running sum,
        # whose rounding would otherwise depend on how many grasps ran before
        self.loop.executor.sim_time = 0.0
        self.loop.executor.steps = 0

    def state(self) -> np.ndarray:
        """The current integration state (for bit-for-bit comparisons)."""
        out = np.empty_like(self._state)
        self._mj.mj_getState(self.model, self.data, out, self._spec)
        return out

    def _penetrates(self) -> bool:
        """Whether a robot geom penetrates an object or the cell (teleported pre-grasp pose)."""
        d, n = self.data, self.data.ncon
        if not n:
            return False
        g1, g2 = d.contact.geom1[:n], d.contact.geom2[:n]
        other = self._objects | self._static
        pair = (self._robot[g1] & other[g2]) | (self._robot[g2] & other[g1])
        return bool((pair & (d.contact.dist[:n] < 0.0)).any())

    def run(self, R: np.ndarray, tcp: np.ndarray, width: float) -> dict:
        """Execute one grasp: world grasp axes ``R`` (3, 3), TCP ``tcp`` (3,) [m], jaw width [m].

        Returns:
            dict with ``outcome`` (one of OUTCOMES), ``success``, ``object`` held (-1: none),
            ``gap`` after closing [m] (None if not closed) and ``sim_s`` simulated seconds.
        """
        from grare_sim.loop.execution import grasp_and_lift
        from grare_sim.loop.grasp_motion import APPROACH_CLEARANCE
        from grare_sim.loop.records import approach_axis_ok
        from grare_sim.planning.executor import PhysicsError

        loop, ex = self.loop, self.loop.executor
        self.restore()
        sim0 = float(self.data.time)
        out = {"outcome": "unreachable", "object": -1, "gap": None}
        if not approach_axis_ok(R):
            return dict(out, reason="approach from below", success=False, sim_s=0.0)
        poses = loop.grasp_poses(R, tcp)
        if poses is None:
            return dict(out, reason="ik", success=False, sim_s=0.0)
        q_pre, line, lift = poses
        if self.checker.touches_cell([q_pre] + line + lift, loop.static_geoms, loop.finger_bodies,
                                     margin=APPROACH_CLEARANCE):
            return dict(out, reason="approach or lift meets the cell", success=False, sim_s=0.0)
        # the arm placed at the pre-grasp pose (the planned transit is not part of the grasp)
        self.data.qpos[ex.arm_qadr] = q_pre
        self.data.ctrl[ex.arm_act] = q_pre
        self._mj.mj_forward(self.model, self.data)
        if self._penetrates():
            return dict(out, outcome="collision_pregrasp", success=False, sim_s=0.0)
        try:
            # the closed loop's grasp, up to the lift, then a hold
            g = grasp_and_lift(ex, loop.hand, loop.scene.geom_to_object, line, lift, width, tcp)
            out["short"] = g.short
            if g.outcome != "collision_approach":
                out["gap"] = float(g.gap)
            if g.outcome == "slip":
                out["outcome"] = "slip_lift"
            elif g.outcome != "lifted":
                out["outcome"] = g.outcome
            else:
                ex.hold(HOLD_SECONDS)
                held = loop.held_object() == g.object
                out["outcome"] = "success" if held else "slip_hold"
                out["object"] = g.object if held else -1
        except PhysicsError:
            out["outcome"] = "physics"
        out["success"] = out["outcome"] == "success"
        out["sim_s"] = float(self.data.time) - sim0
        return out

    def close(self) -> None:
        self.loop.close()


# --------------------------------------------------------------------------
# Labels and the sample
# --------------------------------------------------------------------------
def label_class(mu: float, collision: bool, empty: bool) -> str:
    """One of LABEL_CLASSES for one candidate's label."""
    if collision:
        return "collision"
    if empty:
        return "empty"
    if not math.isfinite(mu):
        return "no finite mu"
    return f"{mu:.1f}"


def label_score(cls: str) -> float:
    """Score of a label class for the ROC: 1 / mu, 0 for no finite mu, -1 for collision or empty."""
    if cls in ("collision", "empty"):
        return -1.0
    if cls == "no finite mu":
        return 0.0
    return 1.0 / float(cls)


def frame_sample(strata: list, census: set, per_frame: int, rng) -> dict:
    """Rows to probe and their weights: the census rows (weight 1) and a stratified draw of the rest.

    Args:
        strata: (K,) stratum key of each candidate row.
        census: rows probed whatever their stratum.
        per_frame: rows drawn from the rest, allocated evenly over the non-empty strata (a stratum
            smaller than its share gives its surplus to the others).
        rng: numpy Generator (seeded per frame).

    Returns:
        row -> weight (the number of rest rows of its stratum each drawn row stands for).
    """
    rest: dict = {}
    for row, key in enumerate(strata):
        if row not in census:
            rest.setdefault(key, []).append(row)
    keys = sorted(rest)
    take = {k: 0 for k in keys}
    left = min(int(per_frame), sum(len(v) for v in rest.values()))
    while left > 0:  # even allocation, smallest strata filled first
        open_ = [k for k in keys if take[k] < len(rest[k])]
        share = max(1, left // len(open_))
        for k in sorted(open_, key=lambda k: (len(rest[k]) - take[k], k)):
            add = min(share, len(rest[k]) - take[k], left)
            take[k] += add
            left -= add
            if left == 0:
                break
    out = {int(r): 1.0 for r in census}
    for k in keys:
        if take[k]:
            rows = rng.choice(np.asarray(rest[k]), size=take[k], replace=False)
            for r in rows:
                out[int(r)] = len(rest[k]) / take[k]
    return out


def probe_frames(num_scenes: int, frames: int) -> list:
    """Which of ``grare-sim eval``'s frames (0-based frame index f: scene ``1 + f % num_scenes``) a probe of
    ``frames`` frames takes: evenly spread over the suite's scenes when fewer than its scenes (suites list
    easy, medium then hard scenes, so the first N alone would all be easy), else the first ``frames``."""
    if frames >= num_scenes:
        return list(range(int(frames)))
    return sorted({int(round(x)) for x in np.linspace(0, num_scenes - 1, int(frames))})


def _ranked(cands, scores, labels, top_k: int) -> list:
    """First ``top_k`` rows of the AP ranking (NMS, MAX_PER_OBJECT per object) of an order."""
    from grare_sim.labels.offline_metrics import graspnet_ap_frame

    if len(cands) == 0:
        return []
    return [int(r) for r in graspnet_ap_frame(cands, scores, labels, top_k=top_k)["ranked"][:top_k]]


def _label_dict(labels, row: int) -> dict:
    mu = float(labels.mu[row])
    return {"class": label_class(mu, bool(labels.collision[row]), bool(labels.empty[row])),
            "object": int(labels.object_id[row])}


# --------------------------------------------------------------------------
# The result file
# --------------------------------------------------------------------------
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
                raise ConfigError(f"{path}: line {i + 1} is not JSON; the result file is damaged")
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


def probe_config(detector: str, seed: int, top_k: int, per_frame: int, checkpoint: str | None,
                 detector_file: str | None = None) -> dict:
    """What a result file's records depend on (a resume with another config is refused)."""
    import hashlib
    import inspect

    import grare_sim
    from grare_sim.rerank.checkpoint import default_checkpoint

    ck = checkpoint or default_checkpoint(detector)
    def digest(paths) -> str:
        h = hashlib.blake2b(digest_size=8)
        for p in sorted(paths):
            with open(p, "rb") as f:
                h.update(f.read())
        return h.hexdigest()

    pkg = os.path.dirname(os.path.abspath(grare_sim.__file__))
    src = lambda sub: [os.path.join(pkg, sub, n) for n in os.listdir(os.path.join(pkg, sub)) if n.endswith(".py")]  # noqa: E731
    from grare_sim.protocol.run import physics_fingerprint

    # the detector's module, the labels, the cell, the executor, the loop's grasp code and GraspProbe may
    # change between a run and its resume: a resume over other code is refused (the tables' code may change)
    return {"kind": "config", "detector": detector, "seed": int(seed), "top_k": int(top_k),
            "per_frame": int(per_frame), "hold_s": HOLD_SECONDS, "checkpoint": os.path.basename(str(ck)),
            "checkpoint_hash": digest([ck]),
            "detector_source": digest([detector_file]) if detector_file else None,
            "labels_source": digest(src("labels")),
            "physics_source": physics_fingerprint()  # the cell, robot, loop (grasp code included), planners
            + "-" + hashlib.blake2b(inspect.getsource(GraspProbe).encode(), digest_size=8).hexdigest(),
            "version": grare_sim.__version__}


def run_probe(suites: list, frames: int, *, out: str, detector: str = "antipodal", seed: int = 0, top_k: int = 10,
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
    if records:
        old = records[0]
        diff = sorted(k for k in cfg if old.get(k) != cfg[k])
        if old.get("kind") != "config" or diff:
            raise ConfigError(f"{out} was probed with other settings ({', '.join(diff) or 'no config line'}); "
                              f"use another --out or the same options")
    _drop_torn_tail(out)
    done = {(r["suite"], r["frame"], r["candidate"]) for r in records if r.get("kind") == "grasp"}
    framed = {(r["suite"], r["frame"]) for r in records if r.get("kind") == "frame"}
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    orders = {n: make_order(n, detector=detector, checkpoint=checkpoint) for n in ("detector", "grare", "random",
                                                                                   "oracle")}
    sources: dict = {}
    plan = []  # round robin over the suites, each alternating its easy-to-hard spread: a stopped run covers all
    for suite in suites:
        sources[suite] = FrameSource(suite, seed, det, label_modes=("graspnet", "pad"))
        picked = probe_frames(sources[suite].suite.num_scenes, frames)
        plan.append([(suite, fi) for fi in picked[::2] + picked[1::2]])
    plan = [x for rnd in zip(*plan) for x in rnd] + [x for p in plan for x in p[min(map(len, plan)):]]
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
                gn, pad = lf.label_modes["graspnet"], lf.label_modes["pad"]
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
                weights = frame_sample(strata, census, per_frame, np.random.default_rng([seed, index, view, 31]))
                if frame_recs and (frame_recs[0]["ranked"] != ranked
                                   or frame_recs[0]["weights"] != {str(r): w for r, w in sorted(weights.items())}):
                    raise ConfigError(f"{out}: {suite} frame {fi} now ranks or samples other candidates than it "
                                      f"recorded (the frame, detector or orders changed); use another --out")
                T = lf.frame.T_world_cam
                tcps = cands.tcp_positions() @ T[:3, :3].T + T[:3, 3]
                # the sampled grasps in the world, as executed: a resume probes these recorded numbers (the
                # detector's last bits may differ between processes; contact dynamics would amplify them)
                poses = {str(r): [*(T[:3, :3] @ cands.rotations[r]).ravel().tolist(), *tcps[r].tolist(),
                                  float(cands.widths[r])] for r in sorted(weights)}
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
                    probe, probe_key = GraspProbe(src._scene), (suite, index)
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


# --------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------
def weighted_auc(score, positive, weight) -> float:
    """ROC AUC (ties count half) with each sample counted ``weight`` times; nan without both classes."""
    score, pos, w = np.asarray(score, float), np.asarray(positive, bool), np.asarray(weight, float)
    P, N = w[pos].sum(), w[~pos].sum()
    if P == 0 or N == 0:
        return float("nan")
    levels, inv = np.unique(score, return_inverse=True)
    p = np.bincount(inv, w * pos, minlength=len(levels))
    n = np.bincount(inv, w * ~pos, minlength=len(levels))
    below = np.concatenate([[0.0], np.cumsum(n)[:-1]])
    return float((p * (below + 0.5 * n)).sum() / (P * N))


def _complete_frames(records: list, selection=None) -> tuple[list, dict]:
    """Frame records (of ``selection``, a set of (suite, frame), when given) whose sampled grasps are all
    probed, and the grasp records by key."""
    grasps = {(r["suite"], r["frame"], r["candidate"]): r for r in records if r.get("kind") == "grasp"}
    frames = [r for r in records if r.get("kind") == "frame"
              and (selection is None or (r["suite"], r["frame"]) in selection)
              and all((r["suite"], r["frame"], int(c)) in grasps for c in r["weights"])]
    return frames, grasps


def selection(suites: list, frames: int) -> set:
    """The (suite, frame) keys a probe of ``frames`` frames per suite covers (:func:`probe_frames`)."""
    from grare_sim.sim.suites import load_suite

    return {(s, f) for s in suites for f in probe_frames(load_suite(s).num_scenes, frames)}


def summarise(records: list, top_k: int | None = None, selection=None) -> dict:
    """Calibration, AUC and physics AP per suite (and pooled) from a result file's records (the frames
    of ``selection``, a set of (suite, frame), when given)."""
    from grare_sim.labels import LABEL_MODES

    cfg = next((r for r in records if r.get("kind") == "config"), {})
    top_k = int(top_k or cfg.get("top_k", 50))
    frames, grasps = _complete_frames(records, selection)
    suites = sorted({f["suite"] for f in frames})
    out = {"top_k": top_k, "suites": {}}
    for suite in suites + (["all"] if len(suites) > 1 else []):
        fr = [f for f in frames if suite in ("all", f["suite"])]
        recs = [grasps[(f["suite"], f["frame"], int(c))] for f in fr for c in f["weights"]]
        reach = [r for r in recs if r["outcome"] != "unreachable"]
        s = {"frames": len(fr), "grasps": len(recs), "unreachable": len(recs) - len(reach),
             "scenes": {d: sorted(f["scene"] for f in fr if f.get("difficulty") == d) for d in ("easy", "medium", "hard")},
             "outcomes": {o: sum(r["outcome"] == o for r in recs) for o in OUTCOMES},
             "cpu_s_per_grasp": float(np.mean([r["cpu_s"] for r in recs])) if recs else float("nan"),
             "calibration": {}, "auc": {}, "physics_ap": {}}
        succ = np.array([r["success"] for r in reach], bool)
        w = np.array([r["weight"] for r in reach], float)
        for mode in LABEL_MODES:
            cls = [r["labels"][mode]["class"] for r in reach]
            table = {}
            for c in LABEL_CLASSES:
                m = np.array([x == c for x in cls], bool)
                table[c] = {"n": int(m.sum()), "held": int(succ[m].sum()),
                            "rate": float((w[m] * succ[m]).sum() / w[m].sum() * 100.0) if m.any() else float("nan")}
            s["calibration"][mode] = table
            s["auc"][mode] = weighted_auc([label_score(c) for c in cls], succ, w)
        for order in PROBE_ORDERS:
            aps = []
            for f in fr:
                ranked = f["ranked"].get(order, [])[:top_k]
                hit = np.cumsum([grasps[(f["suite"], f["frame"], int(c))]["success"] for c in ranked]) \
                    if ranked else np.zeros(0)
                hits = np.concatenate([hit, np.full(top_k - len(hit), hit[-1] if len(hit) else 0)])
                aps.append(float((hits / np.arange(1, top_k + 1)).mean() * 100.0))
            s["physics_ap"][order] = float(np.mean(aps)) if aps else float("nan")
        s["held_rate_all"] = float((w * succ).sum() / w.sum() * 100.0) if len(w) else float("nan")
        s["auc_pad_minus_graspnet"] = _auc_difference(fr, grasps)
        out["suites"][suite] = s
    return out


AUC_BOOTSTRAP = 1000  # frame resamples of the AUC difference's interval


def _auc_difference(frames: list, grasps: dict, seed: int = 0) -> dict:
    """pad minus graspnet ROC AUC and its 95 % interval from a seeded bootstrap over frames (paired: both
    modes score the same resampled grasps)."""
    per = []
    for f in frames:
        rs = [grasps[(f["suite"], f["frame"], int(c))] for c in f["weights"]]
        rs = [r for r in rs if r["outcome"] != "unreachable"]
        per.append((np.array([label_score(r["labels"]["pad"]["class"]) for r in rs]),
                    np.array([label_score(r["labels"]["graspnet"]["class"]) for r in rs]),
                    np.array([r["success"] for r in rs], bool), np.array([r["weight"] for r in rs], float)))
    if not per:
        return {"diff": float("nan"), "low": float("nan"), "high": float("nan")}

    def diff(idx):
        cat = [np.concatenate([per[i][k] for i in idx]) for k in range(4)]
        return weighted_auc(cat[0], cat[2], cat[3]) - weighted_auc(cat[1], cat[2], cat[3])

    rng = np.random.default_rng(seed)
    boot = [diff(rng.integers(0, len(per), len(per))) for _ in range(AUC_BOOTSTRAP)]
    low, high = np.nanpercentile(boot, [2.5, 97.5])
    return {"diff": float(diff(range(len(per)))), "low": float(low), "high": float(high)}


def format_summary(summ: dict) -> str:
    """The probe's tables as text."""
    from grare_sim.labels import LABEL_MODES

    lines = []
    for suite, s in summ["suites"].items():
        lines.append(f"== probe {suite}: {s['frames']} frames, {s['grasps']} grasps executed in physics "
                     f"({s['unreachable']} unreachable, left out of calibration and AUC), "
                     f"{s['cpu_s_per_grasp']:.3f} CPU s per grasp")
        lines.append("   scenes: " + "; ".join(f"{d} {', '.join(map(str, v))}" for d, v in s["scenes"].items() if v))
        lines.append("   outcomes: " + ", ".join(f"{o} {n}" for o, n in s["outcomes"].items() if n))
        lines.append("   held after lift + 2 s hold, % (weighted to all candidates; n probed, held):")
        lines.append("   label class    " + "".join(f"{m:>22}" for m in LABEL_MODES))
        for c in LABEL_CLASSES:
            cells = []
            for m in LABEL_MODES:
                t = s["calibration"][m][c]
                cells.append(f"{t['rate']:6.1f} ({t['n']:4d}, {t['held']:4d})" if t["n"] else f"{'-':>6} ({0:4d}, {0:4d})")
            lines.append(f"   {c:<15}" + "".join(f"{x:>22}" for x in cells))
        lines.append(f"   all reachable  {s['held_rate_all']:6.1f}")
        lines.append("   ROC AUC of the label for physical success (1/mu; no finite mu 0; collision, empty lowest): "
                     + ", ".join(f"{m} {s['auc'][m]:.3f}" for m in LABEL_MODES))
        d = s["auc_pad_minus_graspnet"]
        lines.append(f"   AUC pad - graspnet: {d['diff']:+.3f} (95 % interval, {AUC_BOOTSTRAP} frame resamples: "
                     f"{d['low']:+.3f} to {d['high']:+.3f})")
        lines.append(f"   physics AP (AP arithmetic over the first {summ['top_k']} ranks, success = held): "
                     + ", ".join(f"{o} {v:.2f}" for o, v in s["physics_ap"].items()))
    lines.append("sample: every candidate in each order's first top_k AP ranks (census: physics AP exact) plus a "
                 "seeded draw of the rest stratified by the joint (graspnet, pad) label class; rates and AUC "
                 "weight each drawn grasp by its stratum size / draws")
    return "\n".join(lines)


# --------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------
def add_parser(sub) -> None:
    """The ``probe`` subcommand."""
    p = sub.add_parser("probe", help="execute sampled candidates of offline frames in physics (grasp, lift 15 cm, "
                       "hold 2 s): label calibration, ROC AUC and physics AP per label mode")
    p.add_argument("--suite", default="test-seen,test-similar,test-novel",
                   help="comma list of suites (default: the three test splits)")
    p.add_argument("--frames", type=int, default=8, help="frames per suite (default 8), spread evenly over its "
                   "scenes (easy, medium, hard) while fewer than its scenes")
    p.add_argument("--detector", default="antipodal", help="frozen grasp detector (default antipodal)")
    p.add_argument("--detector-kwargs", default=None, metavar="K=V[,K=V]",
                   help="the detector's own options, e.g. checkpoint=PATH for gn, sbg, eg")
    p.add_argument("--seed", type=int, default=0, help="base seed of scenes, noise and the sample (default 0)")
    p.add_argument("--checkpoint", default=None, help="GraRe checkpoint (default: policies/grare-<detector>.pt)")
    p.add_argument("--top-k", type=int, default=50, help="ranks of each order probed in full (default 50, the AP's)")
    p.add_argument("--per-frame", type=int, default=24,
                   help="further grasps per frame, stratified by label class (default 24)")
    p.add_argument("--out", default=None, help="result file, JSONL, resumed if present "
                   "(default runs/probe-<detector>-s<seed>.jsonl)")
    p.add_argument("--report", action="store_true", help="only print the tables of --out")
    p.add_argument("--json", default=None, help="write the tables to this JSON file")
    p.add_argument("--quiet", action="store_true", help="no per-frame lines")
    p.set_defaults(func=cmd_probe)


def _check_args(args) -> list:
    from grare_sim.sim.suites import list_suites, load_suite

    if args.frames < 1:
        raise ConfigError(f"--frames must be at least 1 (frames probed per suite), got {args.frames}")
    if not 1 <= args.top_k <= 50:
        raise ConfigError(f"--top-k must be in 1-50 (ranks of the AP probed per order), got {args.top_k}")
    if args.per_frame < 0:
        raise ConfigError(f"--per-frame must be 0 or more, got {args.per_frame}")
    if not 0 <= args.seed < 2**31:
        raise ConfigError(f"--seed must be an integer in 0-{2**31 - 1}, got {args.seed}")
    suites = [x.strip() for x in args.suite.split(",") if x.strip()]
    if not suites:
        raise ConfigError(f"--suite is empty; valid choices: {', '.join(list_suites())}")
    for name in suites:
        load_suite(name)
    return suites


def cmd_probe(args) -> int:
    from grare_sim.detectors.base import parse_detector_kwargs

    suites = _check_args(args)
    out = args.out or os.path.join("runs", f"probe-{args.detector}-s{args.seed}.jsonl")
    if args.report:
        if not os.path.exists(out):
            raise ConfigError(f"--report: no result file {out}")
        records = read_results(out)
    else:
        records = run_probe(suites, args.frames, out=out, detector=args.detector, seed=args.seed,
                            top_k=args.top_k, per_frame=args.per_frame, checkpoint=args.checkpoint,
                            progress=not args.quiet, detector_kwargs=parse_detector_kwargs(args.detector_kwargs))
    summ = summarise(records, selection=selection(suites, args.frames))
    print(format_summary(summ))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(summ, f, indent=1, allow_nan=False, default=lambda x: None)
        print(f"wrote {args.json}")
    return 0
