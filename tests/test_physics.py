"""Physics options of the cell (issue #14): island sleeping in episodes, awake settling, and the
executor's instability check."""

import mujoco
import numpy as np
import pytest

from conftest import R_DOWN, pose, primitive_cell
from grare_sim.planning.executor import Executor, PhysicsError
from grare_sim.sim import robot
from grare_sim.sim.cell import GRASP_BIN, cell_spec
from grare_sim.robots import ur3

SLEEP = int(mujoco.mjtEnableBit.mjENBL_SLEEP)


def _tree(model, body: int) -> int:
    return int(model.body_treeid[body])


def _asleep(model, data, body: int) -> bool:
    return bool(data.tree_asleep[_tree(model, body)] >= 0)


def test_the_cell_sleeps_still_objects_and_never_the_robot():
    model = cell_spec().compile()
    assert model.opt.enableflags & SLEEP
    arm_tree = _tree(model, model.body(robot.GRIPPER_BODY).id)
    never = {int(mujoco.mjtSleepPolicy.mjSLEEP_NEVER), int(mujoco.mjtSleepPolicy.mjSLEEP_AUTO_NEVER)}
    assert int(model.tree_sleep_policy[arm_tree]) in never  # actuated: MuJoCo keeps it awake
    model, data, body, _ = primitive_cell()
    ex = Executor(model, data)
    ex.hold(0.2)
    assert _asleep(model, data, body)
    assert data.ntree_awake == 1  # the robot, holding its pose


def _leaning_plank(spec):
    # a plank leaning 45 degrees against the +x face of the box (the box's top is at z = 0.06)
    b = spec.worldbody.add_body(name="plank", pos=[0.3185, 0.0, 0.0335], quat=[0.9239, 0.0, -0.3827, 0.0])
    b.add_freejoint()
    b.add_geom(name="plank_collision", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.004, 0.02, 0.03], density=400,
               friction=[0.8, 0.005, 0.0001])


def test_lifting_a_sleeping_support_wakes_what_leans_on_it(ik_solver):
    """The pile sleeps as one island: the gripper touching one object wakes its neighbours,
    so a plank leaning on the lifted box falls instead of hanging in the air."""
    model, data, body, _ = primitive_cell(extra=_leaning_plank)
    plank = model.body("plank").id
    ex = Executor(model, data)
    ex.hold(0.5)
    assert _asleep(model, data, body) and _asleep(model, data, plank)
    top0, pos0 = data.xpos[plank][2], data.xpos[plank].copy()
    p = data.xpos[body].copy()
    pre = ik_solver.solve(pose(R_DOWN, p + [0, 0, 0.12]), ex.q, symmetric=True)
    R = ik_solver.fk(pre.q)[:3, :3]
    line = [ik_solver.solve(pose(R, p + [0, 0, z]), pre.q).q for z in np.linspace(0.12, 0, 7)[1:]]
    lift = [ik_solver.solve(pose(R, p + [0, 0, z]), line[-1]).q for z in np.linspace(0, 0.2, 6)[1:]]
    ex.move_path([pre.q])
    ex.move_polyline(line)
    ex.close_gripper()
    ex.move_polyline(lift)
    ex.hold(0.5)
    assert data.xpos[body][2] - p[2] > 0.19  # the box was lifted
    # and the plank fell: it left where the box held it and rests on the bin alone (flat on the floor, or
    # on the floor and a wall: MuJoCo 4.2 topples it the other way), not hanging asleep in the air
    assert np.linalg.norm(data.xpos[plank] - pos0) > 0.01 and data.xpos[plank][2] < top0 - 0.004
    g = model.geom("plank_collision").id
    corners = data.geom_xpos[g] + (np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T * model.geom_size[g]) \
        @ data.geom_xmat[g].reshape(3, 3).T
    assert abs(corners[:, 2].min() - GRASP_BIN[4]) < 0.002  # its lowest corner on the bin's floor
    assert np.abs(data.qvel[model.jnt_dofadr[model.body_jntadr[plank]]:][:6]).max() < 1e-3
    assert sum(w.number for w in data.warning) == 0


def test_settling_does_not_depend_on_the_sleep_flag(monkeypatch):
    """Settled scenes stay those of SETTLE_VERSION 6: settling runs awake whatever the cell says."""
    from grare_sim.sim import scene as scmod
    from grare_sim.sim.suites import recipe

    r = recipe("smoke", 1, 3)
    asleep = scmod.build_scene(r, use_cache=False)
    spec_of = scmod.scene_spec

    def no_sleep(*args):
        spec = spec_of(*args)
        spec.option.enableflags &= ~SLEEP
        return spec

    monkeypatch.setattr(scmod, "scene_spec", no_sleep)
    awake = scmod.build_scene(r, use_cache=False)
    assert not awake.model.opt.enableflags & SLEEP and asleep.model.opt.enableflags & SLEEP
    assert np.array_equal(awake.qpos0, asleep.qpos0)


@pytest.mark.parametrize("field", ["qpos", "qvel"])
def test_a_state_mujoco_had_to_reset_is_a_physics_error(field, tmp_path, monkeypatch):
    """MuJoCo resets a NaN state itself (counting a warning): the move must still fail."""
    monkeypatch.chdir(tmp_path)  # MuJoCo logs the warning to MUJOCO_LOG.TXT in the working directory
    model, data, body, _ = primitive_cell()
    ex = Executor(model, data)
    getattr(data, field)[model.jnt_dofadr[model.body_jntadr[body]] + 2] = np.nan  # the box's z
    with pytest.raises(PhysicsError):
        ex.move_path([ur3.OBSERVE_Q + 0.05])
