"""Options shared by several ``grare-sim`` subcommands (detector, suite, seed, detector options, masks)."""

from __future__ import annotations

from grare_sim.detectors.common import DEFAULT_DETECTOR
from grare_sim.perception import DEFAULT_MASKS, MASK_PROVIDERS
from grare_sim.sim.suites import DEFAULT_SUITE


def add_common(p, detector=True, suite=DEFAULT_SUITE, seed=True):
    if detector:
        add_detector(p, f"frozen grasp detector: {DEFAULT_DETECTOR} (built in, default), gn, sbg, eg (the paper's, "
                     "with their published weights), cgn (optional) or one registered through the grare_sim.detectors "
                     "entry points")
    if suite is not None:
        p.add_argument("--suite", default=suite, help=f"scene suite from envs/*.toml (default: {suite})")
    if seed:
        p.add_argument("--seed", type=int, default=0, help="base seed of scenes and noise (default: 0)")


def add_detector(p, help: str = f"frozen grasp detector (default: {DEFAULT_DETECTOR})") -> None:
    p.add_argument("--detector", default=DEFAULT_DETECTOR, help=help)


def add_lam(p) -> None:
    from grare_sim.rerank.fusion import DEFAULT_LAM

    p.add_argument("--lam", type=float, default=DEFAULT_LAM, help=f"score-fusion weight lambda (default {DEFAULT_LAM}, "
                   "the paper's)")


def add_detector_kwargs(p) -> None:
    p.add_argument("--detector-kwargs", default=None, metavar="K=V[,K=V]",
                   help="the detector's own options, e.g. checkpoint=PATH (its published weights), threads=1 or "
                   "camera=kinect for gn, sbg, eg; voxel_size=0.004 for antipodal (an unknown one is refused, "
                   "naming the valid ones)")


def add_masks(p) -> None:
    p.add_argument("--masks", choices=MASK_PROVIDERS, default=DEFAULT_MASKS,
                   help=f"GraRe's object masks (default: {DEFAULT_MASKS}): own (the RGB-D segmenter, sees only the "
                   f"observation) or truth (the simulator's segmentation: privileged, an upper bound)")
