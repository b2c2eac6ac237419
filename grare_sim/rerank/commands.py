"""``grare-sim dataset`` and ``grare-sim train`` subcommands.

Wiring (``grare_sim/cli.py``, inside ``build_parser`` after ``sub`` is created)::

    from grare_sim.rerank import commands as rerank_commands
    rerank_commands.add_parsers(sub)

Every handler raises :class:`~grare_sim.errors.ConfigError` (one line, with
the valid choices) on bad input; ``cli.main`` prints it.
"""

from __future__ import annotations

import shlex
from pathlib import Path

from grare_sim.detectors.common import DEFAULT_DETECTOR
from grare_sim.errors import ConfigError, unknown
from grare_sim.labels import LABEL_MODES
from grare_sim.perception import MASK_PROVIDERS
from grare_sim.rerank.shards import DEFAULT_LABELS, DEFAULT_MASKS

__all__ = ["add_parsers", "cmd_dataset", "cmd_train", "DEVIATIONS"]

#: Deviations from the paper that every GraRe checkpoint of this package shares (model card).
DEVIATIONS = (
    "Data: simulated MuJoCo bin-picking frames (UR3 wrist D435 model with depth noise) with analytic "
    "force-closure labels, not GraspNet-1Billion captures and evaluator labels.",
    "Object encoder: a trainable Point-MAE-shaped stand-in (no pretrained weights available), so the "
    "parameter count is close to but not the paper's 0.547 M.",
    "mu_worst = 1.6 (the paper names mu_worst without a value).",
)


#: Where the stored object masks came from, as the model card states it.
MASK_NOTES = {
    "own": "Object masks (training and inference) come from grare-sim's geometric RGB-D segmenter prompted "
           "with the projected grasp centre, instead of MobileSAM.",
    "truth": "Object masks in training come from the simulator's segmentation (privileged); inference uses "
             "grare-sim's RGB-D segmenter by default (--masks own), instead of MobileSAM.",
}

#: The training targets' label mode, as the model card states it.
LABEL_NOTES = {
    "pad": "Labels: pad mode (the 2F-85's 38 mm pads, palm and camera housing, pre-shaped approach and guarded "
           "stop on the cell), not the official evaluator's fingertip-line model.",
    "graspnet": "Labels: graspnet mode (the official evaluator's fingertip-line contact, finger box and "
                "force-closure test on the exact meshes).",
}


def _add_dataset(sub):
    d = sub.add_parser("dataset", help="render, detect and label frames of a suite into training shards")
    d.add_argument("--detector", default=DEFAULT_DETECTOR, help=f"frozen grasp detector (default: {DEFAULT_DETECTOR})")
    d.add_argument("--suite", default="train", help="scene suite from envs/*.toml (default: train)")
    d.add_argument("--frames", type=int, required=True, help="frames to generate (scene 1 + f %% N, view f // N)")
    d.add_argument("--out", required=True, help="output directory (shards + manifest.json); reruns resume")
    d.add_argument("--seed", type=int, default=0, help="base seed of scenes and noise (default: 0)")
    d.add_argument("--workers", type=int, default=2, help="worker processes (default: 2)")
    d.add_argument("--max-candidates", type=int, default=None, help="detector candidate budget")
    d.add_argument("--detector-kwargs", default=None, metavar="K=V[,K=V]",
                   help="the detector's own options, e.g. checkpoint=PATH for gn, sbg, eg")
    d.add_argument("--labels", default=DEFAULT_LABELS, help=f"label mode of the training targets: "
                   f"{' | '.join(LABEL_MODES)} (default: {DEFAULT_LABELS}); one per --out directory")
    d.add_argument("--masks", default=DEFAULT_MASKS, choices=MASK_PROVIDERS,
                   help=f"object masks of the stored object context: own (the RGB-D segmenter, as at inference) or "
                   f"truth (the simulator's segmentation) (default: {DEFAULT_MASKS}); one per --out directory")
    d.add_argument("--strict", action="store_true", help="exit with status 1 when any frame failed "
                   "(default: only when no frame could be written)")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.set_defaults(func=cmd_dataset)


