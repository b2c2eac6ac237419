"""The paper's robot: a UR3 with a Robotiq 2F-85 and a wrist D435, in the two-bin cell."""

from __future__ import annotations

from grare_sim.paths import ASSETS
from grare_sim.robots import robotiq_2f85 as g
from grare_sim.robots import ur3
from grare_sim.robots.spec import RobotSpec

_R = "ur3/"  # the robot's prefix in the cell
_G = _R + "2f85/"  # the gripper's, inside the robot


def _floats(a) -> tuple:
    return tuple(float(x) for x in a)


UR3_2F85 = RobotSpec(
    name="ur3_2f85",
    arm_xml=ASSETS / "robots" / "ur3" / "ur3.xml",
    gripper_xml=ASSETS / "robots" / "robotiq_2f85" / "2f85.xml",
    cell_xml=ASSETS / "cell" / "cell.xml",
    prefix=_R,
    gripper_prefix="2f85/",
    gripper_mount_site="attachment_site",
    cell_mount_site="robot_mount",
    base_body=_R + "base",
    arm_joints=tuple(_R + n for n in ur3.JOINTS),
    arm_actuators=tuple(_R + n for n in ur3.ACTUATORS),
    gripper_actuator=_G + "fingers",
    finger_joints=(_G + "left_finger_joint", _G + "right_finger_joint"),
    pad_geoms=(_G + "left_pad", _G + "right_pad"),
    tcp_site=_G + "tcp",
    flange_site=_R + "attachment_site",
    camera=_G + "wrist_cam",
    gripper_body=_G + "gripper",
    joint_limits=tuple(_floats(r) for r in ur3.JOINT_LIMITS),
    velocity_limits=_floats(ur3.VELOCITY_LIMITS),
    acceleration_limits=_floats(ur3.ACCELERATION_LIMITS),
    keyframes=(("home", _floats(ur3.HOME_Q)), ("observe", _floats(ur3.OBSERVE_Q))),
    gripper=g.GRIPPER,
    static_bodies=("table", "grasp_bin", "place_bin"),
    grasp_bin_site="grasp_bin",
    grasp_bin_walls=("grasp_bin_wall_px", "grasp_bin_wall_nx", "grasp_bin_wall_py", "grasp_bin_wall_ny"),
    place_bin_site="place_bin",
    place_bin_walls=("place_bin_wall_px", "place_bin_wall_nx", "place_bin_wall_py", "place_bin_wall_ny"),
)
