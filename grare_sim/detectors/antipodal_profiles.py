"""The ``antipodal`` detector's closing-axis profiles: their bins, the hand measured in bins, the profiles
of each hypothesis and sliding-window minima over them (see :mod:`grare_sim.detectors.antipodal`, step 5)."""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..robots.spec import GripperSpec

#: Closing-axis profile resolution and half range [m] (covers the palm at any offset).
_BIN = 0.0025
_Y_HALF = 0.13
_NBINS = int(round(2 * _Y_HALF / _BIN))
_C0 = _NBINS // 2  # boundary index of the seed (Y = 0)

_OFFSETS = np.arange(-14, 15, 2)  # lateral hand offsets tried, in bins (+-35 mm, 5 mm steps)


def hand_bins(gripper: GripperSpec) -> tuple[int, int, int]:
    """The hand in profile bins: half the stroke, the finger thickness, the palm half-width (17, 4, 20
    on the 2F-85). ConfigError where one is no multiple of the bin or the hand leaves the profiles."""
    out = []
    for what, length in (("half the stroke", gripper.max_width / 2), ("finger_thickness", gripper.finger_thickness),
                         ("palm_half_y", gripper.palm_half_y)):
        n = length / _BIN
        if abs(n - round(n)) > 1e-6:
            raise ConfigError(f"gripper {gripper.name!r}: {what} ({length} m) is no multiple of the antipodal "
                              f"detector's {_BIN} m profile bin")
        out.append(int(round(n)))
    half_open, finger_t, palm_half = out
    if int(_OFFSETS.max()) + max(half_open + finger_t, palm_half + 1) > _C0:
        raise ConfigError(f"gripper {gripper.name!r} is wider than the antipodal detector's profiles "
                          f"(+-{_Y_HALF} m about the seed, hand offsets included)")
    return half_open, finger_t, palm_half


def closing_profiles(X, Y, Z, gripper: GripperSpec) -> tuple[np.ndarray, np.ndarray]:
    """(H, NBINS) smallest approach coordinate per closing-axis bin of each hypothesis (H = M * O), from the
    (M, O, P) grasp-frame coordinates of its points: of those in the finger-height slab, and in the palm-height
    slab of ``gripper``."""
    M, n_or, P = X.shape
    H = M * n_or
    G = gripper
    hf = G.finger_height / 2
    # Bin index + 1 by truncation (values left of the range truncate to <= 0).
    yb = (Y * np.float32(1.0 / _BIN) + np.float32(_C0 + 1)).astype(np.int32)
    sel = np.flatnonzero((yb >= 1) & (yb <= _NBINS) & (np.abs(Z) < G.palm_half_z))
    # the selected points by index (one nonzero, then gathers); their hypothesis is index // P
    xs, zs = X.reshape(-1).take(sel), np.abs(Z.reshape(-1).take(sel))
    hyp = (sel >> (P.bit_length() - 1)) if P and P & (P - 1) == 0 else sel // P  # a shift for a power of 2
    flat = hyp.astype(np.int32) * np.int32(_NBINS) - np.int32(1) + yb.reshape(-1).take(sel)
    prof_f = np.full(H * _NBINS, np.inf, np.float32)
    prof_p = np.full(H * _NBINS, np.inf, np.float32)
    np.minimum.at(prof_p, flat, xs)
    fing = np.flatnonzero(zs < hf)
    np.minimum.at(prof_f, flat.take(fing), xs.take(fing))
    return prof_f.reshape(H, _NBINS), prof_p.reshape(H, _NBINS)


def window_min(a: np.ndarray, widths) -> list[np.ndarray]:
    """Sliding-window minima along axis 1: ``out[w][:, i] = a[:, i:i + w].min(1)``.

    Doubling: minima over windows of 1, 2, 4, ... then two overlapping
    power-of-two windows per requested width (log2(w) passes, not w).
    """
    pw = {1: a}
    p = 1
    while 2 * p <= max(widths):
        m = pw[p]
        pw[2 * p] = np.minimum(m[:, :-p], m[:, p:])
        p *= 2
    out = []
    for w in widths:
        q = 1 << (int(w).bit_length() - 1)
        m = pw[q]
        out.append(m if q == w else np.minimum(m[:, : m.shape[1] - (w - q)], m[:, w - q:]))
    return out
