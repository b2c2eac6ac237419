"""Detector protocol, registry and output checks.

A detector maps one :class:`~grare_sim.types.RGBDFrame` to a
:class:`~grare_sim.types.GraspCandidates` batch in the camera frame
(GraspNet convention, see :mod:`grare_sim.types`)::

    det = make_detector("antipodal", seed=0)
    cands, rejected, seconds = detect_checked(det, frame)

Built-in names: ``antipodal`` (GPG-style sampler, no weights) and ``cgn``
(Contact-GraspNet through the optional ``cgn-pytorch`` package). Third-party
packages add detectors through the ``grare_sim.detectors`` entry point group;
each entry point loads a factory ``(**kwargs) -> Detector``::

    [project.entry-points."grare_sim.detectors"]
    mydet = "mypkg.grasping:MyDetector"
"""

from __future__ import annotations

import importlib.metadata  # noqa: F401  (tests patch importlib.metadata.entry_points through it)
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import CheckpointError, ConfigError, DetectorError, unknown
from ..robots.spec import GripperSpec, RobotSpec, get_gripper
from ..registry import Registry, one_line
from ..types import GraspCandidates, RGBDFrame

#: Entry point group scanned for third-party detector factories.
ENTRY_POINT_GROUP = "grare_sim.detectors"

#: Tolerances of :func:`validate_candidates`.
ORTHONORMAL_TOL = 1e-4  # max |R R^T - I| entry
WIDTH_TOL = 1e-3  # widths in (max_width, max_width + tol] are clipped, beyond rejected [m]
MIN_WIDTH = 1e-3  # m: a narrower grasp closes on nothing (every built-in detector adds a jaw margin)
REACH_LIMIT = 5.0  # m: a grasp point farther from the camera on any axis is outside the cell (the obs box)
JAW_LIMIT = 0.1  # m: |height| or |depth| beyond this is no parallel-jaw grasp (and overflowed the labeller)


@runtime_checkable
class Detector(Protocol):
    """Anything with a ``name`` and a ``detect(frame) -> GraspCandidates``."""

    name: str

    def detect(self, frame: RGBDFrame) -> GraspCandidates:
        """Grasp candidates for one frame, camera frame, any number of rows (0 allowed)."""
        ...


Factory = Callable[..., Detector]

_REGISTRY: dict[str, Factory] = {}


def _registry() -> Registry:
    # a view over the module's _REGISTRY as it is now (tests swap in an isolated copy)
    return Registry("detector", ENTRY_POINT_GROUP, _REGISTRY, error=DetectorError,
                    passthrough=(DetectorError, ConfigError, CheckpointError))


def register(name: str, factory: Factory, *, overwrite: bool = False) -> None:
    """Register ``factory`` (``(**kwargs) -> Detector``, or a lazy ``"module:attr"``) under ``name``.

    Raises:
        ConfigError: ``name`` is taken and ``overwrite`` is False.
    """
    _registry().register(name, factory, overwrite=overwrite)


def available_detectors() -> list[str]:
    """Sorted names of registered and entry-point detectors."""
    return _registry().names()


def make_detector(name: str, **kwargs) -> Detector:
    """Build the detector registered (or discovered) under ``name``.

    Explicit registrations take precedence over entry points of the same name.

    Raises:
        ConfigError: unknown ``name`` (the message lists the known ones), or an option the
            detector does not take (the message lists the ones it does).
        DetectorError: the factory cannot run (e.g. a missing optional extra),
            or it returned something that is not a :class:`Detector`.
    """
    if not isinstance(name, str):  # a list or dict cannot be looked up (unhashable)
        raise unknown("detector", name, available_detectors())
    det = _registry().make(name, **kwargs)
    if not isinstance(det, Detector):
        raise DetectorError(f"factory of detector {name!r} returned {type(det).__name__}, which has no name/detect()")
    return det


