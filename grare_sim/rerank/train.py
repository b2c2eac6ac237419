"""GraRe training (paper Sec. "Training Objective", Table ``optimization_hparams``).

Optimisation (both recipes): AdamW, lr 2e-4, weight decay 1e-4, gradient
clipping 1.0, ReduceLROnPlateau on the validation loss (patience 4, factor
0.7, min lr 1e-5), early stopping on the scene-level validation
L_quality (the paper's selection metric), the best checkpoint by validation
L_quality written to ``out_path``, initialisation seeds 7 / 11 / 13, automatic
mixed precision on CUDA only (``torch.autocast`` float16 + ``GradScaler``).

A batch is several whole frames joined by
:func:`~grare_sim.rerank.batching.collate_features` (so that object indices
stay right), filled until it holds >= ``batch_candidates`` (2048, paper)
candidates; frames are shuffled every epoch. Features are rebuilt from the
stored :class:`~grare_sim.rerank.inputs.FrameInputs` on the fly (cached in
RAM up to ``cache_mb``).

Recipes (:data:`~grare_sim.rerank.recipes.RECIPES`):

* ``paper``: 40 epochs max, early-stop patience 10, batch 2048 candidates.
* ``fast``: the shipped checkpoints; dataset generation plus training fit in
  60 minutes on 2 CPU cores (figures in :data:`~grare_sim.rerank.recipes.RECIPES`; see
  ``policies/grare-<detector>.md`` for the measured run). Same optimiser and
  batch, fewer frames / epochs and a shorter early-stop patience.

Resumable: after every epoch the whole training state (weights, optimiser,
scheduler, early-stopping counters, history, every random generator) goes
atomically to ``<out>.resume.pt``; a killed run started again with the same
command continues from its last finished epoch and ends with the same weights
as an uninterrupted run; the file is removed when training ends. A resume
file of other settings (data, config, recipe, seed) is refused in one line.

Random-labels ablation (``cfg.permute_targets``): the training set's mu are
permuted once (:func:`~grare_sim.rerank.loss.permute_targets` with the
seed); the auxiliary labels and the validation set stay as they are.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from grare_sim.errors import ConfigError
from grare_sim.rerank.batching import make_batches
from grare_sim.rerank.config import GraReConfig
from grare_sim.rerank.recipes import TrainRecipe, get_recipe
from grare_sim.rerank.trainer import _Run

__all__ = ["train"]

@dataclass
class _Track:
    """Early-stopping state: the epochs so far, the best validation L_quality, its epoch and total, epochs since."""

    history: list = field(default_factory=list)
    best: float = math.inf
    epoch: int = 0
    total: float = math.inf
    bad: int = 0

    def update(self, row: dict) -> bool:
        """Add an epoch's row; True when it is the new best."""
        self.history.append(row)
        if row["val_quality"] < self.best:
            self.best, self.epoch, self.total, self.bad = row["val_quality"], row["epoch"], row["val_total"], 0
            return True
        self.bad += 1
        return False

    def saved(self) -> dict:
        return {"history": self.history, "best": self.best, "best_epoch": self.epoch, "best_total": self.total,
                "bad": self.bad}


def _check_dataset(ds, data_dir, cfg: GraReConfig) -> None:
    if not ds.train_idx or not ds.val_idx:
        raise ConfigError(f"dataset {data_dir} has {len(ds.scenes)} scene(s); the scene-level validation split "
                          f"needs at least 2 scenes")
    if ds.candidates(ds.train_idx) == 0 or ds.candidates(ds.val_idx) == 0:
        raise ConfigError(f"dataset {data_dir} has no candidates on the train or the validation side")
    max_class = max(int(ds.frames[i].object_class.max(initial=-1)) for i in range(len(ds)))
    if cfg.aux_losses and max_class >= cfg.n_object_classes:
        raise ConfigError(f"dataset {data_dir} has object class {max_class}, but n_object_classes="
                          f"{cfg.n_object_classes}; raise n_object_classes")


def _random_labels(ds, cfg: GraReConfig, seed: int):
    """Random Labels: one permutation of the training mu over the whole training set (None otherwise)."""
    if not cfg.permute_targets:
        return None
    from grare_sim.rerank.loss import permute_targets

    lens = [len(ds.frames[i]) for i in ds.train_idx]
    perm = permute_targets(np.concatenate([ds.frames[i].mu for i in ds.train_idx]), seed)
    return dict(zip(ds.train_idx, np.split(perm, np.cumsum(lens)[:-1])))


