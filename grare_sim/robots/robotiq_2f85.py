"""Robotiq 2F-85 dimensions: the values the MJCF model mirrors and :data:`GRIPPER` carries.

All lengths in metres, in the grasp frame of :mod:`grare_sim.types`
(x = approach, y = closing, z = height), measured from the TCP, which is the
centre of the fingertip ends (the grasp frame's ``t + depth * x``). The labels,
detectors, cloud filter and viewer read them from a :class:`~grare_sim.robots.spec.GripperSpec`
(the default robot's is :data:`GRIPPER`), never from here.
"""

from grare_sim.robots.spec import GripperSpec

# Robotiq 2F-85 datasheet: stroke 85 mm, grip force 20-235 N, closing speed
# 20-150 mm/s, mass 0.925 kg.
MAX_WIDTH = 0.085
MIN_GRIP_FORCE = 20.0
MAX_GRIP_FORCE = 235.0
GRIP_FORCE = 100.0  # measured best hold in ../shared/reference/mujoco_grasping.md
MIN_SPEED = 0.020
MAX_SPEED = 0.150
GRIPPER_MASS = 0.925

# Fingertip pads (2F-85 datasheet fingertip: 22 mm wide; pad length ~38 mm).
PAD_LENGTH = 0.038  # along approach, ending at the TCP
PAD_HEIGHT = 0.022  # along z
PAD_THICKNESS = 0.006  # along y, behind the contact face
# Finger (pad + link) extends back from the TCP to the palm face.
FINGER_LENGTH = 0.060
FINGER_THICKNESS = 0.010  # along y, outside the jaw opening
FINGER_HEIGHT = 0.022
# Palm / body: a box behind the fingers.
PALM_LENGTH = 0.090  # along approach, from the palm face back to the coupling
PALM_HALF_Y = 0.050
PALM_HALF_Z = 0.035
# Flange-to-TCP distance along the tool axis (coupling 10 mm + body + fingers).
COUPLING_LENGTH = 0.010
FLANGE_TO_TCP = COUPLING_LENGTH + PALM_LENGTH + FINGER_LENGTH  # 0.160 m
# D435 housing beside the palm (assets/robots/robotiq_2f85/2f85.xml), in the grasp frame:
# centred CAMERA_BACK behind the TCP along -x and CAMERA_SIDE along -z (the camera side).
CAMERA_BACK = FLANGE_TO_TCP - 0.045
CAMERA_SIDE = 0.0555
CAMERA_HALF = (0.0135, 0.046, 0.0135)  # along x, y, z
# Pre-grasp stand-off along -approach before the straight approach.
PREGRASP_OFFSET = 0.10
# Jaws closer than this after closing hold nothing [m].
EMPTY_GAP = 0.002
# The executor's margins, which the labels assume too (ours): jaw opening beyond the candidate's width
# during the approach, and how far short of the grasp pose a guarded approach may halt and still close.
PRESHAPE_MARGIN = 0.01
GUARD_SLACK = 0.015

#: The 2F-85 as a gripper spec (the default robot's gripper).
GRIPPER = GripperSpec(
    name="2f85", max_width=MAX_WIDTH,
    finger_length=FINGER_LENGTH, finger_thickness=FINGER_THICKNESS, finger_height=FINGER_HEIGHT,
    pad_length=PAD_LENGTH, pad_height=PAD_HEIGHT, pad_thickness=PAD_THICKNESS,
    palm_length=PALM_LENGTH, palm_half_y=PALM_HALF_Y, palm_half_z=PALM_HALF_Z,
    camera_back=CAMERA_BACK, camera_side=CAMERA_SIDE, camera_half=CAMERA_HALF,
    pregrasp_offset=PREGRASP_OFFSET, flange_to_tcp=FLANGE_TO_TCP, empty_gap=EMPTY_GAP,
    preshape_margin=PRESHAPE_MARGIN, guard_slack=GUARD_SLACK, grip_force=GRIP_FORCE,
)
