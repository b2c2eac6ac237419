"""mink IK and OMPL planning with MuJoCo collision checking, executed in physics."""

import mujoco
import numpy as np
import pytest

from conftest import R_DOWN, pose, primitive_cell
from grare_sim.planning.executor import Executor
from grare_sim.planning.ik import POS_TOL, ROT_TOL, rot_angle
from grare_sim.planning.motion import CollisionChecker, MotionPlanner
from grare_sim.sim import robot
from grare_sim.robots import ur3


def test_ik_reaches_reachable_poses(ik_solver):
    rng = np.random.default_rng(1)
    for _ in range(10):
        q_true = ur3.OBSERVE_Q + rng.uniform(-0.4, 0.4, 6)
        T = ik_solver.fk(q_true)
        res = ik_solver.solve(T, ur3.OBSERVE_Q)
        assert res.success, res
        T_got = ik_solver.fk(res.q)
        assert np.linalg.norm(T_got[:3, 3] - T[:3, 3]) <= POS_TOL
        assert rot_angle(T_got[:3, :3].T @ T[:3, :3]) <= ROT_TOL


def test_ik_reports_unreachable_poses(ik_solver):
    res = ik_solver.solve(pose(R_DOWN, [0.9, 0.0, 0.05]), ur3.OBSERVE_Q)
    assert not res.success and res.reason == "unreachable"
    assert res.pos_err > 0.1


def _pillar(spec):
    body = spec.worldbody.add_body(name="pillar", pos=[0.30, 0.20, 0.15])
    body.add_geom(name="pillar", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.03, 0.03, 0.15], group=3)


@pytest.mark.parametrize("planner", ["rrtconnect", "rrtstar"])
def test_ompl_plans_around_an_obstacle_and_execution_stays_clear(planner, ik_solver):
    model, data, _, _ = primitive_cell(pos=[0.22, -0.08, 0.036], extra=_pillar)
    goal = ik_solver.solve(pose(R_DOWN, [0.30, 0.32, 0.15]), ur3.OBSERVE_Q, symmetric=True)
    assert goal.success
    checker = CollisionChecker(model, data, margin=0.01)
    assert checker.first_invalid([ur3.OBSERVE_Q, goal.q]) is not None  # the straight move hits the pillar
    mp = MotionPlanner(checker, planner, time_limit=1.0 if planner == "rrtstar" else 0.3)
    plan = mp.plan(ur3.OBSERVE_Q, goal.q)
    assert plan.success, plan.reason
    assert checker.first_invalid(plan.path, 0.005) is None
    ex = Executor(model, data)
    res = ex.move_path(plan.path[1:])
    assert res.final_error < 2e-3
    static = {model.geom("pillar").id} | {g for g in range(model.ngeom) if model.geom(g).name.startswith(
        ("grasp_bin", "place_bin", "table"))}
    assert not any(b in static for _, b in res.contacts)


def test_planner_reports_a_goal_in_collision(ik_solver):
    model, data, _, _ = primitive_cell()
    # TCP below the bin floor
    goal = ik_solver.solve(pose(R_DOWN, [0.27, 0.0, -0.02]), ur3.OBSERVE_Q, symmetric=True)
    checker = CollisionChecker(model, data)
    plan = MotionPlanner(checker, "rrtconnect").plan(ur3.OBSERVE_Q, goal.q)
    assert not plan.success and plan.reason == "goal in collision"


def test_unknown_planner_is_a_one_line_error():
    model, data, _, _ = primitive_cell()
    from grare_sim.errors import ConfigError

    with pytest.raises(ConfigError, match="valid choices: rrtconnect, rrtstar"):
        MotionPlanner(CollisionChecker(model, data), "prm")


def _static_geoms(model):
    return {g for g in range(model.ngeom) if model.geom(g).name.startswith(("grasp_bin", "place_bin", "table"))}


def test_guarded_approach_halts_on_the_floor(ik_solver):
    model, data, _, _ = primitive_cell(pos=[0.22, -0.08, 0.036])
    floor = 0.01
    above = ik_solver.solve(pose(R_DOWN, [0.30, 0.05, floor + 0.06]), ur3.OBSERVE_Q, symmetric=True)
    below = ik_solver.solve(pose(R_DOWN, [0.30, 0.05, floor - 0.02]), above.q)  # 2 cm into the floor
    assert above.success and below.success
    ex = Executor(model, data)
    ex.watch(_static_geoms(model))
    ex.move_path([above.q])
    res = ex.move_polyline([below.q], stop_force=5.0)
    assert res.stopped
    tcp_z = data.site_xpos[model.site(robot.TCP_SITE).id][2]
    assert floor - 0.01 < tcp_z < floor + 0.02  # halted at the floor, not 2 cm into it
    assert res.watched_force < 200.0


def test_wrist_meeting_a_wall_is_detected(ik_solver):
    model, data, _, _ = primitive_cell(pos=[0.22, -0.08, 0.036])
    checker = CollisionChecker(model, data)
    fingers = [model.geom_bodyid[model.geom(n).id] for n in robot.PAD_GEOMS]
    static = _static_geoms(model)
    # straight down in the middle of the tray: nothing but the fingertips near the cell
    clear = [ik_solver.solve(pose(R_DOWN, [0.30, 0.05, z]), ur3.OBSERVE_Q, symmetric=True).q for z in (0.10, 0.03)]
    assert not checker.touches_cell(clear, static, fingers)
    # fingertips at the foot of the tray's near wall: the palm above them meets the sloped wall
    low = ik_solver.solve(pose(R_DOWN, [0.15, 0.05, -0.01]), ur3.OBSERVE_Q, symmetric=True)
    assert low.success
    assert checker.touches_cell([clear[0], low.q], static, fingers)


