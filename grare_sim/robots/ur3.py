"""The UR3 arm: datasheet limits, DH chain and the cell's keyframes."""

from __future__ import annotations

import numpy as np

JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
          "wrist_3_joint")
ACTUATORS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")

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
