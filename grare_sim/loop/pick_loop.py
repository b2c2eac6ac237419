"""The closed loop of the paper's robot: observe, detect, order, filter, plan, grasp,
transfer, release, repeat.

``PickLoop`` owns one scene's physics. ``observe()`` renders the wrist camera
at the observation pose and runs the detector; ``attempt(obs, scores)`` tries the
candidates in descending score until one is executed (IK and planning failures
are skipped with their reason) and returns an :class:`AttemptRecord`. Its
:class:`~grare_sim.loop.episode.Episode` holds the stopping rule and the records.
"""

from __future__ import annotations

import time

import numpy as np

from grare_sim.loop.config import DEFAULT_LOOP, LoopConfig
from grare_sim.loop.episode import Episode
from grare_sim.loop.execution import Hand, grasp_and_lift, retreat, return_home, transfer_planner
from grare_sim.loop.grasp_motion import grasp_poses
from grare_sim.loop.placement import descent_line, object_corners, place_config, solve_place
from grare_sim.loop.truth import LazyLabels
from grare_sim.loop.records import SCORE_QUANTILES, AttemptRecord, Observation, approach_axis_ok, check_scores
from grare_sim.planning.executor import Executor, PhysicsError
from grare_sim.planning.motion import DEFAULT_PLANNER
from grare_sim.loop.episode import MAX_CYCLES
from grare_sim.robots import get_robot
from grare_sim.sim import cell as cellmod
from grare_sim.types import GraspLabels


_PLACE_Q: dict = {}  # (robot spec, loop config) -> release configuration, solved once per process