def train(data_dir, out_path, cfg: GraReConfig | None = None, recipe="fast", seed: int = 7,
          epochs: int | None = None, progress: bool = True, *, device: str | None = None,
          meta: dict | None = None, cache_mb: float = 1024.0, dataset=None) -> dict:
    """Train GraRe on the shards in ``data_dir``; the best checkpoint goes to ``out_path``.

    Args:
        cfg: model config (default: ``GraReConfig()`` = the full model).
        recipe: ``"fast"``, ``"paper"`` or a :class:`TrainRecipe`.
        seed: initialisation seed (paper: 7, 11, 13); also shuffling and the random-labels permutation.
        epochs: overrides the recipe's max_epochs.
        device: default ``cuda`` where available, else ``cpu``.
        meta: extra JSON-safe entries stored in the checkpoint's meta (e.g. variant, command).
        cache_mb: RAM budget for rebuilt feature dicts.
        dataset: an already loaded :class:`~grare_sim.rerank.shards.ShardDataset` (else loaded here).

    Returns:
        summary dict: epochs_run, best_epoch, best_val_loss (validation L_quality of the saved
        checkpoint), best_val_total, train_seconds, seconds_per_epoch, parameters, stopped_early,
        history (per-epoch dicts), device, recipe, seed, the dataset summary and out_path.
    """
    import torch
    from tqdm import tqdm

    from grare_sim.rerank.checkpoint import save_checkpoint
    from grare_sim.rerank.model import count_parameters
    from grare_sim.rerank.shards import ShardDataset

    rec = get_recipe(recipe)
    if epochs is not None:
        if int(epochs) < 1:
            raise ConfigError(f"--epochs must be >= 1, got {epochs}")
        rec = replace(rec, max_epochs=int(epochs))
    cfg = cfg or GraReConfig()
    seed = int(seed)
    ds = dataset if dataset is not None else ShardDataset(data_dir, cfg, progress=progress)
    _check_dataset(ds, data_dir, cfg)
    dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    torch.manual_seed(seed)
    np.random.seed(seed)
    rng = np.random.default_rng(seed)
    run = _Run(ds, cfg, rec, dev, cache_mb, _random_labels(ds, cfg, seed), out_path)
    n_params = count_parameters(run.model)
    meta_base = {"recipe": asdict(rec), "seed": seed, "data_dir": str(data_dir), "dataset": ds.summary(),
                 "device": str(dev), "parameters": n_params, "environment": _environment(), **(meta or {})}
    stopped_early = False
    t0 = time.perf_counter()
    resume_path = resume_file(out_path)
    identity = {"recipe": asdict(rec), "seed": seed, "config": asdict(cfg), "dataset": ds.summary(),
                "device": dev.type}
    track, done_seconds, start = _resume(resume_path, identity, run, rng, progress)
    epoch_bar = tqdm(range(start, rec.max_epochs + 1), desc="train", unit="epoch", disable=not progress,
                     dynamic_ncols=True, initial=start - 1, total=rec.max_epochs)
    for epoch in epoch_bar:
        if start > 1 and epoch == start and track.bad >= rec.patience and epoch - 1 >= rec.min_epochs:
            break  # killed between the last epoch's resume file and the end of training
        te = time.perf_counter()
        batches = make_batches(run.sizes, rec.batch_candidates, rng.permutation(ds.train_idx))
        bbar = tqdm(batches, desc=f"epoch {epoch}", unit="batch", leave=False, disable=not progress,
                    dynamic_ncols=True)
        tsum, tq, tn, skipped = run.epoch(batches, bbar)
        bbar.close()
        if tn == 0:
            raise ConfigError(f"epoch {epoch}: every training batch gave a non-finite loss; check the dataset")
        val = run.evaluate()
        vq = val["quality"]
        lr = run.opt.param_groups[0]["lr"]
        run.sched.step(vq)
        row = {"epoch": epoch, "train_loss": tsum / tn, "train_quality": tq / tn, "val_quality": vq,
               "val_total": val["total"], "lr": lr, "seconds": time.perf_counter() - te, "skipped_batches": skipped}
        improved = track.update(row)
        if improved:
            save_checkpoint(out_path, run.model, {**meta_base, "epoch": epoch, "best_val_loss": vq,
                                                  "best_val_total": val["total"], "history": track.history})
        epoch_bar.set_postfix(train=f"{row['train_loss']:.4f}", val=f"{vq:.4f}", best=f"{track.best:.4f}",
                              lr=f"{lr:.1e}", refresh=False)
        if progress:
            tqdm.write(f"epoch {epoch}/{rec.max_epochs}: train {row['train_loss']:.4f} (quality "
                       f"{row['train_quality']:.4f}), val quality {vq:.4f} total {val['total']:.4f}, lr {lr:.1e}, "
                       f"{row['seconds']:.1f} s{'  *best' if improved else ''}")
        _write_resume(resume_path, {
            "identity": identity, "epoch": epoch, **run.state(), **track.saved(),
            "rng": rng.bit_generator.state, "np_global": np.random.get_state(), "torch_rng": torch.get_rng_state(),
            "seconds": done_seconds + time.perf_counter() - t0})
        if _AFTER_EPOCH is not None:
            _AFTER_EPOCH(epoch)
        if track.bad >= rec.patience and epoch >= rec.min_epochs:
            stopped_early = epoch < rec.max_epochs
            break
    epoch_bar.close()
    seconds = done_seconds + time.perf_counter() - t0
    stopped_early = stopped_early or (len(track.history) < rec.max_epochs and track.bad >= rec.patience)
    return _finish(track, out_path, data_dir, meta_base, seconds, stopped_early, rec, seed, dev, n_params, ds,
                   resume_path)


