"""Inverse kinematics of the UR3 TCP with mink (differential IK, QP with joint limits).

The solver runs on a robot-only model (cell + arm, no objects), so object
joints never enter the QP. Every answer is checked by forward kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grare_sim.robots import RobotSpec, get_robot

POS_TOL = 1e-3  # m, FK check (issue: reach to 1 mm)
ROT_TOL = 0.01  # rad
# Flip about the approach axis: a parallel-jaw grasp is symmetric under it.
FLIP = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class IKResult:
    q: np.ndarray  # (6,) arm joints [rad]
    success: bool
    pos_err: float  # m
    rot_err: float  # rad
    iterations: int
    reason: str = ""


def rot_angle(R: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


class IKSolver:
    """Solve for arm joints that put a site at a world pose.

    Args:
        site: the controlled site (default: the spec's TCP).
        dt: integration step of the differential IK [s].
        max_iters: iterations per seed.
        spec: the robot (default: the registered UR3 + 2F-85).
    """

    def __init__(self, site: str | None = None, dt: float = 0.05, max_iters: int = 150,
                 spec: RobotSpec | str | None = None):
        import mink
        import mujoco

        self.spec = get_robot(spec)
        site = site or self.spec.tcp_site
        self._mink, self._mujoco = mink, mujoco
        self.model = self.spec.cell_mjspec().compile()
        self.site = site
        self.site_id = self.model.site(site).id
        self.dt, self.max_iters = dt, max_iters
        self.arm_qadr = np.array([self.model.joint(j).qposadr[0] for j in self.spec.arm_joints])
        self.config = mink.Configuration(self.model)
        self.task = mink.FrameTask(site, "site", position_cost=1.0, orientation_cost=1.0)
        self.posture = mink.PostureTask(self.model, cost=1e-3)
        self.limits = [mink.ConfigurationLimit(self.model)]

    def fk(self, q_arm: np.ndarray) -> np.ndarray:
        """Site pose (4, 4) in the world for arm joints ``q_arm``."""
        data = self.config.data
        q = np.zeros(self.model.nq)
        q[self.arm_qadr] = q_arm
        data.qpos[:] = q
        self._mujoco.mj_kinematics(self.model, data)
        T = np.eye(4)
        T[:3, :3] = data.site_xmat[self.site_id].reshape(3, 3)
        T[:3, 3] = data.site_xpos[self.site_id]
        return T

    def _solve_one(self, T_target: np.ndarray, q_seed: np.ndarray) -> IKResult:
        mink = self._mink
        q = np.zeros(self.model.nq)
        q[self.arm_qadr] = q_seed
        self.config.update(q)
        self.posture.set_target(q)
        self.task.set_target(mink.SE3.from_matrix(T_target))
        it = 0
        for it in range(1, self.max_iters + 1):  # noqa: B007  (the count is reported after the loop)
            err = self.task.compute_error(self.config)
            if np.linalg.norm(err[:3]) < 1e-4 and np.linalg.norm(err[3:]) < 1e-3:
                break
            try:
                vel = mink.solve_ik(self.config, [self.task, self.posture], self.dt, "daqp", damping=1e-3,
                                    limits=self.limits)
            except mink.NoSolutionFound:  # an infeasible step (a target far out of reach): judged below
                break
            self.config.integrate_inplace(vel, self.dt)
        q_arm = self.config.q[self.arm_qadr].copy()
        T = self.fk(q_arm)
        pos_err = float(np.linalg.norm(T[:3, 3] - T_target[:3, 3]))
        rot_err = rot_angle(T[:3, :3].T @ T_target[:3, :3])
        ok = pos_err <= POS_TOL and rot_err <= ROT_TOL
        return IKResult(q_arm, ok, pos_err, rot_err, it, "" if ok else "unreachable")

    def solve(self, T_target: np.ndarray, q_seed: np.ndarray, symmetric: bool = False,
              extra_seeds: tuple = ()) -> IKResult:
        """Best IK answer for ``T_target`` (4, 4), trying ``q_seed`` then ``extra_seeds``.

        With ``symmetric`` the target may also be flipped 180 degrees about
        its x axis (a parallel-jaw grasp); the solution closest to ``q_seed``
        in joint space wins.
        """
        targets = [T_target]
        if symmetric:
            T2 = T_target.copy()
            T2[:3, :3] = T_target[:3, :3] @ FLIP
            targets.append(T2)
        closest = None
        for seed in (np.asarray(q_seed, float), *map(np.asarray, extra_seeds)):
            results = [self._solve_one(T, seed) for T in targets]
            good = [r for r in results if r.success]
            if good:
                return min(good, key=lambda r: float(np.abs(r.q - q_seed).sum()))
            for r in results:
                if closest is None or r.pos_err < closest.pos_err:
                    closest = r
        assert closest is not None  # q_seed is always tried and targets is never empty
        return closest
