"""Robot specs: one frozen :class:`RobotSpec` per robot + gripper + cell, registered by name.

The UR3 + Robotiq 2F-85 of the paper is the one built-in robot (``ur3_2f85``, the default). Its
gripper is a :class:`GripperSpec` too (``robotiq_2f85.GRIPPER``); :mod:`grare_sim.robots.gripper_boxes`
turns a gripper spec into boxes in the grasp frame.
"""

from grare_sim.robots.spec import (DEFAULT_ROBOT, GripperSpec, RobotSpec, get_gripper, get_robot, register_robot,
                                   robot_names)
from grare_sim.robots.ur3_2f85 import UR3_2F85

register_robot(UR3_2F85)

__all__ = ["RobotSpec", "GripperSpec", "register_robot", "get_robot", "get_gripper", "robot_names", "UR3_2F85",
           "DEFAULT_ROBOT"]