def _episode_attr(name: str):
    return property(lambda self: getattr(self.episode, name), lambda self, v: setattr(self.episode, name, v))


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
        max_cycles: the episode's cycle limit (the paper's 30).
        spec: the robot (default: the scene's, see :func:`grare_sim.sim.scene.build_scene`).
        config: the loop's parameters (:class:`grare_sim.loop.config.LoopConfig`; default: the paper's).
    """

    cycle = _episode_attr("cycle")
    done = _episode_attr("done")
    end_reason = _episode_attr("end_reason")
    empty_streak = _episode_attr("empty_streak")
    max_cycles = _episode_attr("max_cycles")

    def __init__(self, scene, detector, *, planner: str = DEFAULT_PLANNER, seed: int = 0, depth_noise: bool = True,
                 label: bool = True, on_step=None, max_cycles: int = MAX_CYCLES, spec=None,
                 config: LoopConfig = DEFAULT_LOOP):
        from grare_sim.planning.ik import IKSolver
        from grare_sim.sim.camera import DepthNoise, WristCamera

        self.config = config
        self.spec = get_robot(spec if spec is not None else getattr(scene, "robot", None))
        self.bins = cellmod.cell_geometry(self.spec)
        self.scene = scene
        self.model = scene.model
        self.data = scene.make_data()
        self.detector = detector
        self.rng = np.random.default_rng(seed)
        self.camera = WristCamera(self.model, self.spec.camera, scene.geom_to_object,
                                  noise=DepthNoise() if depth_noise else None,
                                  workspace=cellmod.grasp_workspace(spec=self.spec))
        self.ik = IKSolver(spec=self.spec)
        self.executor = Executor(self.model, self.data, speed_scale=config.speed_scale, on_step=on_step, spec=self.spec)
        self.planner_name = planner
        self.label = label
        self.episode = Episode(max_cycles, config)
        self.hand = Hand(self.model, self.spec)
        self.finger_bodies = self.hand.finger_bodies
        self.finger_of = self.hand.finger_of
        self.tcp_site = self.hand.tcp_site
        bodies = {self.model.body(n).id for n in self.spec.static_bodies}
        self.static_geoms = {g for g in range(self.model.ngeom) if self.model.geom_bodyid[g] in bodies}
        self.executor.watch(self.static_geoms)
        key = (self.spec, config)  # the release pose depends on the robot, its cell and the loop alone
        if key not in _PLACE_Q:
            _PLACE_Q[key] = solve_place(self.ik, self.bins.place_bin, self.spec.observe_q, self.spec.home_q, config)
        self.q_place = _PLACE_Q[key].copy()

    # --- state --------------------------------------------------------------
    def object_positions(self) -> np.ndarray:
        return self.data.xpos[self.scene.body_ids].copy()

    def objects_in(self, region) -> list:
        return [i for i, p in enumerate(self.object_positions()) if cellmod.in_region(p, region)]

    def remaining(self) -> list:
        """Objects still in the grasping bin (ground truth)."""
        return self.objects_in(self.bins.grasp_bin_tray)

    def held_object(self) -> int:
        """Object touched by both fingers (-1 if none)."""
        return self.hand.held_object(self.data, self.scene.geom_to_object)

    _held_object = held_object

    def grasp_poses(self, R: np.ndarray, tcp: np.ndarray):
        """IK for pre-grasp, the straight approach and the lift; None if any fails."""
        return grasp_poses(self.ik, R, tcp, self.spec.observe_q, self.spec.gripper.pregrasp_offset, self.config)

    _grasp_poses = grasp_poses

    def summary(self) -> dict:
        """The episode's outcome so far (see :meth:`Episode.summary`)."""
        return self.episode.summary(self.objects_in(self.bins.place_bin), self.remaining())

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
        visible = observed_objects(frame, min_pixels=self.config.min_object_pixels)
        timings["bin_check"] = time.perf_counter() - t
        inside = set(self.remaining())  # ground truth: only for the privileged labels below
        from grare_sim.detectors.base import detect_checked

        cands, reasons, seconds = detect_checked(self.detector, frame, gripper=self.spec.gripper)
        timings["detect"] = seconds
        labels = truth = None
        if self.label and not len(cands):
            labels = GraspLabels(np.zeros(0), np.zeros(0, bool), np.zeros(0, bool), np.zeros(0, np.int64))
        elif self.label:
            # labelled when read: a privileged order reads them all, the record only the executed row
            truth = LazyLabels(cands, frame.T_world_cam, self.scene.geometry(self.data, objects=sorted(inside)),
                               self.spec.gripper)
        return Observation(frame, cands, labels, visible, timings, reasons, truth=truth)

    # --- one cycle --------------------------------------------------------
    def attempt(self, obs: Observation, scores: np.ndarray, order_seconds: float = 0.0) -> AttemptRecord:
        """Try candidates in descending ``scores`` until one is executed.

        Raises:
            OrderError: ``scores`` is not one finite number per candidate, or the episode has
                ended (checked before any state changes).
        """
        from grare_sim.planning.cloud_filter import gripper_collides
        from grare_sim.planning.motion import CollisionChecker, MotionPlanner

        self.episode.check_open()
        scores = check_scores(scores, len(obs.candidates))
        cycle = self.episode.start_cycle(bool(obs.objects_in_bin))
        cands = obs.candidates
        rec = AttemptRecord(cycle=cycle, outcome="no_candidate", num_candidates=len(cands),
                            rejected=dict(obs.detector_reasons))
        rec.timings = dict(obs.timings, order=order_seconds)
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
        colliding = gripper_collides(points, cands, gripper=self.spec.gripper)
        rec.num_filtered = int(colliding.sum())
        rec.timings["filter"] = time.perf_counter() - t

        checker = CollisionChecker(self.model, self.data, margin=0.01, spec=self.spec)
        planner = MotionPlanner(checker, self.planner_name, time_limit=self.config.plan_time)
        T_wc = obs.frame.T_world_cam
        t_ik = t_plan = 0.0
        ik_tries = plan_tries = 0
        for slot in order:
            if colliding[slot]:
                continue
            if ik_tries >= self.config.max_ik_tries or plan_tries >= self.config.max_plan_tries:
                break
            ik_tries += 1
            tcp, poses, dt, skip = self._poses(cands, int(slot), T_wc, checker)
            t_ik += dt
            if poses is None:
                rec.skipped.append((int(slot), skip))
                continue
            q_pre, line, q_lift_line = poses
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
            rec.timings["ik"] = t_ik
            rec.timings["plan"] = t_plan
            self._pick(rec, obs, int(slot), int(rank_order[slot]), plan.path, line, q_lift_line, checker, planner,
                       tcp)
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

    def _poses(self, cands, slot: int, T_wc: np.ndarray, checker):
        """(TCP, (pre-grasp q, approach line, lift line) or None, IK seconds, why not) of candidate ``slot``."""
        R = T_wc[:3, :3] @ cands.rotations[slot]
        tcp = T_wc[:3, :3] @ cands.tcp_positions()[slot] + T_wc[:3, 3]
        if not approach_axis_ok(R):
            return tcp, None, 0.0, "ik: approach from below"
        t = time.perf_counter()
        poses = self.grasp_poses(R, tcp)
        dt = time.perf_counter() - t
        if poses is None:
            return tcp, None, dt, "ik"
        q_pre, line, q_lift_line = poses
        if checker.touches_cell([q_pre] + line + q_lift_line, self.static_geoms, self.finger_bodies,
                                margin=self.config.approach_clearance):
            return tcp, None, dt, "planning: approach or lift meets the cell"
        return tcp, poses, dt, None

    def _pick(self, rec: AttemptRecord, obs: Observation, slot: int, rank: int, path, line, q_lift_line, checker,
              planner, tcp: np.ndarray) -> None:
        """Execute candidate ``slot`` (planned to its pre-grasp pose along ``path``) and record it."""
        cands = obs.candidates
        rec.executed_slot = slot
        rec.rank_detector = int(cands.detector_rank[slot])
        rec.rank_order = rank
        lab = obs.label_row(slot)
        if lab is not None:
            rec.label = {"mu": float(lab.mu[0]), "collision": bool(lab.collision[0]),
                         "empty": bool(lab.empty[0]), "object": int(lab.object_id[0])}
        if obs.truth is not None:
            rec.timings["label"] = obs.truth.seconds
        t = time.perf_counter()
        sim0 = self.executor.sim_time
        try:
            rec.outcome = self._execute(path, line, q_lift_line, checker, planner, rec, float(cands.widths[slot]), tcp)
        except PhysicsError:
            rec.outcome = "physics"
            self.episode.stop("physics instability")
        rec.timings["execute_wall"] = time.perf_counter() - t
        rec.timings["execute_sim"] = self.executor.sim_time - sim0

    def _execute(self, path, line, lift, checker, planner, rec: AttemptRecord, width: float,
                 tcp: np.ndarray) -> str:
        """Grasp and lift, transfer, release; the attempt's outcome."""
        ex = self.executor
        q_observe = self.spec.observe_q
        g = grasp_and_lift(ex, self.hand, self.scene.geom_to_object, line, lift, width, tcp, path=path,
                           config=self.config)
        if g.outcome == "collision_approach":
            retreat(ex, line, q_observe)
            return g.outcome
        rec.gap = g.gap
        if g.outcome == "empty_grasp":
            retreat(ex, line, q_observe)
            return g.outcome
        obj = rec.object = g.object
        if g.outcome == "slip":
            rec.lost_at = "lift"
            ex.open_gripper()
            return_home(ex, checker, transfer_planner(planner, self.config), q_observe)
            return "slip"
        checker.sync(self.data)
        checker.attach(int(self.scene.body_ids[obj]))
        corners = object_corners(self.model, self.data, self.scene.body_ids[obj])
        q_place = place_config(self.ik, checker, self.data, self.tcp_site, corners, self.bins.place_bin,
                               self.q_place, self.config)
        planner = transfer_planner(planner, self.config)
        # to the pre-place pose above the release, then straight down (the descent clear of the bin's
        # walls and the placed objects, the object attached); else to the release pose directly
        down = descent_line(self.ik, self.data, self.tcp_site, corners, q_place, self.bins.place_bin_wall_top,
                            self.config)
        if down is not None and (len(down) < 2 or checker.first_invalid(down, planner.resolution) is not None):
            down = None  # released above the rim already, or the descent is blocked
        plan = planner.plan(ex.q, down[0] if down else q_place)
        rec.plans += 1
        rec.retries += max(0, plan.attempts - 1)
        checker.detach()
        if not plan.success:
            rec.failed_plans += 1
            # fall back to a straight joint move high above the bins
            ex.move_path([self.q_place])
            down = None
        else:
            ex.move_path(plan.path[1:])
            if down:
                ex.move_polyline(down[1:])
        held = self.held_object() == obj
        ex.open_gripper()
        ex.hold(0.5)
        if down:
            ex.move_polyline(down[-2::-1])  # straight up, the jaws open
        return_home(ex, checker, planner, q_observe)
        # lost on the way, or bounced out of the placement bin on release
        if obj in self.objects_in(self.bins.place_bin):
            return "success"
        rec.lost_at = "release" if held else "transfer"
        return "slip"

    def _after_cycle(self, rec: AttemptRecord, before: set) -> None:
        self.episode.end_cycle(rec, before, set(self.remaining()), set(self.objects_in(self.bins.place_bin)))

    def close(self) -> None:
        self.camera.close()
