"""What the recorder draws, as plain arrays: MuJoCo visual geoms as triangle meshes, gripper
outlines of grasp candidates, and score colours."""

from __future__ import annotations

import numpy as np

from grare_sim.robots.spec import GripperSpec, RobotSpec, get_gripper

VISUAL_GROUP = 2  # MuJoCo geom group of every visual geom in our MJCF (collision geoms are group 3)
APPROACH_TAIL = 0.02  # m of approach axis drawn behind the palm line, to show direction


def _primitive(model, g: int):
    """Trimesh of geom ``g`` in its own frame, or None for a plane (nothing to draw)."""
    import mujoco
    import trimesh

    t, size = int(model.geom_type[g]), model.geom_size[g]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_BOX:
        return trimesh.creation.box(extents=2.0 * size[:3])
    if t == G.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2.0 * size[1], sections=32)
    if t == G.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2.0 * size[1], radius=size[0], count=[24, 12])
    if t == G.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    if t == G.mjGEOM_ELLIPSOID:
        m = trimesh.creation.icosphere(subdivisions=2)
        m.apply_scale(size[:3])
        return m
    if t == G.mjGEOM_MESH:
        i = int(model.geom_dataid[g])
        v0, nv = int(model.mesh_vertadr[i]), int(model.mesh_vertnum[i])
        f0, nf = int(model.mesh_faceadr[i]), int(model.mesh_facenum[i])
        return trimesh.Trimesh(model.mesh_vert[v0:v0 + nv].copy(), model.mesh_face[f0:f0 + nf].copy(), process=False)
    return None


def geom_rgba(model, g: int) -> np.ndarray:
    """(4,) uint8 colour of geom ``g``: its material's, else its own rgba."""
    m = int(model.geom_matid[g])
    rgba = model.mat_rgba[m] if m >= 0 else model.geom_rgba[g]
    return (np.clip(rgba, 0.0, 1.0) * 255).astype(np.uint8)


def geom_pose(model, g: int) -> np.ndarray:
    """(4, 4) pose of geom ``g`` in its body's frame."""
    import mujoco

    T = np.eye(4)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, model.geom_quat[g])
    T[:3, :3] = R.reshape(3, 3)
    T[:3, 3] = model.geom_pos[g]
    return T


def body_visual_mesh(model, body: int, T_extra: np.ndarray | None = None) -> dict | None:
    """The visual geoms of ``body`` merged into one coloured mesh in the body frame.

    Faces are unshared (three vertices each) so boxes and cylinder caps shade
    flat, as MuJoCo draws them.

    Args:
        model: MjModel.
        body: body id.
        T_extra: optional (4, 4) applied after the geom poses (e.g. the body's
            world pose, to bake static geometry into world coordinates).

    Returns:
        {'positions' (V, 3) float32, 'triangles' (F, 3) uint32, 'normals'
        (V, 3) float32, 'colors' (V, 4) uint8}, or None when the body has no
        visual geom.
    """
    parts = []
    for g in np.flatnonzero((model.geom_bodyid == body) & (model.geom_group == VISUAL_GROUP)):
        mesh = _primitive(model, int(g))
        if mesh is None or (model.geom_rgba[g][3] == 0 and int(model.geom_matid[g]) < 0):  # invisible
            continue
        T = geom_pose(model, int(g)) if T_extra is None else T_extra @ geom_pose(model, int(g))
        tri = mesh.vertices[mesh.faces] @ T[:3, :3].T + T[:3, 3]  # (F, 3, 3), faces unshared
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        colors = np.tile(geom_rgba(model, int(g)), (tri.size // 3, 1))
        parts.append((tri.reshape(-1, 3), np.repeat(n, 3, axis=0), colors))
    if not parts:
        return None
    pos = np.concatenate([p[0] for p in parts]).astype(np.float32)
    return {"positions": pos, "triangles": np.arange(len(pos), dtype=np.uint32).reshape(-1, 3),
            "normals": np.concatenate([p[1] for p in parts]).astype(np.float32),
            "colors": np.concatenate([p[2] for p in parts]).astype(np.uint8)}


def score_colors(scores: np.ndarray) -> np.ndarray:
    """(K, 4) uint8 red -> yellow -> green colours of min-max normalised ``scores``."""
    s = np.asarray(scores, dtype=np.float64)
    span = np.ptp(s) if len(s) else 0.0
    u = (s - s.min()) / span if span > 0 else np.ones_like(s)
    rgb = np.stack([np.minimum(1.0, 2.0 * (1.0 - u)), np.minimum(1.0, 2.0 * u), np.zeros_like(u)], axis=1)
    return np.concatenate([(rgb * 255).astype(np.uint8), np.full((len(s), 1), 255, np.uint8)], axis=1)


def gripper_outlines(cands, T_world_cam: np.ndarray, idx=None, *,
                     gripper: GripperSpec | RobotSpec | str | None = None) -> np.ndarray:
    """Gripper outlines of candidates in the world frame.

    Each grasp is one 7-point strip: approach tail -> palm centre -> left
    finger base -> left fingertip -> back to the left base -> right base ->
    right fingertip (retracing one finger keeps it a single strip, so one
    colour per grasp). The fingertips lie at the TCP ``t + depth * x`` ±
    width/2 along y; the palm line is the gripper's ``finger_length`` behind them.

    Args:
        cands: GraspCandidates in the camera frame.
        T_world_cam: (4, 4) camera pose.
        idx: rows to draw (default all).
        gripper: the gripper drawn (see :func:`grare_sim.robots.spec.get_gripper`; None: the default robot's).

    Returns:
        (N, 7, 3) float32 strips.
    """
    idx = np.arange(len(cands)) if idx is None else np.asarray(idx, dtype=np.int64)
    R = cands.rotations[idx]
    x, y = R[:, :, 0], R[:, :, 1]
    tcp = cands.tcp_positions()[idx]
    half = 0.5 * cands.widths[idx, None] * y
    base = tcp - get_gripper(gripper).finger_length * x
    tail = base - APPROACH_TAIL * x
    pts = np.stack([tail, base, base + half, tcp + half, base + half, base - half, tcp - half], axis=1)
    pts = pts @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
    return pts.astype(np.float32)