def test_planner_moves_away_from_an_object_resting_on_the_arm(ik_solver):
    start = ik_solver.solve(pose(R_DOWN, [0.27, 0.0, 0.15]), ur3.OBSERVE_Q, symmetric=True)
    assert start.success
    model0, data0, _, _ = primitive_cell()
    ex = Executor(model0, data0)
    ex.move_path([start.q])
    tcp = data0.site_xpos[model0.site(robot.TCP_SITE).id]
    # a box under one open finger, touching its tip (as if the arm had come to rest on it)
    finger = data0.geom_xpos[model0.geom(robot.PAD_GEOMS[0]).id]
    model, data, body, _ = primitive_cell(pos=[finger[0], finger[1], tcp[2] - 0.02])  # 5 mm overlap
    qa = [model.joint(j).qposadr[0] for j in robot.ARM_JOINTS]
    data.qpos[qa] = start.q
    mujoco.mj_forward(model, data)
    checker = CollisionChecker(model, data, margin=0.01)
    assert not checker.valid(start.q)
    assert checker.object_contacts(start.q)
    plan = MotionPlanner(checker, "rrtconnect").plan(start.q, ur3.OBSERVE_Q)
    assert plan.success, plan.reason
    assert checker.allowed == set()  # the allowance lasts one query


def test_plans_depend_on_the_seed_only(ik_solver):
    """Same seed, same path, whatever was planned before in the process; other seeds differ."""
    model, data, _, _ = primitive_cell(pos=[0.22, -0.08, 0.036], extra=_pillar)
    goal = ik_solver.solve(pose(R_DOWN, [0.30, 0.32, 0.15]), ur3.OBSERVE_Q, symmetric=True)
    mp = MotionPlanner(CollisionChecker(model, data, margin=0.01), "rrtconnect")
    first = mp.plan(ur3.OBSERVE_Q, goal.q, seeds=(0,))
    other = mp.plan(ur3.OBSERVE_Q, goal.q, seeds=(3,))
    again = mp.plan(ur3.OBSERVE_Q, goal.q, seeds=(0,))
    assert first.success and other.success and again.success
    assert len(first.path) == len(again.path)
    assert all(np.array_equal(a, b) for a, b in zip(first.path, again.path))
    assert len(first.path) != len(other.path) or any(
        not np.allclose(a, b) for a, b in zip(first.path, other.path))


def test_transfer_planner_stops_at_its_first_solution(ik_solver):
    """The transfer is planned by RRTConnect (first solution, then shortcutting) on the
    grasp motion's checker, not by RRT* refining until its whole check budget is spent."""
    from grare_sim.loop.config import DEFAULT_LOOP, LoopConfig
    from grare_sim.loop.execution import transfer_planner

    model, data, _, _ = primitive_cell(pos=[0.22, -0.08, 0.036], extra=_pillar)
    goal = ik_solver.solve(pose(R_DOWN, [0.30, 0.32, 0.15]), ur3.OBSERVE_Q, symmetric=True)
    checker = CollisionChecker(model, data, margin=0.01)
    grasp_motion = MotionPlanner(checker, "rrtstar", check_budget=12000)
    transfer = transfer_planner(grasp_motion)
    assert DEFAULT_LOOP.transfer_planner == "rrtconnect" and transfer.planner == "rrtconnect"
    assert transfer.checker is checker and transfer.resolution == grasp_motion.resolution
    assert (transfer.seeds, transfer.check_budget) == (DEFAULT_LOOP.transfer_seeds, DEFAULT_LOOP.transfer_check_budget)
    other = transfer_planner(grasp_motion, LoopConfig(transfer_seeds=(3,), transfer_check_budget=500))
    assert (other.planner, other.seeds, other.check_budget) == ("rrtconnect", (3,), 500)
    assert grasp_motion.seeds == (0, 1, 2, 3, 4, 5)  # the grasp motion keeps its six seeds
    assert transfer_planner(transfer) is transfer
    used = {}
    for name, mp in (("rrtstar", grasp_motion), ("transfer", transfer)):
        before = checker.checks
        plan = mp.plan(ur3.OBSERVE_Q, goal.q)
        assert plan.success, (name, plan.reason)
        assert checker.first_invalid(plan.path, 0.005) is None
        used[name] = checker.checks - before
    assert used["rrtstar"] >= 12000  # RRT* spends its budget
    assert used["transfer"] < used["rrtstar"] / 2, used


def test_a_goal_beyond_pi_of_the_start_stays_inside_the_planning_bounds(ik_solver):
    """The bounds are +-pi around the start; a goal outside them used to be unreachable for OMPL
    (RRTConnect spun until the 120 s clock cap)."""
    model, data, _, _ = primitive_cell(pos=[0.22, -0.08, 0.036], extra=_pillar)
    checker = CollisionChecker(model, data, margin=0.01)
    goal = ik_solver.solve(pose(R_DOWN, [0.30, 0.32, 0.15]), ur3.OBSERVE_Q, symmetric=True).q.copy()
    start = ur3.OBSERVE_Q.copy()
    start[5] = goal[5] - np.pi - 0.4  # the last wrist joint turns more than pi
    assert checker.valid(start) and checker.first_invalid([start, goal]) is not None
    mp = MotionPlanner(checker, "rrtconnect", check_budget=20000, seeds=(0,))
    t = __import__("time").perf_counter()
    plan = mp.plan(start, goal)
    assert plan.success, plan.reason
    assert __import__("time").perf_counter() - t < 60
    np.testing.assert_allclose(plan.path[-1], goal)
