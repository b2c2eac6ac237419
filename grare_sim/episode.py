"""The closed loop of the paper's robot: observe, detect, order, filter, plan, grasp,
transfer, release, repeat.

``PickLoop`` owns one scene's physics. ``observe()`` renders the wrist camera
at the observation pose and runs the detector; ``attempt(scores)`` tries the
candidates in descending score until one is executed (IK and planning
failures are skipped with their reason) and returns an :class:`AttemptRecord`.
The Gymnasium env and the benchmark both drive this object.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from grare_sim import gripper as gspec
from grare_sim.errors import OrderError
from grare_sim.planning.executor import Executor, PhysicsError
from grare_sim.protocol import EMPTY_OBSERVATIONS_TO_STOP, MAX_CYCLES  # noqa: F401  (the paper's rule; re-exported)
from grare_sim.sim import cell as cellmod
from grare_sim.sim import robot
from grare_sim.types import GraspCandidates, GraspLabels, RGBDFrame

MIN_OBJECT_PIXELS = 50  # an object counts as seen in the bin from this many pixels
MAX_IK_TRIES = 40  # candidates examined per cycle
MAX_PLAN_TRIES = 6  # candidates sent to the planner per cycle
LIFT_HEIGHT = 0.15  # m, straight up after closing
PLACE_HEIGHT = 0.22  # m, highest TCP height above the placement-bin floor when releasing
MIN_PLACE_HEIGHT = 0.06  # m: lowest release height (the fingers stay clear of the bin floor)
RELEASE_CLEARANCE = 0.02  # m between the held object's lowest point and the bin floor at release
# release spots over the placement bin (offsets from its centre [m]), tried in turn
PLACE_SPOTS = ((0.0, 0.0), (0.045, 0.045), (-0.045, 0.045), (0.045, -0.045), (-0.045, -0.045))
# release grid over the placement bin, nearest its centre first, and the wrist turns tried there
PLACE_GRID = tuple(sorted(((dx, dy) for dx in (-0.06, -0.03, 0.0, 0.03, 0.06) for dy in (-0.06, -0.03, 0.0, 0.03, 0.06)),
                          key=lambda p: (round(p[0] ** 2 + p[1] ** 2, 6), p)))
PLACE_YAWS = (0.0, np.pi / 2, -np.pi / 2)
_BOX_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
PLACE_WALL_MARGIN = 0.005  # m: a released object's footprint keeps this far inside the placement bin's walls
EMPTY_GAP = 0.002  # m: jaws closer than this hold nothing
APPROACH_FORCE_LIMIT = 20.0  # N against the cell during the approach counts as a collision
GUARD_FORCE = 5.0  # N against the cell halts the straight approach (a guarded move)
GUARD_SLACK = 0.015  # m: halted this close to the grasp pose, the gripper closes there
APPROACH_STEPS = 6  # IK points along the straight approach
PRESHAPE_MARGIN = 0.01  # m of jaw opening beyond the candidate's width during the approach
APPROACH_CLEARANCE = 0.003  # m: wrist, palm and camera keep this far from the cell on approach and lift
FAILURES = ("ik", "planning", "empty_grasp", "slip", "collision_approach", "physics")
SCORE_QUANTILES = (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0)  # of the order's scores per cycle, for the figures
# The transfer with the held object and the way back use RRTConnect: its first solution, then
# shortcutting (issue #14). RRT* spent its whole 40,000-check budget refining a path the arm drives
# once, 13-32 s per blocked transfer; the paper's RRT* stays for the grasp motion. Two runs of
# 20,000 checks: in paper10 (seed 0, oracle) every transfer RRTConnect solved did so on its first
# seed, and the one it could not solve failed on all six seeds (240,000 checks) before the fallback
# below; a failed transfer falls back to a straight joint move, as before.
TRANSFER_PLANNER = "rrtconnect"
TRANSFER_SEEDS = (0, 1)
TRANSFER_CHECK_BUDGET = 20000


@dataclass
class Observation:
    frame: RGBDFrame
    candidates: GraspCandidates
    labels: GraspLabels | None  # privileged
    objects_in_bin: list  # segment labels of the objects seen in the grasping tray (observation only)
    timings: dict
    detector_reasons: dict = field(default_factory=dict)


@dataclass
class AttemptRecord:
    """One cycle of the loop (one executed grasp, or none if every candidate failed)."""

    cycle: int
    outcome: str  # 'success', one of FAILURES, 'no_candidate' or 'bin_empty' (nothing tried)
    executed_slot: int = -1  # row of the executed candidate (-1: none)
    rank_detector: int = -1  # its rank under the detector order (0 = first)
    rank_order: int = -1  # its rank under the order being evaluated
    object: int = -1  # object index grasped (-1: none)
    num_candidates: int = 0
    num_filtered: int = 0  # removed by the observed-cloud collision filter
    rejected: dict = field(default_factory=dict)  # detector rows dropped as unusable, counted by reason
    skipped: list = field(default_factory=list)  # (slot, reason) of candidates passed over
    plans: int = 0  # planner queries
    failed_plans: int = 0
    retries: int = 0  # planner re-runs over seeds beyond the first
    gap: float = float("nan")  # jaw gap after closing [m]
    pushed_out: list = field(default_factory=list)  # objects that left the grasping bin unpicked
    timings: dict = field(default_factory=dict)  # s: render, detect, order, filter, ik, plan, execute_wall, execute_sim
    label: dict = field(default_factory=dict)  # privileged labels of the executed candidate
    lost_at: str = ""  # for a slip: 'lift', 'transfer' or 'release' (bounced out of the placement bin)
    # the order's score distribution this cycle (grare_sim.viz.figures): quantiles at SCORE_QUANTILES
    # and the executed candidate's score (None: nothing executed); recorded only, never read by the loop
    scores: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def approach_axis_ok(R_world_grasp: np.ndarray, min_down: float = 0.2) -> bool:
    """Approach must point downward (the camera looks down; grasps from below are unreachable)."""
    return float(R_world_grasp[2, 0]) < -min_down


class PickLoop:
    """One scene's bin-picking loop in physics.

    Args:
        scene: a built :class:`grare_sim.sim.scene.Scene`.
        detector: an object with ``detect(frame) -> GraspCandidates``.
        planner: 'rrtstar' or 'rrtconnect'.
        seed: seeds the depth noise and anything else random in the loop.
        depth_noise: apply the D435-like noise model.
        label: compute privileged ground-truth labels for each observation.
        on_step: physics callback (e.g. Rerun logging of poses).
    """

    def __init__(self, scene, detector, *, planner: str = "rrtstar", seed: int = 0, depth_noise: bool = True,
                 label: bool = True, plan_time: float = 0.25, speed_scale: float = 0.6, on_step=None,
                 max_cycles: int = MAX_CYCLES):
        from grare_sim.planning.ik import IKSolver
        from grare_sim.sim.camera import DepthNoise, WristCamera

        self.scene = scene
        self.model = scene.model
        self.data = scene.make_data()
        self.detector = detector
        self.rng = np.random.default_rng(seed)
        self.camera = WristCamera(self.model, robot.CAMERA, scene.geom_to_object,
                                  noise=DepthNoise() if depth_noise else None,
                                  workspace=cellmod.grasp_workspace())
        self.ik = IKSolver()
        self.executor = Executor(self.model, self.data, speed_scale=speed_scale, on_step=on_step)
        self.planner_name = planner
        self.plan_time = plan_time
        self.label = label
        self.max_cycles = int(max_cycles)
        self.cycle = 0
        self.empty_streak = 0
        self.done = False
        self.end_reason = ""
        # the two finger bodies: fingertips may brush the floor (the labels allow it), the rest of the
        # robot must clear the cell; each colliding geom on them (pad or finger box) maps to its finger
        m = self.model
        self.finger_bodies = [int(m.geom_bodyid[m.geom(n).id]) for n in robot.PAD_GEOMS]
        self.finger_of = {g: int(m.geom_bodyid[g]) for g in range(m.ngeom)
                          if m.geom_bodyid[g] in self.finger_bodies and m.geom_contype[g]}
        self.tcp_site = self.model.site(robot.TCP_SITE).id
        self.static_geoms = self._static_geoms()
        self.executor.watch(self.static_geoms)
        self.q_place = self._solve_place()

    # --- helpers ----------------------------------------------------------
    def _static_geoms(self) -> set:
        bodies = {self.model.body(n).id for n in cellmod.STATIC_BODIES}
        return {g for g in range(self.model.ngeom) if self.model.geom_bodyid[g] in bodies}

    def _solve_place(self) -> np.ndarray:
        x0, x1, y0, y1, floor = cellmod.PLACE_BIN
        T = np.eye(4)
        T[:3, :3] = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]).T  # approach down
        T[:3, 3] = [(x0 + x1) / 2, (y0 + y1) / 2, floor + PLACE_HEIGHT]
        res = self.ik.solve(T, robot.OBSERVE_Q, symmetric=True, extra_seeds=(robot.HOME_Q,))
        if not res.success:
            raise RuntimeError("placement pose unreachable: check the cell layout")
        return res.q

    def object_positions(self) -> np.ndarray:
        return self.data.xpos[self.scene.body_ids].copy()

    def objects_in(self, region) -> list:
        return [i for i, p in enumerate(self.object_positions()) if cellmod.in_region(p, region)]

    def remaining(self) -> list:
        """Objects still in the grasping bin (ground truth)."""
        return self.objects_in(cellmod.GRASP_BIN_TRAY)

    def _held_object(self) -> int:
        """Object touched by both fingers, pads or finger bodies (-1 if none): what the jaws hold,
        whichever part of them holds it."""
        d, n = self.data, self.data.ncon
        touch: dict = {}
        for a, b in zip(d.contact.geom1[:n], d.contact.geom2[:n]):
            for g, other in ((a, b), (b, a)):
                if g in self.finger_of and other in self.scene.geom_to_object:
                    touch.setdefault(self.scene.geom_to_object[other], set()).add(self.finger_of[g])
        both = [o for o, fingers in touch.items() if len(fingers) == 2]
        return both[0] if both else -1

    # --- observe ----------------------------------------------------------
    def observe(self) -> Observation:
        """Render at the observation pose, detect, and label (privileged)."""
        timings = {}
        t = time.perf_counter()
        frame = self.camera.render(self.data, rng=self.rng)
        timings["render"] = time.perf_counter() - t
        from grare_sim.perception.bin_contents import observed_objects

        # "objects in the bin" from the observation alone (segments above the tray's floor and walls
        # beyond the depth noise), never the simulator's segmentation or object list
        t = time.perf_counter()
        visible = observed_objects(frame, min_pixels=MIN_OBJECT_PIXELS)
        timings["bin_check"] = time.perf_counter() - t
        inside = set(self.remaining())  # ground truth: only for the privileged labels below
        from grare_sim.detectors.base import detect_checked

        cands, reasons, seconds = detect_checked(self.detector, frame)
        timings["detect"] = seconds
        labels = None
        if self.label and not len(cands):
            labels = GraspLabels(np.zeros(0), np.zeros(0, bool), np.zeros(0, bool), np.zeros(0, np.int64))
        elif self.label:
            from grare_sim.labels.labeler import label_grasps

            t = time.perf_counter()
            labels = label_grasps(cands, frame.T_world_cam, self.scene.geometry(self.data, objects=sorted(inside)))
            timings["label"] = time.perf_counter() - t
        return Observation(frame, cands, labels, visible, timings, reasons)

    # --- one cycle --------------------------------------------------------
    def attempt(self, obs: Observation, scores: np.ndarray, order_seconds: float = 0.0) -> AttemptRecord:
        """Try candidates in descending ``scores`` until one is executed.

        Raises:
            OrderError: ``scores`` is not one finite number per candidate (checked
                before any state changes).
        """
        from grare_sim.planning.cloud_filter import gripper_collides
        from grare_sim.planning.motion import CollisionChecker, MotionPlanner

        if self.done:
            raise OrderError(f"the episode has ended ({self.end_reason}); start a new one")
        scores = check_scores(scores, len(obs.candidates))
        self.cycle += 1
        cands = obs.candidates
        rec = AttemptRecord(cycle=self.cycle, outcome="no_candidate", num_candidates=len(cands),
                            rejected=dict(obs.detector_reasons))
        rec.timings = dict(obs.timings, order=order_seconds)
        if obs.objects_in_bin:
            self.empty_streak = 0
        else:
            self.empty_streak += 1
        before = set(self.remaining())
        if len(cands) == 0 or not obs.objects_in_bin:
            # nothing segmented in the bin: no grasp is tried (the paper stops after two such views)
            rec.outcome = "no_candidate" if len(cands) == 0 else "bin_empty"
            self._after_cycle(rec, before)
            return rec
        order = np.argsort(-scores, kind="stable")
        rank_order = np.empty(len(cands), dtype=np.int64)
        rank_order[order] = np.arange(len(cands))

        t = time.perf_counter()
        points, _ = obs.frame.point_cloud(stride=4)  # ~4 mm pixel spacing at 0.4 m: the filter voxelises at 4 mm anyway
        colliding = gripper_collides(points, cands)
        rec.num_filtered = int(colliding.sum())
        rec.timings["filter"] = time.perf_counter() - t

        checker = CollisionChecker(self.model, self.data, margin=0.01)
        planner = MotionPlanner(checker, self.planner_name, time_limit=self.plan_time)
        T_wc = obs.frame.T_world_cam
        t_ik = t_plan = 0.0
        ik_tries = plan_tries = 0
        for slot in order:
            if colliding[slot]:
                continue
            if ik_tries >= MAX_IK_TRIES or plan_tries >= MAX_PLAN_TRIES:
                break
            ik_tries += 1
            R = T_wc[:3, :3] @ cands.rotations[slot]
            tcp = T_wc[:3, :3] @ cands.tcp_positions()[slot] + T_wc[:3, 3]
            if not approach_axis_ok(R):
                rec.skipped.append((int(slot), "ik: approach from below"))
                continue
            t = time.perf_counter()
            poses = self._grasp_poses(R, tcp)
            t_ik += time.perf_counter() - t
            if poses is None:
                rec.skipped.append((int(slot), "ik"))
                continue
            q_pre, line, q_lift_line = poses
            if checker.touches_cell([q_pre] + line + q_lift_line, self.static_geoms, self.finger_bodies,
                                    margin=APPROACH_CLEARANCE):
                rec.skipped.append((int(slot), "planning: approach or lift meets the cell"))
                continue
            plan_tries += 1
            t = time.perf_counter()
            # the approach may touch the target object but nothing static
            plan = planner.plan(self.executor.q, q_pre)
            t_plan += time.perf_counter() - t
            rec.plans += 1
            rec.retries += max(0, plan.attempts - 1)
            if not plan.success:
                rec.failed_plans += 1
                rec.skipped.append((int(slot), f"planning: {plan.reason}"))
                continue
            rec.executed_slot = int(slot)
            rec.rank_detector = int(cands.detector_rank[slot])
            rec.rank_order = int(rank_order[slot])
            if obs.labels is not None:
                lab = obs.labels
                rec.label = {"mu": float(lab.mu[slot]), "collision": bool(lab.collision[slot]),
                             "empty": bool(lab.empty[slot]), "object": int(lab.object_id[slot])}
            rec.timings["ik"] = t_ik
            rec.timings["plan"] = t_plan
            t = time.perf_counter()
            sim0 = self.executor.sim_time
            try:
                rec.outcome = self._execute(plan.path, line, q_lift_line, checker, planner, rec,
                                            float(cands.widths[slot]), tcp)
            except PhysicsError:
                rec.outcome = "physics"
                self.done, self.end_reason = True, "physics instability"
            rec.timings["execute_wall"] = time.perf_counter() - t
            rec.timings["execute_sim"] = self.executor.sim_time - sim0
            break
        rec.timings.setdefault("ik", t_ik)
        rec.timings.setdefault("plan", t_plan)
        rec.scores = {"quantiles": np.quantile(scores, SCORE_QUANTILES).tolist(),
                      "executed": float(scores[rec.executed_slot]) if rec.executed_slot >= 0 else None}
        if rec.executed_slot < 0:
            # every candidate was filtered or failed: the episode cannot go on
            kinds = [r.split(":")[0] for _, r in rec.skipped]
            rec.outcome = "planning" if "planning" in kinds else ("ik" if kinds else "no_candidate")
        self._after_cycle(rec, before)
        return rec

    def _grasp_poses(self, R: np.ndarray, tcp: np.ndarray):
        """IK for pre-grasp, the straight approach and the lift; None if any fails."""
        approach = R[:, 0]
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = tcp - gspec.PREGRASP_OFFSET * approach
        pre = self.ik.solve(T, robot.OBSERVE_Q, symmetric=True)
        if not pre.success:
            return None
        R_used = self.ik.fk(pre.q)[:3, :3]
        line, q = [], pre.q
        for s in np.linspace(0.0, 1.0, APPROACH_STEPS + 1)[1:]:
            T[:3, :3] = R_used
            T[:3, 3] = tcp - (1.0 - s) * gspec.PREGRASP_OFFSET * approach
            res = self.ik.solve(T, q)
            if not res.success or np.abs(res.q - q).max() > 0.5:
                return None
            line.append(res.q)
            q = res.q
        lift = []
        for s in np.linspace(0.0, 1.0, 5)[1:]:
            T[:3, 3] = tcp + np.array([0.0, 0.0, s * LIFT_HEIGHT])
            res = self.ik.solve(T, q)
            if not res.success or np.abs(res.q - q).max() > 0.5:
                return None
            lift.append(res.q)
            q = res.q
        return pre.q, line, lift

    def _execute(self, path, line, lift, checker, planner, rec: AttemptRecord, width: float,
                 tcp: np.ndarray) -> str:
        ex = self.executor
        # pre-shape to the candidate's width (plus a margin), as the labels assume
        ex.open_gripper(min(gspec.MAX_WIDTH, width + PRESHAPE_MARGIN))
        ex.move_path(path[1:])
        # a guarded approach: it halts where the robot first presses on the cell (fingertips on the
        # floor); close enough to the grasp pose it closes there, otherwise the approach collided
        res = ex.move_polyline(line, stop_force=GUARD_FORCE)
        short = float(np.linalg.norm(self.data.site_xpos[self.tcp_site] - tcp)) if res.stopped else 0.0
        if short > GUARD_SLACK or (not res.stopped and res.watched_force > APPROACH_FORCE_LIMIT):
            self._retreat(line)
            return "collision_approach"
        rec.gap = ex.close_gripper()
        obj = self._held_object()
        if rec.gap < EMPTY_GAP or obj < 0:
            self._retreat(line)
            return "empty_grasp"
        rec.object = obj
        ex.move_polyline(lift)
        if self._held_object() != obj:
            rec.lost_at = "lift"
            ex.open_gripper()
            self._return_home(checker, transfer_planner(planner))
            return "slip"
        checker.sync(self.data)
        checker.attach(int(self.scene.body_ids[obj]))
        q_place = self._place_config(obj, checker)
        planner = transfer_planner(planner)
        plan = planner.plan(ex.q, q_place)
        rec.plans += 1
        rec.retries += max(0, plan.attempts - 1)
        checker.detach()
        if not plan.success:
            rec.failed_plans += 1
            # fall back to a straight joint move high above the bins
            ex.move_path([self.q_place])
        else:
            ex.move_path(plan.path[1:])
        held = self._held_object() == obj
        ex.open_gripper()
        ex.hold(0.5)
        self._return_home(checker, planner)
        # lost on the way, or bounced out of the placement bin on release
        if obj in self.objects_in(cellmod.PLACE_BIN):
            return "success"
        rec.lost_at = "release" if held else "transfer"
        return "slip"

    def _place_config(self, obj: int, checker) -> np.ndarray:
        """Release pose: the held object's lowest point RELEASE_CLEARANCE above the placement-bin
        floor (a drop from the fixed PLACE_HEIGHT bounced objects out of the bin), at the first spot
        of a grid over the bin (nearest the centre first, the wrist turned 0 or +-90 degrees) where
        the object's footprint lies inside the bin's walls (a 20 cm wrench released over a corner
        toppled over the wall) and the pose clears the objects already placed (checked with the
        object held). If none fits, the first clear spot of PLACE_SPOTS, overhang or not."""
        corners = self._object_corners(obj)
        R_tcp = self.data.site_xmat[self.tcp_site].reshape(3, 3)
        p_tcp = self.data.site_xpos[self.tcp_site]
        in_tcp = (corners - p_tcp) @ R_tcp  # corners in the TCP frame (the object is held rigidly)
        hang = float(p_tcp[2] - corners[:, 2].min())
        base = self.ik.fk(self.q_place)
        heights = [cellmod.PLACE_BIN[4] + float(np.clip(hang + RELEASE_CLEARANCE + lift, MIN_PLACE_HEIGHT,
                                                         PLACE_HEIGHT)) for lift in (0.0, 0.05, 0.10)]

        def clear(R, t):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, t
            res = self.ik.solve(T, self.q_place)
            return res.q if res.success and checker.valid(res.q) else None

        for z in heights:
            for yaw in PLACE_YAWS:
                c, s_ = np.cos(yaw), np.sin(yaw)
                R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]) @ base[:3, :3]
                for dx, dy in PLACE_GRID:
                    t = base[:3, 3] + [dx, dy, 0.0]
                    t[2] = z
                    if _inside_xy(in_tcp @ R.T + t, cellmod.PLACE_BIN, PLACE_WALL_MARGIN):
                        q = clear(R, t)
                        if q is not None:
                            return q
        for z in heights:
            for dx, dy in PLACE_SPOTS:
                t = base[:3, 3] + [dx, dy, 0.0]
                t[2] = z
                q = clear(base[:3, :3], t)
                if q is not None:
                    return q
        return self.q_place

    def _object_corners(self, obj: int) -> np.ndarray:
        """(8 G, 3) world corners of the object's geom bounding boxes [m]."""
        m, d = self.model, self.data
        geoms = np.flatnonzero(m.geom_bodyid == self.scene.body_ids[obj])
        pts = [(m.geom_aabb[g, :3] + _BOX_SIGNS * m.geom_aabb[g, 3:]) @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
               for g in geoms]
        return np.concatenate(pts, axis=0)

    def _retreat(self, line) -> None:
        ex = self.executor
        ex.open_gripper()
        ex.move_polyline(line[::-1][1:] + [line[0]] if len(line) > 1 else line)
        ex.move_path([robot.OBSERVE_Q])

    def _return_home(self, checker, planner) -> None:
        checker.sync(self.data)
        plan = planner.plan(self.executor.q, robot.OBSERVE_Q)
        self.executor.move_path(plan.path[1:] if plan.success else [robot.OBSERVE_Q])

    def _after_cycle(self, rec: AttemptRecord, before: set) -> None:
        after = set(self.remaining())
        placed = set(self.objects_in(cellmod.PLACE_BIN))
        rec.pushed_out = sorted(o for o in before - after if o not in placed and o != rec.object)
        if self.done:
            return
        if self.cycle >= self.max_cycles:
            self.done, self.end_reason = True, "max cycles"
        elif self.empty_streak >= EMPTY_OBSERVATIONS_TO_STOP:
            self.done, self.end_reason = True, "bin empty"
        elif rec.executed_slot < 0 and self.empty_streak == 0:
            # objects are still seen but no candidate could be executed
            self.done, self.end_reason = True, "no candidate remains"

    def close(self) -> None:
        self.camera.close()


