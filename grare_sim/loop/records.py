"""What one observation and one cycle of the loop leave behind, and the checks on an order's scores."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from grare_sim.errors import OrderError
from grare_sim.loop.truth import label_rows
from grare_sim.types import GraspCandidates, GraspLabels, RGBDFrame

FAILURES = ("ik", "planning", "empty_grasp", "slip", "collision_approach", "physics")
SCORE_QUANTILES = (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0)  # of the order's scores per cycle, for the figures


class Observation:
    """One view of the bin: the frame, the detector's candidates and (privileged) their labels.

    ``labels`` is a GraspLabels given outright, or computed from ``truth`` (a
    :class:`~grare_sim.loop.truth.LazyLabels`) when first read; :meth:`label_row` labels one
    candidate without labelling the others.
    """

    def __init__(self, frame: RGBDFrame, candidates: GraspCandidates, labels: GraspLabels | None,
                 objects_in_bin: list, timings: dict, detector_reasons: dict | None = None, truth=None):
        self.frame, self.candidates = frame, candidates
        self._labels = labels
        self.truth = truth
        self.objects_in_bin = objects_in_bin  # segment labels of the objects seen in the grasping tray
        self.timings = timings
        self.detector_reasons = {} if detector_reasons is None else detector_reasons

    @property
    def labels(self) -> GraspLabels | None:
        """Every candidate's privileged label (None when the loop does not label)."""
        if self._labels is None and self.truth is not None:
            self._labels = self.truth.all()
        return self._labels

    @labels.setter
    def labels(self, value: GraspLabels | None) -> None:
        self._labels, self.truth = value, None

    def labels_for(self, order) -> GraspLabels | None:
        """What ``order.score`` is handed: every label for a privileged order (the oracle), else None
        (reading the labels labels every candidate)."""
        return self.labels if order.privileged else None

    def label_row(self, slot: int) -> GraspLabels | None:
        """Candidate ``slot``'s label as a one-row GraspLabels (None when the loop does not label)."""
        if self._labels is not None:
            return label_rows(self._labels, [slot])
        return self.truth.row(slot) if self.truth is not None else None

    def keep(self, rows: np.ndarray) -> None:
        """Keep candidates ``rows`` only, their labels alike."""
        self.candidates = self.candidates.subset(rows)
        if self._labels is not None:
            self._labels = label_rows(self._labels, rows)
        elif self.truth is not None:
            self.truth = self.truth.subset(rows)


@dataclass
class AttemptRecord:
    """One cycle of the loop (one executed grasp, or none if every candidate failed)."""

    cycle: int
    outcome: str  # 'success', one of FAILURES, 'no_candidate' or 'bin_empty' (nothing tried)
    executed_slot: int = -1  # row of the executed candidate (-1: none)
    rank_detector: int = -1  # its rank under the detector order (0 = first)
    rank_order: int = -1  # its rank under the order being evaluated
    object: int = -1  # object index grasped (-1: none)
    num_candidates: int = 0
    num_filtered: int = 0  # removed by the observed-cloud collision filter
    rejected: dict = field(default_factory=dict)  # detector rows dropped as unusable, counted by reason
    skipped: list = field(default_factory=list)  # (slot, reason) of candidates passed over
    plans: int = 0  # planner queries
    failed_plans: int = 0
    retries: int = 0  # planner re-runs over seeds beyond the first
    gap: float = float("nan")  # jaw gap after closing [m]
    pushed_out: list = field(default_factory=list)  # objects that left the grasping bin unpicked
    timings: dict = field(default_factory=dict)  # s: render, detect, order, filter, ik, plan, execute_wall, execute_sim
    label: dict = field(default_factory=dict)  # privileged labels of the executed candidate
    lost_at: str = ""  # for a slip: 'lift', 'transfer' or 'release' (bounced out of the placement bin)
    # the order's score distribution this cycle (grare_sim.viz.figures): quantiles at SCORE_QUANTILES
    # and the executed candidate's score (None: nothing executed); recorded only, never read by the loop
    scores: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def approach_axis_ok(R_world_grasp: np.ndarray, min_down: float = 0.2) -> bool:
    """Approach must point downward (the camera looks down; grasps from below are unreachable)."""
    return float(R_world_grasp[2, 0]) < -min_down


def check_scores(scores, n: int) -> np.ndarray:
    """``scores`` as a float64 vector of one finite score per candidate, or one OrderError line."""
    try:
        arr = np.asarray(scores)
    except Exception:
        arr = None
    if arr is None or arr.dtype.kind not in "biuf" or arr.shape != (n,):
        what = "not numbers" if arr is None or arr.dtype.kind not in "biuf" else f"shape {arr.shape}"
        raise OrderError(f"an order must give one number per candidate, shape ({n},); got {what}")
    arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        raise OrderError(f"an order gave {int((~np.isfinite(arr)).sum())} non-finite score(s) of {n}; "
                         f"scores must be finite numbers")
    return arr
