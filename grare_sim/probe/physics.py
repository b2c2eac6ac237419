"""One grasp in physics: restore the settled scene, execute, lift and hold, classify the outcome."""

from __future__ import annotations

import numpy as np

HOLD_SECONDS = 2.0  # issue 12: lift 15 cm, hold 2 s
#: outcomes; 'unreachable' (no IK, approach from below, approach or lift meets the cell: the loop
#: would never execute it) is left out of calibration and AUC and counts as a failure in physics AP
OUTCOMES = ("success", "slip_lift", "slip_hold", "empty_grasp", "collision_approach", "collision_pregrasp",
            "unreachable", "physics")


class GraspProbe:
    """Execute single grasps of one scene from its settled state (restored bit for bit each time).

    Args:
        scene: a built :class:`grare_sim.sim.scene.Scene`.
    """

    def __init__(self, scene):
        import mujoco

        from grare_sim.loop.pick_loop import PickLoop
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
                                     margin=loop.config.approach_clearance):
            return dict(out, reason="approach or lift meets the cell", success=False, sim_s=0.0)
        # the arm placed at the pre-grasp pose (the planned transit is not part of the grasp)
        self.data.qpos[ex.arm_qadr] = q_pre
        self.data.ctrl[ex.arm_act] = q_pre
        self._mj.mj_forward(self.model, self.data)
        if self._penetrates():
            return dict(out, outcome="collision_pregrasp", success=False, sim_s=0.0)
        try:
            # the closed loop's grasp, up to the lift, then a hold
            g = grasp_and_lift(ex, loop.hand, loop.scene.geom_to_object, line, lift, width, tcp, config=loop.config)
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
