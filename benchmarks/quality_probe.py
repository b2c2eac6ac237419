"""What a GraRe checkpoint's predicted quality follows, frame by frame.

For each checkpoint, over the first ``--frames`` evaluation frames of a suite
(the same frames ``grare-sim eval`` uses), prints the mean per-frame Spearman
rank correlation of the predicted quality with the true target
g = tau - mu_bar, with "no collision" (the collision label negated) and with
the detector confidence, plus the spread (std) of the predictions. Used to
explain the random-labels ablation: a nearly constant prediction still gives
an order after the within-set z-score.

Usage::

    python benchmarks/quality_probe.py policies/grare-antipodal.pt \
        policies/ablations/grare-antipodal-random_labels.pt --suite test-novel --frames 12
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import grare_sim  # noqa: E402,F401  (sets MUJOCO_GL before mujoco loads)


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.stats import spearmanr

    if len(a) < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    return float(spearmanr(a, b)[0])


def main(argv=None) -> int:
    from grare_sim.detectors.base import make_detector
    from grare_sim.labelled_frames import FrameSource, frame_slots
    from grare_sim.rerank.checkpoint import load_checkpoint
    from grare_sim.rerank.loss import quality_targets
    from grare_sim.rerank.predict import predict_quality

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--detector", default="antipodal")
    ap.add_argument("--suite", default="test-novel")
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    models = [(p, *load_checkpoint(p)) for p in args.checkpoints]
    src = FrameSource(args.suite, args.seed, make_detector(args.detector))
    slots = sorted(frame_slots(src.suite.num_scenes, args.frames))
    rows = {p: [] for p, _, _ in models}
    for index, view in slots:
        lf = src.get(index, view)
        if len(lf.candidates) < 3:
            continue
        for p, model, cfg in models:
            g = quality_targets(lf.labels.mu, cfg.replace(target="continuous")).numpy()
            q = predict_quality(model, cfg, lf.frame, lf.candidates)
            rows[p].append([spearman(q, g), spearman(q, -lf.labels.collision.astype(float)),
                            spearman(q, lf.candidates.scores), float(np.std(q))])
    src.close()
    print(f"{args.suite}, {len(slots)} frames, detector {args.detector}: mean per-frame Spearman of the "
          f"predicted quality with")
    print(f"{'checkpoint':<56}{'true g':>8}{'no coll.':>9}{'conf.':>8}{'std(q)':>9}")
    for p, r in rows.items():
        m = np.nanmean(np.array(r, dtype=float), axis=0)
        print(f"{p:<56}{m[0]:8.3f}{m[1]:9.3f}{m[2]:8.3f}{m[3]:9.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
