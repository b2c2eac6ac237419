"""Analytic ground-truth labels (collision, empty, force-closure mu, object).

The check follows the official GraspNet evaluator (see
``shared/reference/graspnet_eval_protocol.md``) with the real dimensions of the
gripper it is given (a :class:`~grare_sim.robots.spec.GripperSpec`; by default the
default robot's Robotiq 2F-85, :mod:`grare_sim.robots.robotiq_2f85`), and with these
deliberate changes (the names are the gripper's fields):

* Geometry is the gripper's (:mod:`grare_sim.robots.gripper_boxes`): fingers are boxes
  from the TCP (``t + depth * x``) back ``finger_length`` along -x at ``|y|`` in
  (w/2, w/2 + finger_thickness), ``|z| < finger_height / 2``; the palm is a box behind
  them. The candidate's ``heights`` column is ignored (the evaluator also ignores it).
  Widths are clipped to [0, max_width] (the stroke: 85 mm on the 2F-85; the evaluator uses 0.1).
* Collision also covers the approach as the executor runs it
  (:func:`grare_sim.loop.grasp_and_lift`): the jaws are pre-shaped to
  ``w' = min(max_width, w + preshape_margin)`` and the palm box is swept back
  ``pregrasp_offset`` along -x (the straight pre-grasp -> grasp motion). The
  pre-shaped fingers at ``|y|`` in (w'/2, w'/2 + finger_thickness) are
  collision boxes beside the closing fingers at w; their sweep lies behind
  the palm face, inside the swept palm box, which is widened to
  ``w'/2 + finger_thickness`` when that exceeds ``palm_half_y``.
* The approach is guarded: it halts where the gripper first presses on the
  cell (fingertips on the floor) and closes there if that is within
  ``guard_slack`` of the grasp pose. So a grasp whose gripper overlaps a
  static box is moved back along -x by the smallest shift that clears it
  (bisection, ``GUARD_TOL``); up to ``guard_slack`` it is labelled at that
  halted pose (sweep shortened by the shift), beyond it is a collision.
* A cell box between the pre-shaped pads (a finger beyond a bin wall, the
  object inside it) is a collision: no finger touches the wall on the way
  down, so the guard does not halt, and the pads would close on the wall.
* Object geometry is the exact collision mesh, sampled at ``SAMPLE_SPACING``
  (plus its vertices); static cell boxes (table, bin) are tested analytically
  (separating-axis test), not as point slabs.
* Empty / contacts use the pad region between the jaws: x in
  (depth - pad_length, depth), ``|z| < pad_height / 2``, ``|y| <= w/2``.
  ``EMPTY_MIN_POINTS`` is the evaluator's 10 points at 8 mm voxels rescaled
  to the same surface area at our sampling density.
* Contacts: each flat jaw closes along y and stops at the object's outermost
  surface in its pad footprint (sampled face points; mesh vertices are left
  out of contacts). The contact normal is the mean normal of the samples
  within ``TOUCH_TOL`` of that first touch, leaving out faces tilted more
  than ``EDGE_TILT`` from y (a top face beside the touched side). The
  evaluator marches one line through the TCP instead; with 38 mm pads a
  curved object touches where it bulges out within the pad, so an off-centre
  cylinder is judged by its normal at the pad's edge, not at the TCP line.
  The antipodal test is the evaluator's (use_abs_value=True): both contacts
  lie on one line of action along y, and the angle between it and each
  contact normal must be <= arctan(mu). Contacts are taken over all objects
  (the jaw meets whatever is outermost); a grasp whose contact patch
  (within ``PATCH_TOL``) reaches another object than its assigned one fails.
* ``object_id`` is the object with the most samples between the pads; force
  closure is judged on the jaws' first contacts, whichever object they hit.

The surface samples are in :mod:`grare_sim.labels.surface`, the gripper boxes in
:mod:`grare_sim.robots.gripper_boxes`, the cell tests in :mod:`grare_sim.labels.pad_geometry`, the contact test in
:mod:`grare_sim.labels.pad_contacts`; this module runs the point tests and labels.
"""

from __future__ import annotations

import math

import numpy as np

from grare_sim.errors import ConfigError
from grare_sim.labels.pad_contacts import _contacts_mu
from grare_sim.labels.pad_geometry import COLLISION_TOL, _guard_shift, _static_collision
from grare_sim.robots.gripper_boxes import fingers_box, gripper_boxes, jaws_box, pad_region
from grare_sim.robots.spec import GripperSpec, RobotSpec, get_gripper
from grare_sim.labels.surface import SAMPLE_SPACING, _ScenePoints
from grare_sim.types import GraspCandidates, GraspLabels, SceneGeometry

