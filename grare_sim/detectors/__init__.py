"""Grasp detectors: a small protocol, a registry and the built-in adapters.

``make_detector(name, **kwargs)`` builds ``antipodal`` (built-in sampler),
``cgn`` (Contact-GraspNet, optional ``cgn-pytorch``) or any detector a
package exposes through the ``grare_sim.detectors`` entry point group.
Adapters are imported only when built, so importing this package is cheap.
"""

from .base import (
    ENTRY_POINT_GROUP,
    Detector,
    available_detectors,
    detect_checked,
    make_detector,
    register,
    synthetic_tabletop_frame,
    validate_candidates,
)

__all__ = [
    "ENTRY_POINT_GROUP",
    "Detector",
    "available_detectors",
    "detect_checked",
    "make_detector",
    "register",
    "synthetic_tabletop_frame",
    "validate_candidates",
]