def _resume(resume_path: Path, identity: dict, run: _Run, rng, progress: bool) -> tuple:
    """(track, seconds already trained, first epoch to run): from the resume file of these settings, else new."""
    state = _read_resume(resume_path, identity)
    if state is None:
        return _Track(), 0.0, 1
    import torch

    run.load(state)
    track = _Track(state["history"], state["best"], state["best_epoch"], state["best_total"], state["bad"])
    rng.bit_generator.state = state["rng"]
    np.random.set_state(state["np_global"])
    torch.set_rng_state(state["torch_rng"])
    if progress:
        print(f"resuming {run.out_path} after epoch {state['epoch']} (best {track.epoch}) from {resume_path}")
    return track, float(state["seconds"]), int(state["epoch"]) + 1


def _finish(track: _Track, out_path, data_dir, meta_base: dict, seconds: float, stopped_early: bool,
            rec: TrainRecipe, seed: int, dev, n_params: int, ds, resume_path: Path) -> dict:
    """The final meta (full history) into the best checkpoint, weights unchanged; the run's summary."""
    from grare_sim.rerank.checkpoint import load_checkpoint, save_checkpoint

    if track.epoch == 0:
        raise ConfigError(f"training on {data_dir}: the validation loss was never finite; no checkpoint written")
    history = track.history
    best_model, _ = load_checkpoint(out_path)
    summary = {"epochs_run": len(history), "best_epoch": track.epoch, "best_val_loss": track.best,
               "best_val_total": track.total, "train_seconds": seconds,
               "seconds_per_epoch": seconds / max(len(history), 1), "parameters": n_params,
               "stopped_early": stopped_early, "history": history, "device": str(dev), "recipe": rec.name,
               "seed": seed, "out_path": str(out_path), **ds.summary()}
    save_checkpoint(out_path, best_model, {**meta_base, "epoch": track.epoch, "best_val_loss": track.best,
                                           "best_val_total": track.total, "history": history,
                                           "epochs_run": len(history), "train_seconds": seconds})
    resume_path.unlink(missing_ok=True)
    return summary


#: Test seam: called with the epoch number after each epoch's resume file is written.
_AFTER_EPOCH = None


def resume_file(out_path) -> Path:
    """Where a training run toward ``out_path`` keeps its state between epochs."""
    out_path = Path(out_path)
    return out_path.with_name(out_path.stem + ".resume.pt")


def _write_resume(path: Path, state: dict) -> None:
    from grare_sim.rerank.checkpoint import atomic_torch_save

    atomic_torch_save(state, path)


def _read_resume(path: Path, identity: dict):
    """The saved state when ``path`` holds a run of these settings; None when there is none."""
    import torch

    if not path.is_file():
        return None
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:
        raise ConfigError(f"training resume file {path} is unreadable ({type(exc).__name__}); delete it to "
                          f"start over") from None
    if not isinstance(state, dict) or state.get("identity") != identity:
        old = state.get("identity", {}) if isinstance(state, dict) else {}
        diff = sorted(k for k in identity if old.get(k) != identity[k]) or ["format"]
        raise ConfigError(f"{path} holds a training run with other {', '.join(diff)}; delete it to start over, "
                          f"or train with the same data and options")
    return state


def _environment() -> dict:
    from grare_sim.environment import environment

    return environment()
