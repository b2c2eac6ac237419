"""Joint-space motion planning with OMPL, MuJoCo collision checking as validity.

A private copy of the scene model carries a safety margin on every robot geom,
so a state is valid only when the robot stays ``margin`` away from the cell,
the objects and itself. Paths are simplified, then re-validated densely
(OMPL's own checks are discrete); failures are retried over planner seeds.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np

from grare_sim.robots import RobotSpec, get_robot

PLANNERS = ("rrtstar", "rrtconnect")
DEFAULT_PLANNER = "rrtstar"  # the paper's, for the grasp motion
SEEDS = (0, 1, 2, 3, 4, 5)  # the paper's planning trace shows seeds 0-5
RRTSTAR_GOAL_BIAS = 0.2  # OMPL default 0.05: a single tree must hit the exact goal state
RRTSTAR_RANGE = 0.6  # rad per extension (OMPL default: 20 % of the space's extent)
SIMPLIFY_BUDGET = 2000  # validity checks for shortcutting (about what 0.05 s of OMPL's timed default did)


@dataclass
class PlanResult:
    path: list  # (6,) waypoints, start first; empty when failed
    success: bool
    reason: str = ""
    attempts: int = 0  # planner runs (1 + retries)
    seconds: float = 0.0
    seeds: list = field(default_factory=list)


class CollisionChecker:
    """MuJoCo collision queries for arm configurations in the current scene.

    Args:
        model: the scene model (copied; the original is not modified).
        data: the scene's MjData, whose object poses are used.
        margin: safety margin of every robot geom [m].
        spec: the robot (default: the registered UR3 + 2F-85).
    """

    def __init__(self, model, data, margin: float = 0.01, spec: RobotSpec | str | None = None):
        import mujoco

        self._mj = mujoco
        self.spec = get_robot(spec)
        self.model = copy.copy(model)
        self.robot_geoms = self.spec.robot_geom_mask(self.model)
        self.model.geom_margin[self.robot_geoms] = margin
        # Only robot-involved pairs matter here: objects and the cell stop colliding among
        # themselves in this copy (a settled pile is full of contacts that cost time).
        m = self.model
        colliding = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        self._world_bits = (colliding & ~self.robot_geoms)
        m.geom_contype[self.robot_geoms & colliding] = 1
        m.geom_conaffinity[self.robot_geoms & colliding] = 3
        m.geom_contype[self._world_bits] = 2
        m.geom_conaffinity[self._world_bits] = 1
        self.data = mujoco.MjData(self.model)
        self.arm_qadr = np.array([self.model.joint(j).qposadr[0] for j in self.spec.arm_joints])
        self.sync(data)
        self.attached: tuple[int, int, np.ndarray] | None = None  # (body id, qpos adr, T_tcp_obj)
        self.tcp = self.model.site(self.spec.tcp_site).id
        # per-check buffers and views: a check costs tens of microseconds, so allocations count
        a = self.arm_qadr
        contiguous = len(a) and np.array_equal(a, np.arange(a[0], a[0] + len(a)))
        self._q_arm = self.data.qpos[a[0]:a[0] + len(a)] if contiguous else None
        self._T_tcp = np.eye(4)
        self._T_obj = np.empty((4, 4))
        self._R_obj = np.empty((3, 3))
        self._robot_list = self.robot_geoms.tolist()
        self._held_list: list | None = None
        self.checks = 0
        self._allowed: set = set()
        self._allowed_mat: np.ndarray | None = None  # the same pairs as a symmetric geom x geom mask
        self._held_geom: np.ndarray | None = None  # geoms of the attached body
        self._quat = np.zeros(4)
        # no explicit <pair>: a contact here always involves a robot geom (the world's bits never meet)
        self._robot_in_every_contact = m.npair == 0
        # movable objects: colliding geoms on free bodies (not the robot, not the cell)
        free_body = np.zeros(m.nbody, dtype=bool)
        free_body[m.jnt_bodyid[m.jnt_type == 0]] = True  # mjJNT_FREE
        self.object_geoms = self._world_bits & free_body[m.geom_bodyid]

    @property
    def allowed(self) -> set:
        """(geom, geom) pairs ignored, smaller id first (e.g. contacts the start state already has)."""
        return self._allowed

    @allowed.setter
    def allowed(self, pairs) -> None:
        self._allowed = set(pairs)
        self._allowed_mat = None
        if self._allowed:
            mat = np.zeros((self.model.ngeom, self.model.ngeom), dtype=bool)
            a, b = np.array(sorted(self._allowed)).T
            mat[a, b] = mat[b, a] = True
            self._allowed_mat = mat

    def sync(self, data) -> None:
        """Copy the scene state (objects, fingers) from the physics data."""
        self.data.qpos[:] = data.qpos
        self._mj.mj_kinematics(self.model, self.data)

    def attach(self, body_id: int) -> None:
        """Carry ``body_id`` rigidly with the TCP *in planning only* (physics holds it by friction)."""
        T_w_tcp = self._tcp_pose()
        T_w_obj = np.eye(4)
        T_w_obj[:3, :3] = self.data.xmat[body_id].reshape(3, 3)
        T_w_obj[:3, 3] = self.data.xpos[body_id]
        adr = self.model.jnt_qposadr[self.model.body_jntadr[body_id]]
        self.attached = (body_id, adr, np.linalg.inv(T_w_tcp) @ T_w_obj)
        self._held_geom = self.model.geom_bodyid == body_id
        self._held_list = self._held_geom.tolist()
        held = self._held_geom & self._world_bits
        self.model.geom_contype[held], self.model.geom_conaffinity[held] = 1, 3

    def detach(self) -> None:
        if self.attached is not None:
            held = (self.model.geom_bodyid == self.attached[0]) & self._world_bits
            self.model.geom_contype[held], self.model.geom_conaffinity[held] = 2, 1
        self.attached = None
        self._held_geom = None
        self._held_list = None

    def _tcp_pose(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[self.tcp].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[self.tcp]
        return T

    def valid(self, q: np.ndarray) -> bool:
        """Whether arm joints ``q`` keep the robot (and the attached object) clear of everything but
        the ignored pairs; the attached object may touch the gripper."""
        mj, m, d = self._mj, self.model, self.data
        self.checks += 1
        if self._q_arm is not None:
            self._q_arm[:] = q
        else:
            d.qpos[self.arm_qadr] = q
        mj.mj_kinematics(m, d)
        attached = self.attached
        if attached is not None:
            _, adr, T_tcp_obj = attached
            T_tcp, T = self._T_tcp, self._T_obj
            T_tcp[:3, :3] = d.site_xmat[self.tcp].reshape(3, 3)
            T_tcp[:3, 3] = d.site_xpos[self.tcp]
            np.matmul(T_tcp, T_tcp_obj, out=T)
            d.qpos[adr:adr + 3] = T[:3, 3]
            self._R_obj[:] = T[:3, :3]
            mj.mju_mat2Quat(self._quat, self._R_obj.reshape(-1))
            d.qpos[adr + 3:adr + 7] = self._quat
            mj.mj_kinematics(m, d)
        mj.mj_collision(m, d)
        n = d.ncon
        if n == 0:
            return True
        if attached is None and self._allowed_mat is None and self._robot_in_every_contact:
            return False
        # a few contacts: a plain loop is quicker than array operations on them
        robot, held_of, allowed = self._robot_list, self._held_list, self._allowed
        contact = d.contact
        for a, b in zip(contact.geom1[:n].tolist(), contact.geom2[:n].tolist()):
            touches_robot = robot[a] or robot[b]
            involved = touches_robot and (a, b) not in allowed and (b, a) not in allowed
            if held_of is not None:  # set with ``attached``
                held = held_of[a] or held_of[b]
                # the held object may touch the gripper, nothing else
                involved = (involved or held) and not (held and touches_robot)
            if involved:
                return False
        return True

    def object_contacts(self, q: np.ndarray):
        """Robot-object geom pairs in contact at ``q``, or None if the robot also meets
        anything else (the cell, itself)."""
        self.valid(q)
        d = self.data
        n = d.ncon
        pairs = set()
        for a, b in zip(d.contact.geom1[:n], d.contact.geom2[:n]):
            ra, rb = self.robot_geoms[a], self.robot_geoms[b]
            if not (ra or rb):
                continue
            other = b if ra else a
            if ra and rb or not self.object_geoms[other]:
                return None
            pairs.add((min(int(a), int(b)), max(int(a), int(b))))
        return pairs

    def touches_cell(self, path, static_geoms, skip_bodies=(), margin: float = 0.003,
                     resolution: float = 0.02) -> bool:
        """Whether a robot geom (except those on ``skip_bodies``) comes within ``margin`` of a
        ``static_geoms`` geom anywhere along ``path`` (interpolated every ``resolution`` rad).

        Checks the straight approach and lift, where the target object may be touched but
        the wrist and palm must not jam against a bin wall (the grasp labels only model
        the gripper, with a 1 mm tolerance).
        """
        mj, m, d = self._mj, self.model, self.data
        static = np.zeros(m.ngeom, dtype=bool)
        static[list(static_geoms)] = True
        skip = np.isin(m.geom_bodyid, list(skip_bodies))
        watch = self.robot_geoms & ~skip
        for a, b in zip(path[:-1], path[1:]):
            a, b = np.asarray(a, float), np.asarray(b, float)
            n = max(2, int(np.ceil(np.abs(b - a).max() / resolution)) + 1)
            for s in np.linspace(0.0, 1.0, n):
                d.qpos[self.arm_qadr] = a + s * (b - a)
                mj.mj_kinematics(m, d)
                mj.mj_collision(m, d)
                k = d.ncon
                if not k:
                    continue
                g1, g2 = d.contact.geom1[:k], d.contact.geom2[:k]
                hit = ((watch[g1] & static[g2]) | (watch[g2] & static[g1])) & (d.contact.dist[:k] < margin)
                if hit.any():
                    return True
        return False

    def first_invalid(self, path, resolution: float = 0.01):
        """Index of the first invalid interpolated state along ``path`` (None if all valid)."""
        k = 0
        for a, b in zip(path[:-1], path[1:]):
            n = max(2, int(np.ceil(np.abs(b - a).max() / resolution)) + 1)
            for s in np.linspace(0.0, 1.0, n):
                if not self.valid(a + s * (b - a)):
                    return k
            k += 1
        return None


class MotionPlanner:
    """OMPL planner in the UR3's 6-D joint space.

    Args:
        checker: the collision checker (its state is the planning scene).
        planner: 'rrtstar' (the paper's) or 'rrtconnect'.
        time_limit: nominal planning time [s]; the wall-clock cap per run is
            max(120 s, 20 x this), a safety net against a hung query only.
        seeds: planner seeds tried in turn until one run's path validates.
        check_budget: validity checks per planner run. Runs end on this
            budget (or on the first solution for RRTConnect), not on the
            clock, so the same seed gives the same path on any machine.
        resolution: validity-checking resolution [rad] along edges and in
            the dense re-validation of the final path.
    """

    def __init__(self, checker: CollisionChecker, planner: str = DEFAULT_PLANNER, time_limit: float = 0.25,
                 resolution: float = 0.01, check_budget: int = 40000, seeds=SEEDS):
        if planner not in PLANNERS:
            from grare_sim.errors import unknown

            raise unknown("planner", planner, PLANNERS)
        self.checker = checker
        self.planner = planner
        self.time_limit = time_limit
        self.resolution = resolution
        self.check_budget = int(check_budget)
        self.seeds = tuple(int(s) for s in seeds)

    def plan(self, q_start: np.ndarray, q_goal: np.ndarray, seeds=None) -> PlanResult:
        """Plan from ``q_start`` to ``q_goal``, retrying over ``seeds`` (default: the planner's)."""
        seeds = self.seeds if seeds is None else tuple(seeds)
        t0 = time.perf_counter()
        q_start, q_goal = np.asarray(q_start, float), np.asarray(q_goal, float)
        if not self.checker.valid(q_start):
            # An object resting against the arm (dropped onto the fingers, leaning on a link)
            # would block every plan: its start contacts are allowed, so the arm can move away.
            pairs = None if self.checker.allowed else self.checker.object_contacts(q_start)
            if not pairs:
                return PlanResult([], False, "start in collision", 0, time.perf_counter() - t0)
            self.checker.allowed = pairs
            try:
                return self.plan(q_start, q_goal, seeds)
            finally:
                self.checker.allowed = set()
        if not self.checker.valid(q_goal):
            return PlanResult([], False, "goal in collision", 0, time.perf_counter() - t0)
        # A straight joint-space segment that is valid needs no sampling.
        if self.checker.first_invalid([q_start, q_goal], self.resolution) is None:
            return PlanResult([q_start, q_goal], True, "", 0, time.perf_counter() - t0)
        tried = []
        for seed in seeds:
            tried.append(seed)
            path = self._run(q_start, q_goal, seed)
            if path is not None and self.checker.first_invalid(path, self.resolution / 2) is None:
                return PlanResult(path, True, "", len(tried), time.perf_counter() - t0, tried)
        return PlanResult([], False, "planning failed", len(tried), time.perf_counter() - t0, tried)

    def _run(self, q_start, q_goal, seed: int):
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou

        ou.setLogLevel(ou.LOG_NONE)
        ou.RNG.setSeed(int(seed) + 1)  # OMPL rejects seed 0
        space = ob.RealVectorStateSpace(6)
        bounds = ob.RealVectorBounds(6)
        for j, (lo, hi) in enumerate(get_robot(getattr(self.checker, "spec", None)).joint_limits):
            # plan within +-pi of the start: the UR3's +-2 pi range only adds wrap-around detours. The
            # goal stays inside: outside the bounds RRTConnect never reached it and spun until the
            # 120 s clock cap with no validity check (a transfer in paper10 scene 9, seed 0)
            bounds.setLow(j, max(lo, min(q_start[j] - np.pi, q_goal[j])))
            bounds.setHigh(j, min(hi, max(q_start[j] + np.pi, q_goal[j])))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        ss.setStateValidityChecker(lambda s: self.checker.valid(np.array([s[i] for i in range(6)])))
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(self.resolution / space.getMaximumExtent())
        start, goal = space.allocState(), space.allocState()
        for j in range(6):
            start[j], goal[j] = float(q_start[j]), float(q_goal[j])
        ss.setStartAndGoalStates(start, goal)
        if self.planner == "rrtstar":
            planner = og.RRTstar(si)
            planner.setGoalBias(RRTSTAR_GOAL_BIAS)
            planner.setRange(RRTSTAR_RANGE)
        else:
            planner = og.RRTConnect(si)
        ss.setPlanner(planner)
        ss.setup()
        start_checks = self.checker.checks
        # The clock only guards against a hung query: at 20 x time_limit it cut runs short on a loaded
        # machine and made results depend on the load (1 vs 2 workers differed under CI contention).
        deadline = time.perf_counter() + max(120.0, self.time_limit * 20)
        pdef = ss.getProblemDefinition()

        def stop() -> bool:
            # deterministic budget; the generous clock cap only guards against a pathological query
            if self.planner == "rrtconnect" and pdef.hasExactSolution():
                return True
            return self.checker.checks - start_checks >= self.check_budget or time.perf_counter() > deadline

        ss.solve(ob.PlannerTerminationCondition(stop))
        if not ss.haveExactSolutionPath():
            return None
        # OMPL's simplifySolution(seconds) stops on the clock: a budget of checks keeps it reproducible
        simplify_from = self.checker.checks
        ss.simplifySolution(ob.PlannerTerminationCondition(
            lambda: self.checker.checks - simplify_from >= SIMPLIFY_BUDGET))
        p = ss.getSolutionPath()
        return [np.array([p.getState(i)[j] for j in range(6)]) for i in range(p.getStateCount())]
