"""The default robot's names, limits and keyframes as module constants (read from its spec,
:data:`grare_sim.robots.UR3_2F85`), and its assembled MjSpec."""

from __future__ import annotations

from grare_sim.robots import UR3_2F85 as SPEC

UR3_XML = SPEC.arm_xml
GRIPPER_XML = SPEC.gripper_xml
ROBOT_PREFIX = SPEC.prefix
GRIPPER_PREFIX = SPEC.gripper_prefix
ARM_JOINTS = SPEC.arm_joints
ARM_ACTUATORS = SPEC.arm_actuators
GRIPPER_ACTUATOR = SPEC.gripper_actuator
FINGER_JOINTS = SPEC.finger_joints
PAD_GEOMS = SPEC.pad_geoms
TCP_SITE = SPEC.tcp_site
FLANGE_SITE = SPEC.flange_site
CAMERA = SPEC.camera  # camera and a site of the same name and pose
GRIPPER_BODY = SPEC.gripper_body


def robot_geom_mask(model, spec=SPEC):
    """(ngeom,) bool: geoms of the robot (arm, gripper, camera), found by walking up to the base."""
    return spec.robot_geom_mask(model)


def robot_spec(spec=SPEC):
    """MjSpec of the arm with the gripper (and its wrist camera) at the flange."""
    return spec.arm_mjspec()