#: Evaluator: fewer than 10 points of an 8 mm voxel grid = empty; same area here.
EMPTY_MIN_POINTS = int(math.ceil(10 * (0.008 / SAMPLE_SPACING) ** 2))

# --------------------------------------------------------------------------
# Point tests
# --------------------------------------------------------------------------
def _local_points(sp: _ScenePoints, cand, chunk, rot_w, t_w):
    """Samples of each (candidate, chunk) pair in that candidate's grasp frame.

    Returns:
        q (P, G, 3) local coordinates [m] (padding rows land far outside).
    """
    return (sp.chunk_pts[chunk] - t_w[cand, None, :]) @ rot_w[cand]


def _in_box(q, lo, hi):
    """(P, G) bool: strictly inside the per-pair axis-aligned box [lo, hi] (P, 3)."""
    m = (q[..., 0] > lo[:, None, 0]) & (q[..., 0] < hi[:, None, 0])
    for i in (1, 2):
        m &= (q[..., i] > lo[:, None, i]) & (q[..., i] < hi[:, None, i])
    return m


def _to_world(cands: GraspCandidates, T_world_cam: np.ndarray):
    """World grasp axes (K, 3, 3) and grasp points (K, 3) [m]; checks orthonormality."""
    T_world_cam = np.asarray(T_world_cam, dtype=np.float64)
    rot_w = T_world_cam[:3, :3] @ cands.rotations
    err = np.abs(np.swapaxes(rot_w, 1, 2) @ rot_w - np.eye(3)).max()
    if err > 1e-4:
        raise ConfigError(f"grasp rotations must be orthonormal (max |R^T R - I| = {err:.2e})")
    t_w = cands.translations @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
    return rot_w, t_w


def _palm_collision(sp: _ScenePoints, rot_w, t_w, palm, skip) -> np.ndarray:
    """(K,) bool: an object sample inside the swept palm box (rows in ``skip`` untested)."""
    k = len(t_w)
    hit_k = np.zeros(k, dtype=bool)
    todo = np.flatnonzero(~skip)
    pc, ph = palm[0][todo], palm[1][todo]
    cand, chunk = sp.pairs_near_boxes(t_w[todo] + (rot_w[todo] @ pc[:, :, None])[..., 0], rot_w[todo], ph)
    if len(cand):
        q = _local_points(sp, cand, chunk, rot_w[todo], t_w[todo])
        tol = COLLISION_TOL
        hit = _in_box(q, pc[cand] - ph[cand] + tol, pc[cand] + ph[cand] - tol).any(axis=1)
        hit_k[todo[cand[hit]]] = True
    return hit_k


def _jaws_enclose_cell(gripper: GripperSpec, rot_w, t_w, widths, depths, static_boxes) -> np.ndarray:
    """(K,) bool: a cell box (a bin wall, its rim) lies between the pre-shaped pads.

    The guarded approach does not halt on it (no finger touches it on the way) and the pads then
    close on the wall, whatever object lies beyond it. Checked at the pose where the gripper
    closes, not in the guard: backing off does not take the wall out of the jaws.
    """
    return _static_collision(rot_w, t_w, {"jaws": jaws_box(gripper, widths, depths)}, static_boxes)


