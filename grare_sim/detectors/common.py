"""What the built-in detectors share: the GraspNet candidate conventions and the per-frame seed."""

from __future__ import annotations

import hashlib

import numpy as np

__all__ = ["GRASP_HEIGHT", "DEPTH_MIN", "DEPTH_MAX", "DEFAULT_DETECTOR", "DEFAULT_MAX_CANDIDATES", "depth_hash",
           "frame_rng"]

#: The detector used unless ``--detector`` / ``detector=`` says otherwise: the built-in one, no weights needed.
DEFAULT_DETECTOR = "antipodal"
#: N, the candidate slots a detector fills per frame unless ``--max-candidates`` says otherwise.
DEFAULT_MAX_CANDIDATES = 300

#: GraspNet candidate height (graspnetAPI GraspGroup default) [m].
GRASP_HEIGHT = 0.02
#: GraspNet-1Billion depth range, grid {0.01, 0.02, 0.03, 0.04} m (Fang et al. 2020).
DEPTH_MIN, DEPTH_MAX = 0.01, 0.04


def depth_hash(depth: np.ndarray) -> int:
    """64-bit hash of a depth image's bytes (seeds the per-frame Generator)."""
    buf = np.ascontiguousarray(depth).tobytes()
    return int.from_bytes(hashlib.blake2b(buf, digest_size=8).digest(), "little")


def frame_rng(seed: int, depth: np.ndarray) -> np.random.Generator:
    """The Generator of one frame: ``(seed, hash of the depth bytes)``, so the same frame gives the same draws."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, depth_hash(depth)])
