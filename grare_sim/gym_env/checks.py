"""Checks of the env's arguments and actions: one project error line, never a rounded or truthy guess."""

from __future__ import annotations

import numpy as np

from grare_sim.errors import ActionError, ConfigError

SEED_MAX = 2**31 - 1  # scene seeds, as bench draws them (scene_seed, --seed)


def whole(name: str, value, lo: int, hi: int, note: str = "") -> int:
    """``value`` as an int in [lo, hi]: a float, bool, string or None is refused, not rounded or read."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise ConfigError(f"{name} must be an integer in {lo}-{hi}{note}, got {value!r}")
    return int(value)


def flag(name: str, value) -> bool:
    """``value`` as a bool: a string such as "no" is not read as True."""
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def check_action(action, n: int) -> np.ndarray:
    """``action`` as float64 scores of ``n`` slots, or one ActionError line (what step() takes)."""
    want = f"an int or float array of shape ({n},) with finite values in [-1, 1]"
    try:
        a = np.asarray(action)
    except Exception as exc:  # ragged nested lists and the like
        raise ActionError(f"action must be {want}; got an unreadable {type(action).__name__} "
                          f"({type(exc).__name__})") from None
    if a.dtype.kind not in "iuf":  # bool, complex, object and strings carry no score
        raise ActionError(f"action must be {want}; got dtype {a.dtype}")
    if a.shape != (n,):
        raise ActionError(f"action must be {want}; got shape {a.shape}")
    scores = a.astype(np.float64)  # float64 keeps every given order (float32 could tie)
    bad = ~np.isfinite(scores)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ActionError(f"action must be {want}; got {int(bad.sum())} non-finite value(s), "
                          f"first {float(scores[i])} at slot {i}")
    out = np.abs(scores) > 1.0
    if out.any():
        i = int(np.flatnonzero(out)[0])
        raise ActionError(f"action must be {want}; got {int(out.sum())} value(s) outside [-1, 1], "
                          f"first {float(scores[i])} at slot {i}")
    return scores