def for_robot(name: str, kwargs: dict, robot: RobotSpec | str | None) -> dict:
    """``kwargs`` with the robot's gripper added where detector ``name`` takes a ``gripper`` option
    and none is given: a detector that plans for a gripper plans for the one the robot carries."""
    from ..registry import options
    from ..robots.spec import get_robot

    if "gripper" in kwargs or not isinstance(name, str) or name not in available_detectors():
        return dict(kwargs)
    if "gripper" not in options(_registry().factory(name)):
        return dict(kwargs)
    return {**kwargs, "gripper": get_robot(robot).gripper}


def parse_detector_kwargs(text: str | None) -> dict:
    """A detector's options from the command line: ``key=value[,key=value]``.

    Values read as int, float, ``true`` / ``false`` or ``none`` where they look like one,
    else as strings (paths). ``None`` or an empty text gives ``{}``.

    Raises:
        ConfigError: an item without ``=``, a key that is not a name, or a key given twice.
    """
    out: dict = {}
    for item in (text or "").split(","):
        item = item.strip()
        if not item:
            continue
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key.isidentifier():
            raise ConfigError(f"--detector-kwargs takes key=value items separated by commas "
                              f"(e.g. checkpoint=weights/checkpoint-rs.tar,threads=1), got {item!r}")
        if key in out:
            raise ConfigError(f"--detector-kwargs gives {key!r} twice")
        out[key] = _scalar(value)
    return out


#: Detector options the commands set from their own flags, never through --detector-kwargs.
COMMAND_OPTIONS = {"max_candidates": "--max-candidates", "seed": "--seed"}


def check_detector_kwargs(name: str, kwargs: dict) -> None:
    """One ConfigError line for an option ``--detector-kwargs`` cannot give detector ``name``, listing
    the ones it can (the detector's own, less those set by :data:`COMMAND_OPTIONS`)."""
    from ..registry import options

    for key in kwargs:
        if key in COMMAND_OPTIONS:
            raise ConfigError(f"--detector-kwargs cannot set {key!r}: use {COMMAND_OPTIONS[key]}")
    from ..registry import _signatures

    factory = _registry().factory(name)
    sigs = _signatures(factory)
    # the first __init__ of a class's hierarchy to take no **kwargs decides; a factory that takes any
    # keyword checks its own options when it is built
    if not sigs or any(p.kind == p.VAR_KEYWORD for p in sigs[-1].parameters.values()):
        return
    own = [o for o in options(factory) if o not in COMMAND_OPTIONS]
    for key in kwargs:
        if key not in own:
            valid = f"valid options: {', '.join(own)}" if own else "it takes none"
            raise ConfigError(f"detector {name!r} has no option {key!r} for --detector-kwargs; {valid}")


