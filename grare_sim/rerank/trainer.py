"""One training run's parts (:func:`grare_sim.rerank.train.train` drives them): the feature cache, the targets,
the model with its optimiser, scheduler and scaler, one epoch, the validation pass and the saved state."""

from __future__ import annotations

import math

import numpy as np

from grare_sim.rerank.batching import make_batches
from grare_sim.rerank.config import GraReConfig
from grare_sim.rerank.recipes import TrainRecipe


class _FeatureCache:
    """Feature dicts per frame index, rebuilt on demand, kept while under a byte budget."""

    def __init__(self, frames, cfg, budget_bytes: float):  # bytes, truncated to an int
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


class _Run:
    """The model, optimiser, scheduler, scaler, targets and batches of one training run."""

    def __init__(self, ds, cfg: GraReConfig, rec: TrainRecipe, dev, cache_mb: float, mu_override, out_path):
        import torch

        from grare_sim.rerank.model import GraReModel

        self.cfg, self.rec, self.dev, self.amp, self.out_path = cfg, rec, dev, dev.type == "cuda", out_path
        self.targets = {**_targets(ds, ds.train_idx, mu_override), **_targets(ds, ds.val_idx, None)}
        self.sizes = [len(f) for f in ds.frames]
        self.cache = _FeatureCache(ds.frames, cfg, cache_mb * 2 ** 20)
        self.val_batches = make_batches(self.sizes, rec.batch_candidates, ds.val_idx)
        self.model = GraReModel(cfg).to(dev)  # after the seeds: the initialisation draws from torch's generator
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=rec.lr, weight_decay=rec.weight_decay)
        self.sched = torch.optim.lr_scheduler.ReduceLROnPlateau(self.opt, mode="min", factor=rec.sched_factor,
                                                                patience=rec.sched_patience, min_lr=rec.min_lr)
        self.scaler = torch.amp.GradScaler("cuda") if self.amp else None

    def batch(self, idx):
        from grare_sim.rerank.batching import collate_features

        feats = collate_features([self.cache.get(i) for i in idx])
        tg = _collate_targets([self.targets[i] for i in idx])
        return ({k: v.to(self.dev, non_blocking=True) for k, v in feats.items()},
                {k: v.to(self.dev, non_blocking=True) for k, v in tg.items()})

    def losses(self, idx):
        """(loss, parts, targets) of one batch; float16 under CUDA autocast, float32 otherwise."""
        import torch

        from grare_sim.rerank.loss import grare_loss

        feats, tg = self.batch(idx)
        with torch.autocast(device_type="cuda", dtype=torch.float16) if self.amp else _nullcontext():
            out = self.model(feats)
        loss, parts = grare_loss(_as_float(out) if self.amp else out, tg, self.cfg)
        return loss, parts, tg

    def evaluate(self) -> dict:
        import torch

        self.model.eval()
        sums: dict = {}
        n = 0
        with torch.no_grad():
            for idx in self.val_batches:
                _, parts, tg = self.losses(idx)
                k = len(tg["mu"])
                n += k
                for key, v in parts.items():
                    sums[key] = sums.get(key, 0.0) + v * k
        return {k: v / max(n, 1) for k, v in sums.items()}

    def step(self, loss) -> None:
        import torch

        self.opt.zero_grad(set_to_none=True)
        if self.scaler is not None:
            self.scaler.scale(loss).backward()
            self.scaler.unscale_(self.opt)
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.rec.grad_clip)
            self.scaler.step(self.opt)
            self.scaler.update()
        else:
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.rec.grad_clip)
            self.opt.step()

    def epoch(self, batches, bar) -> tuple:
        """One pass over ``batches``: (summed loss, summed quality loss, candidates, skipped batches)."""
        self.model.train()
        tsum, tq, tn, skipped = 0.0, 0.0, 0, 0
        for idx in bar:
            loss, parts, tg = self.losses(idx)
            if not math.isfinite(parts["total"]):
                skipped += 1
                continue
            self.step(loss)
            k = len(tg["mu"])
            tsum += parts["total"] * k
            tq += parts["quality"] * k
            tn += k
            bar.set_postfix(loss=f"{parts['total']:.4f}", refresh=False)
        return tsum, tq, tn, skipped

    def load(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["optimizer"])
        self.sched.load_state_dict(state["scheduler"])
        if self.scaler is not None and state.get("scaler"):
            self.scaler.load_state_dict(state["scaler"])

    def state(self) -> dict:
        return {"model": self.model.state_dict(), "optimizer": self.opt.state_dict(),
                "scheduler": self.sched.state_dict(),
                "scaler": self.scaler.state_dict() if self.scaler is not None else None}


def _as_float(out: dict) -> dict:
    """float16 autocast outputs -> float32 for the loss (bool / int entries unchanged)."""
    return {k: v.float() if v.is_floating_point() else v for k, v in out.items()}


class _nullcontext:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False
