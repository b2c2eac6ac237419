"""The robot spec: one frozen value, registered, and in agreement with the compiled model."""

import dataclasses

import numpy as np
import pytest

from grare_sim.errors import ConfigError
from grare_sim.robots import UR3_2F85, get_robot, register_robot, robot_names
from grare_sim.robots import spec as spec_mod
from grare_sim.sim import cell


@pytest.fixture(scope="module")
def model():
    return cell.cell_spec().compile()


def test_the_paper_robot_is_the_registered_default():
    assert robot_names() == ("ur3_2f85",)
    assert get_robot() is UR3_2F85 and get_robot("ur3_2f85") is UR3_2F85 and get_robot(UR3_2F85) is UR3_2F85
    with pytest.raises(ConfigError, match=r"unknown robot 'ur5'; valid choices: ur3_2f85"):
        get_robot("ur5")
    with pytest.raises(ConfigError, match="already registered"):
        register_robot(UR3_2F85)


def test_the_spec_is_frozen_and_hashable():
    with pytest.raises(dataclasses.FrozenInstanceError):
        UR3_2F85.tcp_site = "elsewhere"
    assert hash(UR3_2F85) == hash(dataclasses.replace(UR3_2F85))


def test_every_name_of_the_spec_is_in_the_compiled_model(model):
    lookup = {"joint": model.joint, "actuator": model.actuator, "site": model.site, "camera": model.cam,
              "geom": model.geom, "body": model.body}
    for kind, names in UR3_2F85.names().items():
        for n in names:
            lookup[kind](n)  # KeyError if the model lacks it


def test_limits_keyframes_and_gripper_agree_with_the_model(model):
    s = UR3_2F85
    for name, (lo, hi) in zip(s.arm_joints, s.joint_limits):
        assert model.joint(name).range == pytest.approx([lo, hi], abs=1e-6)
    arm = [model.joint(j).qposadr[0] for j in s.arm_joints]
    for key in ("home", "observe"):
        assert np.array_equal(model.key(s.prefix + key).qpos[arm], s.keyframe(key))
    with pytest.raises(ConfigError, match="unknown keyframe 'rest'; valid choices: home, observe"):
        s.keyframe("rest")
    assert model.actuator(s.gripper_actuator).ctrlrange[1] == pytest.approx(s.gripper.max_width)
    travel = sum(model.joint(j).range[1] for j in s.finger_joints)
    assert travel == pytest.approx(s.gripper.max_width)
    assert len(s.velocity_limits) == len(s.acceleration_limits) == len(s.arm_joints) == 6


def test_bin_geometry_is_read_from_the_cell(model):
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    geo = cell.cell_geometry()
    site = model.site(UR3_2F85.grasp_bin_site).id
    c, h = data.site_xpos[site], model.site_size[site]
    assert geo.grasp_bin == pytest.approx((c[0] - h[0], c[0] + h[0], c[1] - h[1], c[1] + h[1], c[2]))
    # the numbers the loop, labels and scenes were tuned with (formerly a hand copy of cell.xml)
    assert geo.grasp_bin == (0.27 - 0.100, 0.27 + 0.100, -0.120, 0.120, 0.010)
    assert geo.place_bin == (-0.02 - 0.120, -0.02 + 0.120, 0.30 - 0.120, 0.30 + 0.120, 0.010)
    assert (geo.grasp_bin_wall_top, geo.grasp_bin_flare, geo.place_bin_wall_top) == (0.055, 0.045, 0.07)
    assert cell.GRASP_BIN == geo.grasp_bin and cell.GRASP_BIN_TRAY[0] == geo.grasp_bin[0] - 0.045
    with pytest.raises(AttributeError):
        cell.NO_SUCH_BIN


@pytest.fixture()
def flange_robot():
    """A second robot: the UR3 + 2F-85 whose tool point is the flange."""
    other = dataclasses.replace(UR3_2F85, name="ur3_flange", tcp_site=UR3_2F85.flange_site)
    register_robot(other)
    yield other
    del spec_mod._ROBOTS[other.name]


def test_ik_planning_and_execution_take_the_spec(flange_robot, model):
    import mujoco

    from grare_sim.planning.executor import Executor
    from grare_sim.planning.ik import IKSolver
    from grare_sim.planning.motion import CollisionChecker

    default, other = IKSolver(), IKSolver(spec="ur3_flange")
    q = UR3_2F85.observe_q
    tool = default.fk(q)[:3, 3] - other.fk(q)[:3, 3]
    assert np.linalg.norm(tool) == pytest.approx(UR3_2F85.gripper.flange_to_tcp, abs=0.01)
    data = mujoco.MjData(model)
    assert CollisionChecker(model, data, spec=flange_robot).tcp == model.site(UR3_2F85.flange_site).id
    ex = Executor(model, data, spec=flange_robot)
    assert ex.gap() == pytest.approx(flange_robot.gripper.max_width)


@pytest.fixture()
def slow_robot():
    """docs/extending.md's robot example: the UR3 + 2F-85 at half its joint speeds, registered as a new robot."""
    slow = register_robot(dataclasses.replace(
        UR3_2F85, name="ur3_slow", velocity_limits=tuple(v / 2 for v in UR3_2F85.velocity_limits)))
    yield slow
    del spec_mod._ROBOTS[slow.name]


def test_a_registered_robot_drives_the_env_scene_and_loop(slow_robot):
    from grare_sim.gym_env.pick_env import GraRePickEnv
    from grare_sim.sim.scene import _cache_key

    env = GraRePickEnv(suite="smoke", scene_index=1, scene_seed=3, robot="ur3_slow", max_candidates=20)
    try:
        env.reset(seed=0)
        loop = env.loop
        assert loop.scene.robot is slow_robot and loop.spec is slow_robot
        assert np.array_equal(loop.executor._vmax, np.array(UR3_2F85.velocity_limits) / 2)
        # settled apart from the default robot's scenes (another robot may stand in a pile's way)
        scene = loop.scene
        assert _cache_key(scene.recipe, scene.assets, slow_robot) != _cache_key(scene.recipe, scene.assets)
    finally:
        env.close()
    with pytest.raises(ConfigError, match="unknown robot 'ur5'"):
        GraRePickEnv(suite="smoke", robot="ur5")


def test_a_bench_config_names_its_robot():
    from grare_sim.bench.config import BenchConfig

    assert BenchConfig().to_dict()["robot"] == "ur3_2f85"
    assert BenchConfig(robot="ur3_2f85").to_dict() == BenchConfig().to_dict()
    with pytest.raises(ConfigError, match="unknown robot 'ur5'"):
        BenchConfig(suite="smoke", robot="ur5").validate()
