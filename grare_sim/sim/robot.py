"""UR3 + Robotiq 2F-85 + wrist D435 assembly and its datasheet limits."""

from __future__ import annotations

import numpy as np

from grare_sim.paths import ASSETS

UR3_XML = ASSETS / "robots" / "ur3" / "ur3.xml"
GRIPPER_XML = ASSETS / "robots" / "robotiq_2f85" / "2f85.xml"

ROBOT_PREFIX = "ur3/"
GRIPPER_PREFIX = "2f85/"

ARM_JOINTS = tuple(
    ROBOT_PREFIX + n
    for n in (
        "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
        "wrist_1_joint", "wrist_2_joint", "wrist_3_joint",
    )
)
ARM_ACTUATORS = tuple(
    ROBOT_PREFIX + n for n in ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
)
GRIPPER_ACTUATOR = ROBOT_PREFIX + GRIPPER_PREFIX + "fingers"
FINGER_JOINTS = (ROBOT_PREFIX + GRIPPER_PREFIX + "left_finger_joint", ROBOT_PREFIX + GRIPPER_PREFIX + "right_finger_joint")
PAD_GEOMS = (ROBOT_PREFIX + GRIPPER_PREFIX + "left_pad", ROBOT_PREFIX + GRIPPER_PREFIX + "right_pad")
TCP_SITE = ROBOT_PREFIX + GRIPPER_PREFIX + "tcp"
FLANGE_SITE = ROBOT_PREFIX + "attachment_site"
CAMERA = ROBOT_PREFIX + GRIPPER_PREFIX + "wrist_cam"  # camera and a site of the same name and pose
GRIPPER_BODY = ROBOT_PREFIX + GRIPPER_PREFIX + "gripper"

# UR3 datasheet: working range +-360 deg on all joints.
JOINT_LIMITS = np.array([[-2 * np.pi, 2 * np.pi]] * 6)
# UR3 datasheet: max speed 180 deg/s (base, shoulder, elbow), 360 deg/s (wrists).
VELOCITY_LIMITS = np.deg2rad([180.0, 180.0, 180.0, 360.0, 360.0, 360.0])
# UR publishes no joint acceleration limit; 3 rad/s^2 is ours (PolyScope's
# default joint acceleration is 80 deg/s^2 = 1.4 rad/s^2; the maximum is higher).
ACCELERATION_LIMITS = np.full(6, 3.0)
# UR3 DH parameters (Universal Robots, "DH parameters for calculations of
# kinematics and dynamics"): d, a, alpha per joint.
UR3_DH = (
    (0.1519, 0.0, np.pi / 2),
    (0.0, -0.24365, 0.0),
    (0.0, -0.21325, 0.0),
    (0.11235, 0.0, np.pi / 2),
    (0.08535, 0.0, -np.pi / 2),
    (0.0819, 0.0, 0.0),
)

# Keyframes (arm joints, rad). home: the upright "candle" pose.
HOME_Q = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])
# observe: wrist camera 0.40 m above the grasping-bin floor, looking straight
# down; solved once with mink (scripts/solve_observe_pose.py) and frozen here.
OBSERVE_Q = np.array([0.551278, -1.38419, -0.918915, -2.409285, 1.570796, -1.019518])


def dh_forward(q: np.ndarray) -> np.ndarray:
    """Flange pose (4, 4) in the robot base frame from the UR3 DH chain."""
    T = np.eye(4)
    for qi, (d, a, alpha) in zip(q, UR3_DH):
        ct, st, ca, sa = np.cos(qi), np.sin(qi), np.cos(alpha), np.sin(alpha)
        T = T @ np.array([
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ])
    return T


def robot_geom_mask(model) -> np.ndarray:
    """(ngeom,) bool: geoms of the robot (arm, gripper, camera), found by walking up to the base."""
    root = model.body(ROBOT_PREFIX + "base").id
    mask = np.zeros(model.ngeom, dtype=bool)
    for g in range(model.ngeom):
        b = model.geom_bodyid[g]
        while b not in (0, root):
            b = model.body_parentid[b]
        mask[g] = b == root
    return mask


def robot_spec():
    """MjSpec of the UR3 with the 2F-85 (and its wrist camera) at the flange."""
    import mujoco

    arm = mujoco.MjSpec.from_file(str(UR3_XML))
    gripper = mujoco.MjSpec.from_file(str(GRIPPER_XML))
    arm.attach(gripper, prefix=GRIPPER_PREFIX, site=arm.site("attachment_site"))
    for name, q in (("home", HOME_Q), ("observe", OBSERVE_Q)):
        key = arm.add_key()
        key.name = name
        key.qpos = list(q) + [0.0, 0.0]
        key.ctrl = list(q) + [0.0]
    return arm