def transfer_planner(planner):
    """The planner for the transfer and the way back: TRANSFER_PLANNER with TRANSFER_SEEDS and
    TRANSFER_CHECK_BUDGET on ``planner``'s checker, at its resolution (``planner`` itself if it
    already is that planner)."""
    from grare_sim.planning.motion import MotionPlanner

    seeds = tuple(TRANSFER_SEEDS)
    if (planner.planner, planner.seeds, planner.check_budget) == (TRANSFER_PLANNER, seeds, TRANSFER_CHECK_BUDGET):
        return planner
    return MotionPlanner(planner.checker, TRANSFER_PLANNER, time_limit=planner.time_limit,
                         resolution=planner.resolution, check_budget=TRANSFER_CHECK_BUDGET, seeds=seeds)


def check_scores(scores, n: int) -> np.ndarray:
    """``scores`` as a float64 vector of one finite score per candidate, or one OrderError line."""
    try:
        arr = np.asarray(scores)
    except Exception:
        arr = None
    if arr is None or arr.dtype.kind not in "biuf" or arr.shape != (n,):
        what = "not numbers" if arr is None or arr.dtype.kind not in "biuf" else f"shape {arr.shape}"
        raise OrderError(f"an order must give one number per candidate, shape ({n},); got {what}")
    arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        raise OrderError(f"an order gave {int((~np.isfinite(arr)).sum())} non-finite score(s) of {n}; "
                         f"scores must be finite numbers")
    return arr


def _inside_xy(points: np.ndarray, region, margin: float) -> bool:
    """Whether every point's (x, y) lies inside ``region`` shrunk by ``margin``."""
    x0, x1, y0, y1 = region[:4]
    x, y = points[:, 0], points[:, 1]
    return bool(((x >= x0 + margin) & (x <= x1 - margin) & (y >= y0 + margin) & (y <= y1 - margin)).all())