def _scalar(text: str):
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    if low == "none":
        return None
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def validate_candidates(cands: GraspCandidates, *, gripper: GripperSpec | RobotSpec | str | None = None
                        ) -> tuple[GraspCandidates, dict[str, int]]:
    """Drop unusable rows for ``gripper`` (see :func:`grare_sim.robots.spec.get_gripper`; None: the default
    robot's); return the clean set and counts of rejected rows by reason.

    Each rejected row is counted once, under the first failing check:

    * ``"nonfinite"``: NaN/inf in rotation, translation, width, height, depth
      or score;
    * ``"non_orthonormal"``: ``max |R R^T - I| > 1e-4`` or ``det R < 0``;
    * ``"width_out_of_range"``: width ``< MIN_WIDTH`` (1 mm) or ``> max_width + 1e-3`` (the stroke);
    * ``"geometry_out_of_range"``: a translation component beyond ``REACH_LIMIT``
      (5 m) or a height or depth beyond ``JAW_LIMIT`` (0.1 m) in magnitude.

    Widths up to 1 mm beyond ``max_width`` are clipped, not rejected.
    An empty set is valid. The detector order of the kept rows is preserved.
    """
    max_width = get_gripper(gripper).max_width
    k = len(cands)
    reasons: dict[str, int] = {}
    if k == 0:
        return cands, reasons
    fields = [cands.rotations.reshape(k, 9), cands.translations,
              np.stack([cands.widths, cands.heights, cands.depths, cands.scores], axis=1)]
    finite = np.all(np.isfinite(np.concatenate(fields, axis=1)), axis=1)
    ok = finite.copy()

    rot = np.where(finite[:, None, None], cands.rotations, np.eye(3))
    err = np.abs(np.einsum("kij,klj->kil", rot, rot) - np.eye(3)).max(axis=(1, 2))
    ortho = (err <= ORTHONORMAL_TOL) & (np.linalg.det(rot) > 0)
    bad_rot = ok & ~ortho
    ok &= ortho

    w = np.where(finite, cands.widths, 0.0)
    wide = ok & ((w < MIN_WIDTH) | (w > max_width + WIDTH_TOL))
    ok &= ~wide

    far = ok & ((np.abs(cands.translations).max(axis=1) > REACH_LIMIT) | (np.abs(cands.heights) > JAW_LIMIT)
                | (np.abs(cands.depths) > JAW_LIMIT))
    ok &= ~far

    for key, mask in (("nonfinite", ~finite), ("non_orthonormal", bad_rot), ("width_out_of_range", wide),
                      ("geometry_out_of_range", far)):
        n = int(mask.sum())
        if n:
            reasons[key] = n
    clean = cands.subset(ok)  # a copy, also when every row is kept
    clean.widths = np.clip(clean.widths, 0.0, max_width)
    return clean, reasons


def detect_checked(detector: Detector, frame: RGBDFrame, *, gripper: GripperSpec | RobotSpec | str | None = None
                   ) -> tuple[GraspCandidates, dict[str, int], float]:
    """Run ``detector`` on ``frame``, validate the output for ``gripper``, time the run.

    ``gripper`` None: the detector's own ``gripper`` attribute where that is a
    :class:`~grare_sim.robots.spec.GripperSpec` (the built-in ``antipodal`` and ``cgn``
    detectors have one), else the default robot's.

    Returns:
        (clean candidates, rejected-row counts by reason (see
        :func:`validate_candidates`), wall-clock seconds of ``detect``).

    Raises:
        DetectorError: the detector raised (the original exception is chained)
            or returned something other than :class:`GraspCandidates`.
    """
    name = getattr(detector, "name", type(detector).__name__)
    t0 = time.perf_counter()
    try:
        out = detector.detect(frame)
    except DetectorError:
        raise
    except Exception as exc:
        raise DetectorError(f"detector {name!r} failed on a frame: {one_line(exc)}") from exc
    seconds = time.perf_counter() - t0
    if not isinstance(out, GraspCandidates):
        raise DetectorError(f"detector {name!r} returned {type(out).__name__}, expected GraspCandidates")
    own = getattr(detector, "gripper", None)
    if gripper is None and isinstance(own, GripperSpec):
        gripper = own
    clean, reasons = validate_candidates(out, gripper=gripper)
    return clean, reasons, seconds


# --- built-ins (imported lazily so `import grare_sim.detectors` stays light) --


def _make_antipodal(**kwargs) -> Detector:
    from .antipodal import AntipodalDetector

    return AntipodalDetector(**kwargs)


def _make_cgn(**kwargs) -> Detector:
    from .cgn import make_cgn

    return make_cgn(**kwargs)


def _make_eg(**kwargs) -> Detector:
    from .eg import make_eg

    return make_eg(**kwargs)


def _make_gn(**kwargs) -> Detector:
    from .gn import make_gn

    return make_gn(**kwargs)


def _make_sbg(**kwargs) -> Detector:
    from .sbg import make_sbg

    return make_sbg(**kwargs)


