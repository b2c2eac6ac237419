"""Force closure from where the 2F-85's flat jaws first touch (``pad`` labels)."""

from __future__ import annotations

import numpy as np

from grare_sim.grasps import MU_LEVELS
from grare_sim.labels.pad_geometry import COLLISION_TOL

#: Samples within this of a jaw's first touch form its contact patch [m].
PATCH_TOL = 0.001
#: Sample normals tilted more than this from the closing axis never carry a
#: pad contact (beyond arctan(1.2) = 50.2 deg they would fail anyway) [rad].
EDGE_TILT = np.deg2rad(60.0)
#: Samples within this of a jaw's extreme give its contact normal [m].
TOUCH_TOL = 0.00025


def _mu_from_angle(angle: np.ndarray) -> np.ndarray:
    """Smallest level in MU_LEVELS with arctan(mu) >= angle [rad]; inf if none."""
    levels = np.asarray(MU_LEVELS)
    ok = np.arctan(levels)[None, :] >= angle[:, None] - 1e-9
    first = np.argmax(ok, axis=1)
    return np.where(ok.any(axis=1), levels[first], np.inf)


def _group_sum(k, c, vals):
    """(K, D) per-candidate sums of (E, D) values."""
    return np.stack([np.bincount(c, vals[:, i], minlength=k) for i in range(vals.shape[1])], axis=1)


def _contact_normal(k, c, n_loc, sets):
    """(K, 3) unit contact normal, oriented along +y.

    The mean of the pad-facing sample normals of the first mask in ``sets``
    that has any. Normals more than EDGE_TILT from the closing axis are left
    out: such a face (a top face next to a side, say) can only meet the pad
    at an edge, where the neighbouring side face decides.

    Args:
        k: number of candidates.
        c: (E,) candidate of each sample; n_loc: (E, 3) local normals.
        sets: (E,) bool masks tried in turn (first touch, then the patch).
    """
    pad_facing = np.abs(n_loc[:, 1]) >= np.cos(EDGE_TILT)
    nor = np.zeros((k, 3))
    for sel in sets:
        m = sel & pad_facing
        add = _group_sum(k, c[m], n_loc[m] * np.sign(n_loc[m, 1:2]))
        todo = np.linalg.norm(nor, axis=1) == 0
        nor[todo] = add[todo]
    return nor / np.maximum(np.linalg.norm(nor, axis=1), 1e-12)[:, None]


def _contacts_mu(k, c, q, n_loc, obj, assigned, widths):
    """Two-point antipodal mu from where the closing jaws first touch.

    Each jaw stops at the object's extreme |y| in its pad footprint; the
    contact normal is the mean pad-facing normal within TOUCH_TOL of that
    extreme (:func:`_contact_normal`). As in the evaluator, both contacts lie
    on one line of action along the closing axis y, and the angle between
    that line and each contact normal (sign ignored) must be <= arctan(mu).

    Args:
        k: number of candidates.
        c: (E,) candidate of each footprint sample; q: (E, 3) local coordinates;
            n_loc: (E, 3) local outward normals; obj: (E,) object index.
        assigned: (K,) object index each candidate is assigned to (-1 none).
        widths: (K,) jaw opening [m].

    Returns:
        (K,) mu; inf where a contact is missing, both jaws meet the same thin
        sliver (< PATCH_TOL apart), or a contact patch (samples within
        PATCH_TOL of the first touch) reaches another object.
    """
    out = np.full(k, np.inf)
    if len(c) == 0:
        return out
    y = q[:, 1]
    ymax = np.full(k, -np.inf)
    ymin = np.full(k, np.inf)
    np.maximum.at(ymax, c, y)
    np.minimum.at(ymin, c, y)
    ok = np.isfinite(ymax) & (ymax - ymin > PATCH_TOL)
    ok &= (ymax <= widths / 2 + COLLISION_TOL) & (ymin >= -widths / 2 - COLLISION_TOL)
    cos_a = np.ones(k)
    for sign, ext in ((1.0, ymax), (-1.0, ymin)):
        depth_in = sign * (ext[c] - y)  # how far inside the first touch [m]
        patch = depth_in <= PATCH_TOL
        normal = _contact_normal(k, c, n_loc, (depth_in <= TOUCH_TOL, patch))
        ok &= np.linalg.norm(normal, axis=1) > 0.5
        ok[c[patch & (obj != assigned[c])]] = False
        cos_a = np.minimum(cos_a, np.abs(normal[:, 1]))
    angle = np.arccos(np.clip(cos_a, 0.0, 1.0))
    out[ok] = _mu_from_angle(angle[ok])
    return out
