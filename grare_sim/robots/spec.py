"""What the loop needs to know about a robot, its gripper and its cell, in one frozen value.

A :class:`RobotSpec` names the model files, the joints, actuators, sites and geoms the loop
drives or watches, the arm's limits and keyframes, the gripper's geometry and how to tell
that the hand holds an object. Bin geometry is not copied here: it is read from named sites
and geoms of the compiled cell (:func:`grare_sim.sim.cell.cell_geometry`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np


@dataclass(frozen=True, kw_only=True)
class GripperSpec:
    """A parallel-jaw gripper's geometry [m], in the grasp frame of :mod:`grare_sim.types`
    (x = approach, y = closing, z = height), measured from the TCP (the fingertip ends' centre).

    The fingers, pads, palm and camera housing are boxes; :mod:`grare_sim.robots.gripper_boxes`
    places them for given widths and depths (the labels, the detectors, the cloud filter and the
    viewer read the gripper from there or from these fields, never from a module of constants).
    """

    name: str  # what ``label_grasps(gripper=...)`` and a detector's ``gripper`` option call it
    max_width: float  # stroke: the widest jaw opening
    # each finger: a box from the TCP back finger_length along -x, finger_thickness beyond the jaw
    # opening along y (pad included), finger_height along z
    finger_length: float
    finger_thickness: float
    finger_height: float
    # the pads: the fingertips' contact faces, ending at the TCP (the closing region)
    pad_length: float
    pad_height: float
    pad_thickness: float  # along y, behind the contact face (within finger_thickness)
    # the palm: a box behind the fingers, palm_length along -x from the palm face
    palm_length: float
    palm_half_y: float
    palm_half_z: float
    # the wrist camera's housing: a box centred camera_back behind the TCP along -x and camera_side
    # along -z (the camera side), half extents camera_half along x, y, z
    camera_back: float
    camera_side: float
    camera_half: tuple[float, float, float]
    pregrasp_offset: float  # stand-off along -approach before the straight approach
    flange_to_tcp: float
    empty_gap: float  # jaws closer than this hold nothing
    preshape_margin: float  # jaw opening beyond the candidate's width during the approach
    guard_slack: float  # a guarded approach halted this close to the grasp pose closes there
    grip_force: float = float("nan")  # N

    def __post_init__(self) -> None:
        object.__setattr__(self, "camera_half", tuple(self.camera_half))  # a list would make the spec unhashable
        skip = ("name", "camera_half", "grip_force")
        values = [(f.name, getattr(self, f.name)) for f in fields(self) if f.name not in skip]
        values += [(f"camera_half[{i}]", h) for i, h in enumerate(self.camera_half)]
        bad = [k for k, v in values if isinstance(v, bool) or not isinstance(v, (int, float))
               or not math.isfinite(v) or v < 0]
        why = f"{', '.join(bad)} must be finite and >= 0" if bad else None
        if why is None and (len(self.camera_half) != 3 or self.max_width <= 0):
            why = "it needs max_width > 0 and three camera_half extents"
        if why is None and self.pad_length > self.finger_length:
            why = "its pads (pad_length) are longer than its fingers (finger_length)"
        if why is not None:
            from grare_sim.errors import ConfigError

            raise ConfigError(f"gripper {self.name!r}: {why}")


@dataclass(frozen=True, kw_only=True)
class RobotSpec:
    """One robot + gripper + cell. Joint, actuator, site and geom names are those of the
    assembled model (prefixes included); tuples hold one entry per arm joint."""

    name: str
    arm_xml: Path
    gripper_xml: Path
    cell_xml: Path
    prefix: str  # the robot's names in the cell start with this
    gripper_prefix: str  # the gripper's names in the robot start with this (after ``prefix``)
    gripper_mount_site: str  # the arm's site the gripper is attached at (arm model's own name)
    cell_mount_site: str  # the cell's site the robot is attached at
    base_body: str  # the robot's root body: every geom below it belongs to the robot
    arm_joints: tuple
    arm_actuators: tuple
    gripper_actuator: str
    finger_joints: tuple
    pad_geoms: tuple  # one per finger: holding means both fingers (any geom of their bodies) touch it
    tcp_site: str
    flange_site: str
    camera: str  # the wrist camera (a site of the same name and pose)
    gripper_body: str
    joint_limits: tuple  # ((lo, hi), ...) rad
    velocity_limits: tuple  # rad/s
    acceleration_limits: tuple  # rad/s^2
    keyframes: tuple  # ((name, (q...)), ...) arm joints [rad]; 'home' and 'observe' are required
    gripper: GripperSpec
    static_bodies: tuple  # the cell's collision bodies (labels, planning, the approach guard)
    grasp_bin_site: str  # box site: the grasping tray's floor (centre at the floor top, half sizes)
    grasp_bin_walls: tuple  # the tray's four flared wall geoms (+x, -x, +y, -y)
    place_bin_site: str  # box site: the placement bin's interior over its floor
    place_bin_walls: tuple  # the placement bin's wall geoms

    def keyframe(self, name: str) -> np.ndarray:
        """Arm joints [rad] of keyframe ``name`` (a fresh array)."""
        for k, q in self.keyframes:
            if k == name:
                return np.array(q)
        from grare_sim.errors import unknown

        raise unknown("keyframe", name, [k for k, _ in self.keyframes])

    @property
    def home_q(self) -> np.ndarray:
        return self.keyframe("home")

    @property
    def observe_q(self) -> np.ndarray:
        return self.keyframe("observe")

    def arm_mjspec(self):
        """MjSpec of the arm with the gripper at its mount site and the keyframes."""
        import mujoco

        arm = mujoco.MjSpec.from_file(str(self.arm_xml))
        gripper = mujoco.MjSpec.from_file(str(self.gripper_xml))
        arm.attach(gripper, prefix=self.gripper_prefix, site=arm.site(self.gripper_mount_site))
        n_fingers = len(self.finger_joints)
        for name, q in self.keyframes:
            key = arm.add_key()
            key.name = name
            key.qpos = list(np.array(q)) + [0.0] * n_fingers
            key.ctrl = list(np.array(q)) + [0.0]
        return arm

    def cell_mjspec(self):
        """MjSpec of the cell with this robot mounted."""
        import mujoco

        cell = mujoco.MjSpec.from_file(str(self.cell_xml))
        cell.attach(self.arm_mjspec(), prefix=self.prefix, site=cell.site(self.cell_mount_site))
        return cell

    def set_ctrl(self, model, data, q_arm, gripper: float | None = None) -> None:
        """Set the arm (and optionally the gripper) position targets."""
        for name, q in zip(self.arm_actuators, q_arm):
            data.ctrl[model.actuator(name).id] = q
        if gripper is not None:
            data.ctrl[model.actuator(self.gripper_actuator).id] = gripper

    def robot_geom_mask(self, model) -> np.ndarray:
        """(ngeom,) bool: geoms of the robot (arm, gripper, camera), found by walking up to the base."""
        root = model.body(self.base_body).id
        mask = np.zeros(model.ngeom, dtype=bool)
        for g in range(model.ngeom):
            b = model.geom_bodyid[g]
            while b not in (0, root):
                b = model.body_parentid[b]
            mask[g] = b == root
        return mask

    def names(self) -> dict:
        """Every model name the spec refers to, by MuJoCo object kind (for checks against a model)."""
        return {
            "joint": (*self.arm_joints, *self.finger_joints),
            "actuator": (*self.arm_actuators, self.gripper_actuator),
            "site": (self.tcp_site, self.flange_site, self.camera, self.grasp_bin_site, self.place_bin_site),
            "camera": (self.camera,),
            "geom": (*self.pad_geoms, *self.grasp_bin_walls, *self.place_bin_walls),
            "body": (self.base_body, self.gripper_body, *self.static_bodies),
        }


_ROBOTS: dict = {}
DEFAULT_ROBOT = "ur3_2f85"  # the paper's robot (grare_sim.robots.ur3_2f85), registered on import


def register_robot(spec: RobotSpec, *, overwrite: bool = False) -> RobotSpec:
    """Add ``spec`` to the registry under ``spec.name``."""
    from grare_sim.errors import ConfigError

    if not isinstance(spec, RobotSpec):
        raise ConfigError(f"register_robot takes a RobotSpec, got {type(spec).__name__}")
    if spec.name in _ROBOTS and not overwrite:
        raise ConfigError(f"robot {spec.name!r} is already registered (pass overwrite=True to replace it)")
    _ROBOTS[spec.name] = spec
    return spec


def robot_names() -> tuple:
    return tuple(_ROBOTS)


def get_robot(name: str | RobotSpec | None = None) -> RobotSpec:
    """The registered spec ``name`` (a spec passes through; None: the default robot)."""
    if isinstance(name, RobotSpec):
        return name
    name = DEFAULT_ROBOT if name is None else name
    if name not in _ROBOTS:
        from grare_sim.errors import unknown

        raise unknown("robot", name, tuple(_ROBOTS))
    return _ROBOTS[name]


def get_gripper(gripper: GripperSpec | RobotSpec | str | None = None) -> GripperSpec:
    """A gripper spec: ``gripper`` itself, a robot's gripper, the gripper of that name on a registered
    robot, or (None) the default robot's gripper."""
    if isinstance(gripper, GripperSpec):
        return gripper
    if gripper is None or isinstance(gripper, RobotSpec):
        return get_robot(gripper).gripper
    found = {repr(r.gripper): r.gripper for r in _ROBOTS.values() if r.gripper.name == gripper}  # nan != nan
    if len(found) != 1:
        from grare_sim.errors import ConfigError, unknown

        if found:
            raise ConfigError(f"registered robots carry different grippers named {gripper!r}: pass the GripperSpec")
        raise unknown("gripper", gripper, sorted({r.gripper.name for r in _ROBOTS.values()}))
    return next(iter(found.values()))