def _add_train(sub):
    from grare_sim.rerank.config import GraReConfig

    t = sub.add_parser("train", help="train the GraRe re-ranker on a dataset of shards")
    t.add_argument("--data", required=True, help="dataset directory written by grare-sim dataset")
    t.add_argument("--out", default=None, help="checkpoint path (default: policies/grare-<detector>.pt); "
                   "a model card <out>.md is written next to it")
    t.add_argument("--recipe", default="fast", help="training schedule: fast | paper (default: fast)")
    t.add_argument("--variant", default="full", help=f"model variant: {' | '.join(GraReConfig.VARIANTS)} "
                   "(default: full)")
    t.add_argument("--seed", type=int, default=7, help="initialisation seed (paper: 7, 11, 13; default 7)")
    t.add_argument("--epochs", type=int, default=None, help="override the recipe's maximum epochs")
    t.add_argument("--device", default=None, help="torch device (default: cuda if available, else cpu)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_train)


def add_parsers(subparsers) -> None:
    """Add the ``dataset`` and ``train`` subcommands to an argparse subparsers object."""
    _add_dataset(subparsers)
    _add_train(subparsers)


def cmd_dataset(args) -> int:
    from grare_sim.detectors.base import available_detectors
    from grare_sim.rerank.dataset import generate_dataset
    from grare_sim.sim.suites import load_suite

    if args.detector not in available_detectors():
        raise unknown("detector", args.detector, available_detectors())
    load_suite(args.suite)  # unknown suite -> ConfigError with the choices
    if args.labels not in LABEL_MODES:
        raise unknown("label mode", args.labels, LABEL_MODES)
    if args.frames < 1:
        raise ConfigError(f"--frames must be >= 1, got {args.frames}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    from grare_sim.detectors.base import parse_detector_kwargs

    kw = parse_detector_kwargs(args.detector_kwargs)
    if "max_candidates" in kw:
        raise ConfigError("--detector-kwargs cannot set 'max_candidates': use --max-candidates")
    if args.max_candidates:
        kw["max_candidates"] = args.max_candidates
    summary = generate_dataset(args.detector, args.suite, args.frames, args.out, seed=args.seed,
                               workers=args.workers, detector_kwargs=kw, progress=not args.quiet,
                               labels=args.labels, masks=args.masks)
    if args.quiet:
        print(summary["line"])
    if summary["failed"]:
        print(f"grare-sim: warning: {summary['failed']} of {summary['frames']} frame(s) failed (first: "
              f"{summary['errors'][0]}); rerun the same command to retry them; training uses the shards present")
        if args.strict or summary["written"] + summary["skipped"] == 0:
            return 1
    return 0


def _dataset_commands(manifest: dict, data_dir) -> list[str]:
    out = []
    for r in manifest.get("runs", []):
        cmd = ["grare-sim", "dataset", "--detector", str(manifest.get("detector")), "--suite", str(r["suite"]),
               "--frames", str(r["frames"]), "--seed", str(r["seed"]), "--out", str(data_dir),
               "--labels", str(manifest["labels"]), "--masks", str(manifest["masks"])]
        kw = dict(r.get("detector_kwargs", {}))
        if kw.get("max_candidates"):
            cmd += ["--max-candidates", str(kw.pop("max_candidates"))]
        if kw:
            cmd += ["--detector-kwargs", ",".join(f"{k}={v}" for k, v in sorted(kw.items()))]
        out.append(shlex.join(cmd))
    return out


def cmd_train(args) -> int:
    from grare_sim.paths import POLICIES
    from grare_sim.rerank.card import write_model_card
    from grare_sim.rerank.checkpoint import card_info
    from grare_sim.rerank.config import GraReConfig
    from grare_sim.rerank.shards import ShardDataset
    from grare_sim.rerank.recipes import get_recipe
    from grare_sim.rerank.train import train

    cfg = GraReConfig.variant(args.variant)  # unknown variant -> ConfigError with the choices
    rec = get_recipe(args.recipe)
    if args.epochs is not None and args.epochs < 1:
        raise ConfigError(f"--epochs must be >= 1, got {args.epochs}")
    data = Path(args.data)
    ds = ShardDataset(data, cfg, progress=not args.quiet)  # missing / empty directory -> ConfigError
    out = Path(args.out) if args.out else POLICIES / f"grare-{ds.detector}.pt"
    cmd = ["grare-sim", "train", "--data", str(data), "--out", str(out), "--recipe", rec.name,
           "--variant", args.variant, "--seed", str(args.seed)]
    if args.epochs is not None:
        cmd += ["--epochs", str(args.epochs)]
    train_cmd = shlex.join(cmd)
    command = " && ".join(_dataset_commands(ds.manifest, data) + [train_cmd])
    deviations = list(DEVIATIONS)
    deviations.append(MASK_NOTES[ds.masks])
    deviations.append(LABEL_NOTES[ds.labels])
    if rec.name == "fast":
        deviations.append(f"Recipe fast (sized for {rec.frames} frames): at most "
                          f"{args.epochs or rec.max_epochs} epochs, early-stop patience {rec.patience} "
                          f"(paper: 40 epochs / patience 10), sized for "
                          f"60 min on 2 CPU cores.")
    elif args.epochs is not None:
        deviations.append(f"At most {args.epochs} epochs (recipe {rec.name}: {rec.max_epochs}).")
    import torch

    if (args.device or ("cuda" if torch.cuda.is_available() else "cpu")).startswith("cpu"):
        deviations.append("Trained on the CPU in float32 (the paper's automatic mixed precision runs on CUDA only).")
    summary = train(data, out, cfg=cfg, recipe=rec, seed=args.seed, epochs=args.epochs, progress=not args.quiet,
                    device=args.device, dataset=ds,
                    meta={"variant": args.variant, "command": command, "deviations": deviations})
    card = write_model_card(out.with_suffix(".md"), card_info(out, detector=ds.detector))
    print(f"trained {out}: {summary['epochs_run']} epochs (best {summary['best_epoch']}), validation L_quality "
          f"{summary['best_val_loss']:.4f}, {summary['train_seconds']:.0f} s, {summary['parameters']:,} parameters; "
          f"model card {card}")
    return 0
