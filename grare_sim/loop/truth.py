"""Privileged labels of one observation, computed when first read.

Labelling all of a cycle's candidates costs about 0.25 s (300 candidates) while the records of a
non-privileged order need only the executed candidate's label (about 0.02 s). Each candidate's label
depends on that candidate and the scene alone, so a row labelled alone equals the same row labelled
with all the others (``tests/test_truth.py``). The scene's geometry is taken when the observation is
made, so a label read later still describes the observed state.
"""

from __future__ import annotations

import time

import numpy as np

from grare_sim.types import GraspCandidates, GraspLabels, SceneGeometry


def label_rows(labels: GraspLabels, rows) -> GraspLabels:
    """Rows ``rows`` of ``labels``."""
    return GraspLabels(labels.mu[rows], labels.collision[rows], labels.empty[rows], labels.object_id[rows])


class LazyLabels:
    """Ground truth of ``candidates`` against ``geometry``, labelled on demand and kept.

    Args:
        candidates: the observation's candidates (camera frame).
        T_world_cam: the camera pose of the observation.
        geometry: the scene's exact geometry at the observation.
        gripper: the gripper the labels model.
    """

    def __init__(self, candidates: GraspCandidates, T_world_cam: np.ndarray, geometry: SceneGeometry, gripper):
        self.candidates, self.T_world_cam, self.geometry, self.gripper = candidates, T_world_cam, geometry, gripper
        self._all: GraspLabels | None = None
        self._one: dict[int, GraspLabels] = {}
        self.seconds = 0.0  # time spent labelling so far

    def _label(self, cands: GraspCandidates) -> GraspLabels:
        from grare_sim.labels.labeler import label_grasps

        t = time.perf_counter()
        try:
            return label_grasps(cands, self.T_world_cam, self.geometry, gripper=self.gripper)
        finally:
            self.seconds += time.perf_counter() - t

    def all(self) -> GraspLabels:
        """Every candidate's label (computed once)."""
        if self._all is None:
            self._all = self._label(self.candidates)
        return self._all

    def row(self, slot: int) -> GraspLabels:
        """One candidate's label, as a one-row GraspLabels."""
        slot = int(slot)
        if self._all is not None:
            return label_rows(self._all, [slot])
        if slot not in self._one:
            self._one[slot] = self._label(self.candidates.subset(np.array([slot])))
        return self._one[slot]

    def subset(self, keep: np.ndarray) -> LazyLabels:
        """The same labels for ``candidates.subset(keep)`` (rows computed already are kept)."""
        keep = np.asarray(keep, dtype=np.int64)
        out = LazyLabels(self.candidates.subset(keep), self.T_world_cam, self.geometry, self.gripper)
        if self._all is not None:
            out._all = label_rows(self._all, keep)
        else:
            where = {int(s): i for i, s in enumerate(keep)}
            out._one = {where[s]: lab for s, lab in self._one.items() if s in where}
        return out