def _closing_region(gripper: GripperSpec, sp: _ScenePoints, rot_w, t_w, widths, depths, boxes):
    """Finger collisions, samples between the pads, and the contact mu.

    Returns:
        finger_hit (K,) bool; counts (K, M) samples of each object in the
        closing region; mu (K,) from :func:`_contacts_mu` (inf where none).
    """
    k, n_obj, tol = len(t_w), len(sp.object_ids), COLLISION_TOL
    finger_hit = np.zeros(k, dtype=bool)
    counts = np.zeros((k, max(n_obj, 1)), dtype=np.int64)
    mu = np.full(k, np.inf)
    # One box enclosing both fingers and the closing region.
    near_c, near_h = fingers_box(gripper, widths, depths)
    cand, chunk = sp.pairs_near_boxes(t_w + (rot_w @ near_c[:, :, None])[..., 0], rot_w, near_h)
    if len(cand) == 0:
        return finger_hit, counts, mu
    q = _local_points(sp, cand, chunk, rot_w, t_w)
    for key in ("finger_pos", "finger_neg", "preshape_pos", "preshape_neg"):
        fc, fh = boxes[key]
        hit = _in_box(q, fc[cand] - fh[cand] + tol, fc[cand] + fh[cand] - tol).any(axis=1)
        finger_hit[cand[hit]] = True
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    dep, wh = depths[cand, None], widths[cand, None] / 2
    foot = pad_region(gripper, x, z, dep)
    # Contact candidates may touch the open jaw faces (within tol); inner ones lie between them.
    pi, gi = np.nonzero(foot & (np.abs(y) <= wh + tol))
    ct, qt = cand[pi], q[pi, gi]
    obj = sp.chunk_obj[chunk[pi], gi]
    inner = np.abs(qt[:, 1]) <= widths[ct] / 2
    counts = np.bincount(ct[inner] * n_obj + obj[inner], minlength=k * n_obj).reshape(k, n_obj)
    assigned = np.where(counts.sum(axis=1) > 0, counts.argmax(axis=1), -1)
    f = sp.chunk_face[chunk[pi], gi]
    n_loc = (sp.chunk_nrm[chunk[pi[f]], gi[f]][:, None, :] @ rot_w[ct[f]])[:, 0, :]
    mu = _contacts_mu(k, ct[f], qt[f], n_loc, obj[f], assigned, widths)
    return finger_hit, counts, mu


# --------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------
def label_grasps(
    cands: GraspCandidates,
    T_world_cam: np.ndarray,
    scene: SceneGeometry,
    *,
    gripper: GripperSpec | RobotSpec | str | None = None,
    spacing: float = SAMPLE_SPACING,
    floor_slack: float | None = None,
) -> GraspLabels:
    """Analytic ground truth of every candidate against the exact scene.

    Args:
        cands: K candidates in the camera frame.
        T_world_cam: (4, 4) camera pose in the world.
        scene: object meshes and static cell boxes, world frame.
        gripper: the gripper (a spec, a robot's, or the name of a registered robot's
            gripper, e.g. ``"2f85"``); None: the default robot's.
        spacing: surface sample spacing [m]. ``EMPTY_MIN_POINTS`` assumes the
            default; other spacings rescale it to the same surface area.
        floor_slack: how far short of the grasp pose a guarded approach that
            halts on the cell still closes [m] (None: the gripper's ``guard_slack``,
            which the executor uses; 0 makes any overlap with the cell a collision).

    Returns:
        GraspLabels with (K,) ``mu`` (smallest of MU_LEVELS in force closure,
        inf for none / collision / empty), ``collision``, ``empty`` and
        ``object_id`` (object with the most samples between the pads, -1 when
        empty).
    """
    g = get_gripper(gripper)
    k = len(cands)
    if k == 0:
        z = np.zeros(0)
        return GraspLabels(z, z.astype(bool), z.astype(bool), z.astype(np.int64))
    rot_w, t_w = _to_world(cands, T_world_cam)
    widths = np.clip(cands.widths, 0.0, g.max_width)
    depths = cands.depths
    # the guarded approach halts on the cell: label each grasp where it would close
    shift = _guard_shift(g, rot_w, t_w, widths, depths, scene.boxes, floor_slack)
    collision = ~np.isfinite(shift)
    shift[collision] = 0.0
    t_w = t_w - shift[:, None] * rot_w[:, :, 0]
    boxes = gripper_boxes(g, widths, depths, g.pregrasp_offset - shift)
    sp = _ScenePoints(scene, spacing)

    collision |= _palm_collision(sp, rot_w, t_w, boxes["palm"], skip=collision)
    collision |= _palm_collision(sp, rot_w, t_w, boxes["camera"], skip=collision)
    finger_hit, counts, mu = _closing_region(g, sp, rot_w, t_w, widths, depths, boxes)
    collision |= finger_hit
    collision |= _jaws_enclose_cell(g, rot_w, t_w, widths, depths, scene.boxes)

    empty = counts.sum(axis=1) < EMPTY_MIN_POINTS * (SAMPLE_SPACING / spacing) ** 2
    object_id = np.full(k, -1, dtype=np.int64)
    if len(sp.object_ids):
        object_id = np.where(empty, -1, sp.object_ids[counts.argmax(axis=1)])
    mu = np.where(collision | empty, np.inf, mu)
    return GraspLabels(mu=mu, collision=collision, empty=empty, object_id=object_id.astype(np.int64))
