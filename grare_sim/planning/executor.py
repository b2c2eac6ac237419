"""Execute joint paths and gripper commands in MuJoCo physics.

The arm's position servos track a time-parameterised reference (rest to rest
at every waypoint, trapezoidal velocity within the UR3's velocity and
acceleration limits). The gripper's target is ramped at the 2F-85 closing
speed until the fingers stall on the object; the grip is then held by the
actuator's bounded force. Objects move only through contact: there is no
kinematic attachment anywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grare_sim.errors import AssetError
from grare_sim.robots import UR3_2F85, RobotSpec, get_robot

SETTLE_TOL = 1e-3  # rad: a joint target counts as reached (at rest) within 1 mrad
SETTLE_TIMEOUT = 1.0  # s
CLOSE_SPEED = 0.10  # m/s of total finger travel (2F-85 datasheet: 20-150 mm/s)
STALL_SPEED = 0.002  # m/s: fingers slower than this ...
STALL_TIME = 0.06  # s: ... for this long have stalled
GUARD_CHECK_STEPS = 3  # contact checks of a guarded move every 3 steps (6 ms, under 1 mm of approach)
CONTACT_CHECK_STEPS = 10  # contact bookkeeping of an unguarded move every 10 steps (20 ms)
# NaN / blow-up check every 10 steps (20 ms) instead of every step: MuJoCo counts its bad-state
# warnings, so none is missed, and with sleeping piles the per-step check cost as much as the physics
STABILITY_CHECK_STEPS = 10


class PhysicsError(RuntimeError):
    """The simulation blew up (NaN state or MuJoCo instability warning)."""


@dataclass
class MoveResult:
    duration: float  # simulated seconds
    tracking_error: float  # max |q - q_ref| during the move [rad]
    final_error: float  # max |q - q_goal| at the end [rad]
    contacts: set  # geom pairs (robot geom, other geom) touched during the move
    watched_force: float = 0.0  # peak normal force between the robot and the watched geoms [N]
    stopped: bool = False  # a guarded move halted on contact before its end


def trapezoid_profile(t: np.ndarray, T: float) -> np.ndarray:
    """Normalised position s(t) in [0, 1] for a symmetric trapezoid of duration T.

    Uses a quarter of T for acceleration and deceleration each (peak speed
    4/3 of the mean), which stays within the limits used to compute T by
    :func:`segment_duration`.
    """
    if T <= 0:
        return np.ones_like(t)
    ta = T / 4.0
    v = 1.0 / (T - ta)
    a = v / ta
    t = np.clip(t, 0.0, T)
    s = np.where(t < ta, 0.5 * a * t**2,
                 np.where(t < T - ta, 0.5 * a * ta**2 + v * (t - ta), 1.0 - 0.5 * a * (T - t) ** 2))
    return s


_VMAX = np.array(UR3_2F85.velocity_limits)
_AMAX = np.array(UR3_2F85.acceleration_limits)


def segment_duration(dq: np.ndarray, vmax: np.ndarray = _VMAX, amax: np.ndarray = _AMAX, scale: float = 1.0) -> float:
    """Duration of a quarter-accel trapezoid that keeps every joint within vmax and amax.

    Peak speed is (4/3) |dq| / T and peak acceleration (16/3) |dq| / T^2.
    """
    dq = np.abs(dq)
    t_v = 4.0 / 3.0 * dq / (vmax * scale)
    t_a = np.sqrt(16.0 / 3.0 * dq / (amax * scale))
    return float(max(np.max(t_v, initial=0.0), np.max(t_a, initial=0.0), 0.05))


class Executor:
    """Drive the arm and the gripper of a scene's MjData in physics.

    Args:
        model, data: the scene's MjModel and MjData (stepped in place).
        speed_scale: fraction of the UR3's velocity/acceleration limits used.
        on_step: optional callback(data) every ``callback_every`` steps
            (e.g. a Rerun logger).
        spec: the robot (default: the registered UR3 + 2F-85).
    """

    def __init__(self, model, data, speed_scale: float = 0.5, on_step=None, callback_every: int = 25,
                 spec: RobotSpec | str | None = None):
        import mujoco

        self._mj = mujoco
        self.spec = spec = get_robot(spec)
        self.max_width = spec.gripper.max_width
        self._vmax, self._amax = np.array(spec.velocity_limits), np.array(spec.acceleration_limits)
        self.model, self.data = model, data
        self.speed_scale = speed_scale
        self.on_step, self.callback_every = on_step, callback_every
        self.arm_qadr = np.array([model.joint(j).qposadr[0] for j in spec.arm_joints])
        self.arm_dadr = np.array([model.joint(j).dofadr[0] for j in spec.arm_joints])
        self.arm_act = np.array([model.actuator(a).id for a in spec.arm_actuators])
        self.grip_act = model.actuator(spec.gripper_actuator).id
        self.finger_qadr = np.array([model.joint(j).qposadr[0] for j in spec.finger_joints])
        self.finger_dadr = np.array([model.joint(j).dofadr[0] for j in spec.finger_joints])
        # views into the state: no index copies per step
        self._q_arm = _view(data.qpos, self.arm_qadr)
        self._ctrl_arm = _view(data.ctrl, self.arm_act)
        self._v_fingers = _view(data.qvel, self.finger_dadr)
        self.robot_geoms = spec.robot_geom_mask(model)
        self.watched = np.zeros(model.ngeom, dtype=bool)  # e.g. the cell: table and bins
        self._peak = 0.0
        self._wrench = np.zeros(6)
        self.sim_time = 0.0
        self.steps = 0

    # --- state ----------------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        return self.data.qpos[self.arm_qadr].copy()

    def gap(self) -> float:
        """Current jaw opening between the pads [m]."""
        return float(self.max_width - self.data.qpos[self.finger_qadr].sum())

    def step(self, n: int = 1) -> None:
        """``n`` physics steps with the current controls (one call into MuJoCo when nobody watches)."""
        mj = self._mj
        if self.on_step is None:
            mj.mj_step(self.model, self.data, n)
            self.steps += n
        else:
            for _ in range(n):
                mj.mj_step(self.model, self.data)
                self.steps += 1
                if self.steps % self.callback_every == 0:
                    self.on_step(self.data)
        self.sim_time += n * self.model.opt.timestep
        self.check_stable()

    def _step1(self, k: int) -> None:
        """One step of a trajectory loop (its ``k``-th), checked every STABILITY_CHECK_STEPS."""
        self._mj.mj_step(self.model, self.data)
        self.steps += 1
        if self.on_step is not None and self.steps % self.callback_every == 0:
            self.on_step(self.data)
        self.sim_time += self.model.opt.timestep
        if k % STABILITY_CHECK_STEPS == STABILITY_CHECK_STEPS - 1:
            self.check_stable()

    def check_stable(self) -> None:
        d, w = self.data, self._mj.mjtWarning
        # MuJoCo resets the state on a bad position, velocity or acceleration and counts a warning
        bad = sum(d.warning[k].number for k in (w.mjWARN_BADQACC, w.mjWARN_BADQVEL, w.mjWARN_BADQPOS))
        if bad or not np.all(np.isfinite(d.qpos)) or np.abs(d.qvel).max(initial=0.0) > 1e3:
            raise PhysicsError("physics instability (NaN state or bad acceleration)")

    def watch(self, geom_ids) -> None:
        """Track the peak contact force between the robot and these geoms during moves."""
        self.watched[:] = False
        self.watched[list(geom_ids)] = True

    def _contacts(self) -> set:
        d, n = self.data, self.data.ncon
        out: set[tuple[int, int]] = set()
        if n:
            g1, g2 = d.contact.geom1[:n], d.contact.geom2[:n]
            ra, rb = self.robot_geoms[g1], self.robot_geoms[g2]
            mixed = np.flatnonzero(ra != rb)  # vectorised: a settled pile holds hundreds of contacts
            if len(mixed) == 0:
                return out
            rob = np.where(ra[mixed], g1[mixed], g2[mixed])
            other = np.where(ra[mixed], g2[mixed], g1[mixed])
            out.update(zip(rob.tolist(), other.tolist()))
            for i in mixed[self.watched[other]]:
                self._mj.mj_contactForce(self.model, d, int(i), self._wrench)
                self._peak = max(self._peak, abs(float(self._wrench[0])))
        return out

    # --- arm ------------------------------------------------------------
    def move_path(self, path, settle: bool = True) -> MoveResult:
        """Track a joint path (list of (6,) waypoints), rest to rest at each waypoint."""
        dt = self.model.opt.timestep
        t_start = self.sim_time
        self._peak = 0.0
        track = 0.0
        contacts: set[tuple[int, int]] = set()
        q_prev = self.q
        for q_next in map(np.asarray, path):
            dq = q_next - q_prev
            T = segment_duration(dq, self._vmax, self._amax, scale=self.speed_scale)
            n = max(1, int(np.ceil(T / dt)))
            refs = q_prev + trapezoid_profile(np.arange(1, n + 1) * dt, n * dt)[:, None] * dq
            track = max(track, self._track(refs, CONTACT_CHECK_STEPS, contacts)[0])
            q_prev = q_next
        if settle:
            self.settle_arm(q_prev)
        contacts |= self._contacts()
        return MoveResult(self.sim_time - t_start, track, float(np.abs(self.q - q_prev).max()), contacts,
                          self._peak)

    def _track(self, refs: np.ndarray, every: int, contacts: set, stop_force: float | None = None):
        """Servo the arm along ``refs`` (n, 6), one row per step; contacts every ``every`` steps.

        Returns (max tracking error [rad], whether a guarded move halted on ``stop_force``).
        """
        ctrl, q = self._ctrl_arm, self._q_arm
        qs = np.empty_like(refs)
        if self.on_step is not None:
            step = self._step1
        else:  # _step1 without its callback, its attribute lookups bound once (the loop's per-step cost)
            mj_step, m, d, dt = self._mj.mj_step, self.model, self.data, self.model.opt.timestep

            def step(k: int) -> None:
                mj_step(m, d)
                self.steps += 1
                self.sim_time += dt
                if k % STABILITY_CHECK_STEPS == STABILITY_CHECK_STEPS - 1:
                    self.check_stable()
        for k, ref in enumerate(refs):
            ctrl[:] = ref
            step(k)
            qs[k] = q
            if k % every == 0:
                contacts |= self._contacts()
                if stop_force is not None and self._peak > stop_force:
                    self.check_stable()
                    return float(np.abs(qs[:k + 1] - refs[:k + 1]).max()), True
        self.check_stable()
        return float(np.abs(qs - refs).max()), False

    def move_polyline(self, path, settle: bool = True, stop_force: float | None = None) -> MoveResult:
        """Track a dense, nearly straight joint path (e.g. IK points of a Cartesian line)
        with one trapezoid over its whole length, without stopping at the waypoints.

        ``stop_force``: a guarded move (as a robot's force-limited approach): halt where the
        contact force against the watched geoms first exceeds it, and hold that pose.
        """
        dt = self.model.opt.timestep
        t_start = self.sim_time
        self._peak = 0.0
        pts = np.vstack([self.q[None], np.asarray(path, float)])
        seg = np.abs(np.diff(pts, axis=0))
        arc = np.concatenate([[0.0], np.cumsum(seg.max(axis=1))])
        if arc[-1] <= 0:
            return MoveResult(0.0, 0.0, 0.0, set())
        T = segment_duration(seg.sum(axis=0), self._vmax, self._amax, scale=self.speed_scale)
        n = max(1, int(np.ceil(T / dt)))
        s = trapezoid_profile(np.arange(1, n + 1) * dt, n * dt) * arc[-1]
        refs = np.stack([np.interp(s, arc, pts[:, j]) for j in range(6)], axis=1)
        contacts: set[tuple[int, int]] = set()
        every = CONTACT_CHECK_STEPS if stop_force is None else GUARD_CHECK_STEPS
        track, stopped = self._track(refs, every, contacts, stop_force)
        if stopped:
            hold = self.q.copy()
            self.settle_arm(hold)
            contacts |= self._contacts()
            return MoveResult(self.sim_time - t_start, track, float(np.abs(self.q - pts[-1]).max()),
                              contacts, self._peak, stopped=True)
        if settle:
            self.settle_arm(pts[-1])
        contacts |= self._contacts()
        return MoveResult(self.sim_time - t_start, track, float(np.abs(self.q - pts[-1]).max()), contacts,
                          self._peak)

    def settle_arm(self, q_goal: np.ndarray, tol: float = SETTLE_TOL, timeout: float = SETTLE_TIMEOUT) -> float:
        """Hold ``q_goal`` until every joint is within ``tol`` and at rest (or timeout)."""
        self._ctrl_arm[:] = q_goal
        t0 = self.sim_time
        while self.sim_time - t0 < timeout:
            self.step(10)
            err = np.abs(self._q_arm - q_goal).max()
            if err < tol and np.abs(self.data.qvel[self.arm_dadr]).max() < 0.01:
                break
        return float(np.abs(self.q - q_goal).max())

    def hold(self, seconds: float) -> None:
        self.step(max(1, int(round(seconds / self.model.opt.timestep))))

    # --- gripper --------------------------------------------------------
    def close_gripper(self, speed: float = CLOSE_SPEED, timeout: float = 1.5) -> float:
        """Ramp the jaws closed until they stall (on an object or fully closed).

        Returns:
            the jaw gap at the stall [m].
        """
        dt = self.model.opt.timestep
        target = float(self.data.ctrl[self.grip_act])
        still, t0, k = 0.0, self.sim_time, 0
        ctrl, v_fingers = self.data.ctrl, self._v_fingers
        while self.sim_time - t0 < timeout:
            target = min(self.max_width, target + speed * dt)
            ctrl[self.grip_act] = target
            self._step1(k)
            k += 1
            v = float(np.abs(v_fingers).sum())
            still = still + dt if v < STALL_SPEED and self.sim_time - t0 > 0.05 else 0.0
            if still >= STALL_TIME:
                break
        self.check_stable()
        # Command full closure: the bounded actuator force is the grip force.
        self.data.ctrl[self.grip_act] = self.max_width
        self.step(int(0.1 / dt))
        return self.gap()

    def open_gripper(self, width: float | None = None, speed: float = 0.15, settle: float = 0.2) -> float:
        """Open (or pre-shape) the jaws to ``width`` [m] (default: fully) at ``speed``; returns the gap."""
        dt = self.model.opt.timestep
        w = self.max_width
        goal = w - float(np.clip(w if width is None else width, 0.0, w))  # ctrl = total finger travel
        target = float(self.data.ctrl[self.grip_act])
        step = speed * dt
        k = 0
        while abs(target - goal) > 1e-9:
            target = goal if abs(goal - target) <= step else target + np.sign(goal - target) * step
            self.data.ctrl[self.grip_act] = target
            self._step1(k)
            k += 1
        self.check_stable()
        self.step(int(settle / dt))
        return self.gap()


def _view(arr: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``arr[idx]`` as a writable view; ``idx`` must be a contiguous run (cell_spec attaches the
    robot first, so its joints, dofs and actuators are)."""
    idx = np.asarray(idx)
    if not (len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx)))):
        raise AssetError("the robot's joints, dofs or actuators are not contiguous in the model "
                         f"(attach the robot first): {idx.tolist()}")
    return arr[idx[0]:idx[0] + len(idx)]