# the class behind each lazy factory, for the options an unknown-option error lists
_make_antipodal.detector_class = "grare_sim.detectors.antipodal:AntipodalDetector"  # type: ignore[attr-defined]
_make_cgn.detector_class = "grare_sim.detectors.cgn:CGNDetector"  # type: ignore[attr-defined]
_make_gn.detector_class = "grare_sim.detectors.gn:GNDetector"  # type: ignore[attr-defined]
_make_sbg.detector_class = "grare_sim.detectors.sbg:SBGDetector"  # type: ignore[attr-defined]
_make_eg.detector_class = "grare_sim.detectors.eg:EGDetector"  # type: ignore[attr-defined]

register("antipodal", _make_antipodal)
register("cgn", _make_cgn)
register("gn", _make_gn)
register("sbg", _make_sbg)
register("eg", _make_eg)


# --- synthetic frames for tests and benchmarks ---------------------------------


def synthetic_tabletop_frame(
    boxes=((0.0, 0.0, 0.06, 0.04, 0.05, 0.3), (0.09, 0.05, 0.05, 0.05, 0.08, -0.5)),
    plane_distance: float = 0.5,
    width: int = 640,
    height: int = 480,
    fx: float = 615.0,
    fy: float = 615.0,
) -> RGBDFrame:
    """A camera looking straight down at a plane with boxes on it, ray-cast exactly.

    The world frame has z up and the plane at z = 0; the camera sits at
    ``(0, 0, plane_distance)`` with OpenCV axes (x right, y down, z along
    world -z). Each box is ``(x, y, size_x, size_y, size_z, yaw)`` in the world
    frame [m, rad], resting on the plane. ``segmentation`` holds the box index
    (-1 for the plane); ``meta["boxes"]`` keeps the box tuples.
    """
    K = np.array([[fx, 0.0, width / 2.0], [0.0, fy, height / 2.0], [0.0, 0.0, 1.0]])
    T_world_cam = np.eye(4)
    T_world_cam[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T_world_cam[:3, 3] = [0.0, 0.0, plane_distance]

    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    rays_cam = np.stack([(u - K[0, 2]) / fx, (v - K[1, 2]) / fy, np.ones_like(u)], axis=-1).reshape(-1, 3)
    rays_w = rays_cam @ T_world_cam[:3, :3].T
    origin = T_world_cam[:3, 3]

    t_best = np.full(len(rays_w), np.inf)
    seg = np.full(len(rays_w), -1, dtype=np.int32)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_plane = -origin[2] / rays_w[:, 2]
    t_best = np.where(t_plane > 0, t_plane, np.inf)
    for i, box in enumerate(boxes):
        bx, by, sx, sy, sz, yaw = box[:6]
        z0 = box[6] if len(box) > 6 else 0.0
        c, s = np.cos(yaw), np.sin(yaw)
        R_wb = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        center = np.array([bx, by, z0 + sz / 2.0])
        o_b = R_wb.T @ (origin - center)
        d_b = rays_w @ R_wb  # rows: R_wb^T d
        half = np.array([sx, sy, sz]) / 2.0
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-half - o_b) / d_b
            t2 = (half - o_b) / d_b
        t_near = np.nanmax(np.minimum(t1, t2), axis=1)
        t_far = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (t_near <= t_far) & (t_near > 0) & (t_near < t_best)
        t_best = np.where(hit, t_near, t_best)
        seg[hit] = i
    depth = np.where(np.isfinite(t_best), t_best * rays_cam[:, 2], 0.0).reshape(height, width)
    rgb = np.full((height, width, 3), 128, dtype=np.uint8)
    rgb[seg.reshape(height, width) >= 0] = (200, 60, 40)
    return RGBDFrame(
        rgb=rgb,
        depth=depth.astype(np.float32),
        intrinsics=K,
        T_world_cam=T_world_cam,
        segmentation=seg.reshape(height, width),
        meta={"boxes": [tuple(b) for b in boxes]},
    )
