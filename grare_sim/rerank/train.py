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
  60 minutes on 2 CPU cores (figures in :data:`RECIPES`; see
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
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from grare_sim.errors import ConfigError
from grare_sim.rerank.batching import make_batches
from grare_sim.rerank.config import GraReConfig
from grare_sim.rerank.recipes import RECIPES, SEEDS, TrainRecipe, get_recipe  # noqa: F401 (public here too)

__all__ = ["TrainRecipe", "RECIPES", "get_recipe", "train", "make_batches", "SEEDS"]

class _FeatureCache:
    """Feature dicts per frame index, rebuilt on demand, kept while under a byte budget."""

    def __init__(self, frames, cfg, budget_bytes: int):
        self.frames, self.cfg, self.budget = frames, cfg, int(budget_bytes)
        self.store: dict[int, dict] = {}
        self.used = 0

    def get(self, i: int) -> dict:
        from grare_sim.rerank.features import features_from_inputs

        f = self.store.get(i)
        if f is not None:
            return f
        fr = self.frames[i]
        f = features_from_inputs(fr.inputs, fr.cands, self.cfg)
        size = sum(v.element_size() * v.numel() for k, v in f.items() if k != "local_shell")
        if self.used + size <= self.budget:
            self.store[i] = f
            self.used += size
        return f


def _targets(ds, idx: list[int], mu_override: dict | None):
    import torch

    out = {}
    for i in idx:
        fr = ds.frames[i]
        mu = mu_override[i] if mu_override is not None and i in mu_override else fr.mu
        out[i] = {"mu": torch.from_numpy(np.asarray(mu, np.float32)),
                  "collision": torch.from_numpy(fr.collision), "empty": torch.from_numpy(fr.empty),
                  "object_class": torch.from_numpy(fr.object_class)}
    return out


def _collate_targets(parts: list[dict]) -> dict:
    import torch

    return {k: torch.cat([p[k] for p in parts]) for k in parts[0]}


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
    from grare_sim.rerank.shards import ShardDataset
    from grare_sim.rerank.batching import collate_features
    from grare_sim.rerank.loss import grare_loss, permute_targets
    from grare_sim.rerank.model import GraReModel, count_parameters

    rec = get_recipe(recipe)
    if epochs is not None:
        if int(epochs) < 1:
            raise ConfigError(f"--epochs must be >= 1, got {epochs}")
        rec = replace(rec, max_epochs=int(epochs))
    cfg = cfg or GraReConfig()
    seed = int(seed)
    ds = dataset if dataset is not None else ShardDataset(data_dir, cfg, progress=progress)
    if not ds.train_idx or not ds.val_idx:
        raise ConfigError(f"dataset {data_dir} has {len(ds.scenes)} scene(s); the scene-level validation split "
                          f"needs at least 2 scenes")
    if ds.candidates(ds.train_idx) == 0 or ds.candidates(ds.val_idx) == 0:
        raise ConfigError(f"dataset {data_dir} has no candidates on the train or the validation side")
    max_class = max(int(ds.frames[i].object_class.max(initial=-1)) for i in range(len(ds)))
    if cfg.aux_losses and max_class >= cfg.n_object_classes:
        raise ConfigError(f"dataset {data_dir} has object class {max_class}, but n_object_classes="
                          f"{cfg.n_object_classes}; raise n_object_classes")

    dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    amp = dev.type == "cuda"
    torch.manual_seed(seed)
    np.random.seed(seed)
    rng = np.random.default_rng(seed)

    # Random Labels: one permutation of the training mu over the whole training set.
    mu_override = None
    if cfg.permute_targets:
        lens = [len(ds.frames[i]) for i in ds.train_idx]
        perm = permute_targets(np.concatenate([ds.frames[i].mu for i in ds.train_idx]), seed)
        cuts = np.cumsum(lens)[:-1]
        mu_override = dict(zip(ds.train_idx, np.split(perm, cuts)))
    targets = {**_targets(ds, ds.train_idx, mu_override), **_targets(ds, ds.val_idx, None)}
    sizes = [len(f) for f in ds.frames]
    cache = _FeatureCache(ds.frames, cfg, cache_mb * 2 ** 20)
    val_batches = make_batches(sizes, rec.batch_candidates, ds.val_idx)

    model = GraReModel(cfg).to(dev)
    n_params = count_parameters(model)
    opt = torch.optim.AdamW(model.parameters(), lr=rec.lr, weight_decay=rec.weight_decay)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, mode="min", factor=rec.sched_factor,
                                                       patience=rec.sched_patience, min_lr=rec.min_lr)
    scaler = torch.amp.GradScaler("cuda") if amp else None

    def batch(idx):
        feats = collate_features([cache.get(i) for i in idx])
        tg = _collate_targets([targets[i] for i in idx])
        return ({k: v.to(dev, non_blocking=True) for k, v in feats.items()},
                {k: v.to(dev, non_blocking=True) for k, v in tg.items()})

    def autocast():
        return torch.autocast(device_type="cuda", dtype=torch.float16) if amp else _nullcontext()

    def evaluate() -> dict:
        model.eval()
        sums, n = {}, 0
        with torch.no_grad():
            for idx in val_batches:
                feats, tg = batch(idx)
                with autocast():
                    out = model(feats)
                _, parts = grare_loss(_as_float(out) if amp else out, tg, cfg)
                k = len(tg["mu"])
                n += k
                for key, v in parts.items():
                    sums[key] = sums.get(key, 0.0) + v * k
        return {k: v / max(n, 1) for k, v in sums.items()}

    meta_base = {"recipe": asdict(rec), "seed": seed, "data_dir": str(data_dir), "dataset": ds.summary(),
                 "device": str(dev), "parameters": n_params, "environment": _environment(), **(meta or {})}
    history: list[dict] = []
    best, best_epoch, best_total, bad = math.inf, 0, math.inf, 0
    stopped_early = False
    t0 = time.perf_counter()
    resume_path = resume_file(out_path)
    identity = {"recipe": asdict(rec), "seed": seed, "config": asdict(cfg), "dataset": ds.summary(),
                "device": dev.type}
    done_seconds, start = 0.0, 1
    state = _read_resume(resume_path, identity)
    if state is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        if scaler is not None and state.get("scaler"):
            scaler.load_state_dict(state["scaler"])
        history = state["history"]
        best, best_epoch, best_total, bad = state["best"], state["best_epoch"], state["best_total"], state["bad"]
        rng.bit_generator.state = state["rng"]
        np.random.set_state(state["np_global"])
        torch.set_rng_state(state["torch_rng"])
        done_seconds, start = float(state["seconds"]), int(state["epoch"]) + 1
        if progress:
            print(f"resuming {out_path} after epoch {state['epoch']} (best {best_epoch}) from {resume_path}")
    epoch_bar = tqdm(range(start, rec.max_epochs + 1), desc="train", unit="epoch", disable=not progress,
                     dynamic_ncols=True, initial=start - 1, total=rec.max_epochs)
    for epoch in epoch_bar:
        if start > 1 and epoch == start and bad >= rec.patience and epoch - 1 >= rec.min_epochs:
            break  # killed between the last epoch's resume file and the end of training
        te = time.perf_counter()
        model.train()
        order = rng.permutation(ds.train_idx)
        batches = make_batches(sizes, rec.batch_candidates, order)
        tsum, tq, tn, skipped = 0.0, 0.0, 0, 0
        bbar = tqdm(batches, desc=f"epoch {epoch}", unit="batch", leave=False, disable=not progress,
                    dynamic_ncols=True)
        for idx in bbar:
            feats, tg = batch(idx)
            with autocast():
                out = model(feats)
            loss, parts = grare_loss(_as_float(out) if amp else out, tg, cfg)
            if not math.isfinite(parts["total"]):
                skipped += 1
                continue
            opt.zero_grad(set_to_none=True)
            if scaler is not None:
                scaler.scale(loss).backward()
                scaler.unscale_(opt)
                torch.nn.utils.clip_grad_norm_(model.parameters(), rec.grad_clip)
                scaler.step(opt)
                scaler.update()
            else:
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), rec.grad_clip)
                opt.step()
            k = len(tg["mu"])
            tsum += parts["total"] * k
            tq += parts["quality"] * k
            tn += k
            bbar.set_postfix(loss=f"{parts['total']:.4f}", refresh=False)
        bbar.close()
        if tn == 0:
            raise ConfigError(f"epoch {epoch}: every training batch gave a non-finite loss; check the dataset")
        val = evaluate()
        vq = val["quality"]
        lr = opt.param_groups[0]["lr"]
        sched.step(vq)
        improved = vq < best
        row = {"epoch": epoch, "train_loss": tsum / tn, "train_quality": tq / tn, "val_quality": vq,
               "val_total": val["total"], "lr": lr, "seconds": time.perf_counter() - te, "skipped_batches": skipped}
        history.append(row)
        if improved:
            best, best_epoch, best_total, bad = vq, epoch, val["total"], 0
            save_checkpoint(out_path, model, {**meta_base, "epoch": epoch, "best_val_loss": vq,
                                              "best_val_total": val["total"], "history": history})
        else:
            bad += 1
        epoch_bar.set_postfix(train=f"{row['train_loss']:.4f}", val=f"{vq:.4f}", best=f"{best:.4f}",
                              lr=f"{lr:.1e}", refresh=False)
        if progress:
            tqdm.write(f"epoch {epoch}/{rec.max_epochs}: train {row['train_loss']:.4f} (quality "
                       f"{row['train_quality']:.4f}), val quality {vq:.4f} total {val['total']:.4f}, lr {lr:.1e}, "
                       f"{row['seconds']:.1f} s{'  *best' if improved else ''}")
        _write_resume(resume_path, {
            "identity": identity, "epoch": epoch, "model": model.state_dict(), "optimizer": opt.state_dict(),
            "scheduler": sched.state_dict(), "scaler": scaler.state_dict() if scaler is not None else None,
            "history": history, "best": best, "best_epoch": best_epoch, "best_total": best_total, "bad": bad,
            "rng": rng.bit_generator.state, "np_global": np.random.get_state(), "torch_rng": torch.get_rng_state(),
            "seconds": done_seconds + time.perf_counter() - t0})
        if _AFTER_EPOCH is not None:
            _AFTER_EPOCH(epoch)
        if bad >= rec.patience and epoch >= rec.min_epochs:
            stopped_early = epoch < rec.max_epochs
            break
    epoch_bar.close()
    seconds = done_seconds + time.perf_counter() - t0
    stopped_early = stopped_early or (len(history) < rec.max_epochs and bad >= rec.patience)
    if best_epoch == 0:
        raise ConfigError(f"training on {data_dir}: the validation loss was never finite; no checkpoint written")
    # Final meta (full history) into the best checkpoint, weights unchanged.
    from grare_sim.rerank.checkpoint import load_checkpoint

    best_model, _ = load_checkpoint(out_path)
    summary = {"epochs_run": len(history), "best_epoch": best_epoch, "best_val_loss": best,
               "best_val_total": best_total, "train_seconds": seconds,
               "seconds_per_epoch": seconds / max(len(history), 1), "parameters": n_params,
               "stopped_early": stopped_early, "history": history, "device": str(dev), "recipe": rec.name,
               "seed": seed, "out_path": str(out_path), **ds.summary()}
    save_checkpoint(out_path, best_model, {**meta_base, "epoch": best_epoch, "best_val_loss": best,
                                           "best_val_total": best_total, "history": history,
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


def _as_float(out: dict) -> dict:
    """float16 autocast outputs -> float32 for the loss (bool / int entries unchanged)."""
    return {k: v.float() if v.is_floating_point() else v for k, v in out.items()}


class _nullcontext:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def _environment() -> dict:
    from grare_sim.environment import environment

    return environment()
