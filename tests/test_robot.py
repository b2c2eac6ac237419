"""The UR3 + 2F-85 model: kinematics against the DH chain, servo accuracy, real grasps in physics."""

import mujoco
import numpy as np
import pytest

from conftest import R_DOWN, pose, primitive_cell
from grare_sim.robots import robotiq_2f85 as gspec
from grare_sim.planning.executor import Executor
from grare_sim.sim import robot
from grare_sim.sim.cell import cell_spec
from grare_sim.robots import ur3


def warnings_of(data):
    return sum(w.number for w in data.warning)


def test_cell_compiles_and_steps_without_warnings():
    model = cell_spec().compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(robot.ROBOT_PREFIX + "home").id)
    for _ in range(int(1.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    assert warnings_of(data) == 0
    assert model.key(robot.ROBOT_PREFIX + "observe") is not None
    assert model.site(robot.FLANGE_SITE) is not None


def test_forward_kinematics_matches_dh_chain():
    model = cell_spec().compile()
    data = mujoco.MjData(model)
    qa = [model.joint(j).qposadr[0] for j in robot.ARM_JOINTS]
    sid = model.site(robot.FLANGE_SITE).id
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, 6)
        data.qpos[qa] = q
        mujoco.mj_kinematics(model, data)
        T = ur3.dh_forward(q)
        assert np.linalg.norm(data.site_xpos[sid] - T[:3, 3]) < 1e-3
        assert np.allclose(data.site_xmat[sid].reshape(3, 3), T[:3, :3], atol=1e-6)


def test_masses_and_limits_follow_the_datasheet():
    model = cell_spec().compile()
    arm_mass = sum(model.body_mass[model.body(robot.ROBOT_PREFIX + n).id] for n in
                   ("base", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
                    "wrist_3_link"))
    assert arm_mass == pytest.approx(10.63, abs=0.01)  # ur_description link masses; datasheet: 11 kg
    grip = model.actuator(robot.GRIPPER_ACTUATOR)
    assert gspec.MIN_GRIP_FORCE <= grip.forcerange[1] <= gspec.MAX_GRIP_FORCE
    for j in robot.FINGER_JOINTS:
        assert model.joint(j).range[1] == pytest.approx(gspec.MAX_WIDTH / 2)


def test_observe_pose_looks_down_at_the_grasping_bin():
    model = cell_spec().compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(robot.ROBOT_PREFIX + "observe").id)
    mujoco.mj_forward(model, data)
    cam = model.cam(robot.CAMERA).id
    view = -data.cam_xmat[cam].reshape(3, 3)[:, 2]  # MuJoCo cameras look along -z
    assert view @ np.array([0, 0, -1.0]) > np.cos(np.deg2rad(2))
    centre = data.site_xpos[model.site("grasp_bin").id]
    assert np.linalg.norm(data.cam_xpos[cam][:2] - centre[:2]) < 0.01


def test_servos_hold_a_target_within_one_mrad():
    model, data, _, _ = primitive_cell()
    ex = Executor(model, data)
    target = ur3.OBSERVE_Q + np.array([0.2, -0.1, 0.15, 0.1, -0.2, 0.3])
    res = ex.move_path([target])
    ex.hold(0.5)
    assert np.abs(ex.q - target).max() < 1e-3
    assert res.tracking_error < 0.05


def _grasp_and_lift(model, data, body, ik, grasp_z_offset=0.0, hold=2.0):
    ex = Executor(model, data)
    p = data.xpos[body].copy()
    pre = ik.solve(pose(R_DOWN, p + [0, 0, 0.12]), ex.q, symmetric=True)
    R = ik.fk(pre.q)[:3, :3]
    line = [ik.solve(pose(R, p + [0, 0, z + grasp_z_offset]), pre.q).q for z in np.linspace(0.12, 0, 7)[1:]]
    lift = [ik.solve(pose(R, p + [0, 0, z + grasp_z_offset]), line[-1]).q for z in np.linspace(0, 0.2, 6)[1:]]
    ex.move_path([pre.q])
    ex.move_polyline(line)
    gap = ex.close_gripper()
    ex.move_polyline(lift)
    z_lifted = data.xpos[body][2]
    ex.hold(hold)
    return gap, p[2], z_lifted, data.xpos[body][2]


def test_gripper_closes_lifts_and_holds_a_5cm_box(ik_solver):
    model, data, body, _ = primitive_cell("box", (0.025, 0.025, 0.025))
    gap, z0, z_lift, z_end = _grasp_and_lift(model, data, body, ik_solver)
    assert abs(gap - 0.05) < 0.003
    assert z_lift - z0 > 0.19
    assert abs(z_end - z_lift) < 0.005  # held for 2 s
    assert warnings_of(data) == 0


def test_gripper_holds_a_can_sized_cylinder(ik_solver):
    # YCB 005_tomato_soup_can: 66 mm diameter, 101 mm tall, 349 g (YCB object list)
    r, h = 0.033, 0.0505
    volume = np.pi * r**2 * 2 * h
    model, data, body, _ = primitive_cell("cylinder", (r, h, 0), density=0.349 / volume,
                                          pos=[0.27, 0.0, 0.01 + h + 0.0005])
    gap, z0, z_lift, z_end = _grasp_and_lift(model, data, body, ik_solver, grasp_z_offset=0.02)
    assert abs(gap - 2 * r) < 0.003
    assert z_lift - z0 > 0.19
    assert abs(z_end - z_lift) < 0.005
