"""The GraRe network (paper Sec. "Method"); its training objective is :mod:`grare_sim.rerank.loss`.

Inputs are the feature dicts of :mod:`grare_sim.rerank.features` (one frame,
or several joined by :func:`~grare_sim.rerank.batching.collate_features`).

Architecture (feature width D = 128, dropout 0.1, Table model_hparams):

* candidate: ``f_candidate`` MLP 14 -> 128 -> D.
* local: shared point MLP ``phi_local`` (3 -> 32 -> 64, ReLU as in
  PointNet) + max pool per shell, the pooled 64-d shell feature lifted to D
  by one linear layer (ours: phi runs on every local point, so keeping it
  narrow and lifting after pooling cuts the forward cost ~4x at K = 1024);
  learned shell embeddings alpha_j; one pre-norm Transformer layer (4 heads,
  FFN 2x, GELU) whose attention masks empty shells; masked mean of its
  outputs, global max and global mean of phi over all local points,
  concatenated -> ``f_local`` (D + 2*64 -> 128 -> D) -> FiLM on
  h_candidate. A candidate without any local point gets a learned
  ``empty_local`` token instead of u_local (the attention then runs unmasked
  on placeholder tokens so that nothing produces NaN, and its result is
  discarded).
* object: **Point-MAE stand-in** (the paper freezes a pretrained Point-MAE;
  no weights can be downloaded here): a trainable Point-MAE-shaped patch
  encoder — per-patch two-stage mini-PointNet (3 -> 32 -> 64, max, concat
  with the patch max -> 64 -> 64, max; ReLU), an MLP positional embedding of the
  patch centres, one pre-norm Transformer layer over the 32 patch tokens
  (width 64, 4 heads) — then mean + max pooling -> adapter (128 -> 128 ->
  D) -> FiLM on h_candidate. Computed once per distinct object and indexed
  per candidate; a candidate without an object mask gets a learned
  ``no_object`` token instead of u_object.
* fusion: learned type embeddings e^r, one pre-norm Transformer layer
  (4 heads, FFN 2x) over the (up to) three tokens, mean, ``f_fusion``
  (D -> 128, GELU), linear quality head (Table model_hparams: quality-head
  hidden dimension 0 = linear).
* auxiliary heads (training only): collision and empty-grasp logits from
  h_fusion; object-class logits from u_object (from h_fusion when the object
  branch is off).

Ablations (Table ablation) follow :class:`~grare_sim.rerank.config.GraReConfig`:
without a branch its token is dropped (without the candidate branch FiLM is
the identity); ``fusion="concat"`` concatenates [h_candidate, u_local,
(u_object)] and replaces FiLM and the fusion Transformer by an MLP whose
hidden width is solved so that its parameters equal those it replaces
(capacity-matched); ``aux_losses=False`` builds no auxiliary heads.

Trainable parameters (``python -m grare_sim.rerank.model``; paper Table
model_size in brackets): full 0.523 M [0.547 M], without candidate 0.438 M
[0.455 M], without local 0.296 M [0.306 M], without object 0.406 M
[0.415 M]. The paper's object branch trains only an adapter on a frozen
22 M backbone; ours trains its whole ~0.12 M encoder, so "total" parameters
equal trainable ones here.

Mixed precision: the model runs under ``torch.autocast`` (point features are
accumulated in float32).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from grare_sim.errors import CheckpointError
from grare_sim.rerank.config import GraReConfig

__all__ = ["GraReModel", "count_parameters", "parameter_report", "PAPER_PARAMETERS"]

#: Trainable parameter counts of the paper (Table model_size) [parameters].
PAPER_PARAMETERS = {"full": 547_000, "no_candidate": 455_000, "no_local": 306_000, "no_object": 415_000}

_TYPES = ("candidate", "local", "object")


# --- Building blocks -------------------------------------------------------
def _mlp(widths, dropout: float = 0.0, final_act: bool = False, act=nn.GELU) -> nn.Sequential:
    """Linear layers with ``act`` (GELU by default; and dropout) between them."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(widths) - 2 or final_act:
            layers.append(act())
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers)


class PreNormBlock(nn.Module):
    """x + MHA(LN(x); mask), then + FFN(LN(.)) with GELU (Xiong et al. 2020), plus a final LN."""

    def __init__(self, dim: int, heads: int, ffn_mult: int, dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = nn.MultiheadAttention(dim, heads, dropout=dropout, batch_first=True)
        self.norm2 = nn.LayerNorm(dim)
        self.ffn = nn.Sequential(nn.Linear(dim, ffn_mult * dim), nn.GELU(), nn.Dropout(dropout),
                                 nn.Linear(ffn_mult * dim, dim))
        self.drop = nn.Dropout(dropout)
        self.norm_out = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor, pad_mask: torch.Tensor | None = None) -> torch.Tensor:
        """x: (B, T, dim); pad_mask: (B, T) bool, True = ignored key (no row all True)."""
        h = self.norm1(x)
        a = self.attn(h, h, h, key_padding_mask=pad_mask, need_weights=False)[0]
        x = x + self.drop(a)
        x = x + self.drop(self.ffn(self.norm2(x)))
        return self.norm_out(x)


class FiLM(nn.Module):
    """x * (1 + gamma(c)) + beta(c); zero-initialised, so the identity at start."""

    def __init__(self, dim: int, cond_dim: int):
        super().__init__()
        self.proj = nn.Linear(cond_dim, 2 * dim)
        nn.init.zeros_(self.proj.weight)
        nn.init.zeros_(self.proj.bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        gamma, beta = self.proj(cond).chunk(2, dim=-1)
        return x * (1.0 + gamma) + beta


def _token(dim: int) -> nn.Parameter:
    return nn.Parameter(torch.randn(dim) * 0.02)


# --- Branches --------------------------------------------------------------
class LocalEncoder(nn.Module):
    """Shell-stratified local geometry -> u_local (K, D)."""

    def __init__(self, cfg: GraReConfig):
        super().__init__()
        d = cfg.feature_dim
        self.n_shells = cfg.n_shells
        c = cfg.point_mlp[-1]
        self.phi = _mlp((3, *cfg.point_mlp), act=nn.ReLU)
        self.chunk = 8192  # points per phi chunk on the CPU (one chunk on accelerators)
        self.lift = nn.Linear(c, d)  # pooled shell feature -> token width D
        self.shell_embed = nn.Parameter(torch.randn(cfg.n_shells, d) * 0.02)
        self.tf = PreNormBlock(d, cfg.shell_heads, cfg.ffn_mult, cfg.dropout)
        self.proj = _mlp((d + 2 * c, cfg.local_hidden, d), dropout=cfg.dropout)
        self.empty_local = _token(d)

    def forward(self, points: torch.Tensor, valid: torch.Tensor, shell: torch.Tensor) -> torch.Tensor:
        k, _, _ = points.shape
        j, d = self.n_shells, self.lift.in_features
        kk, pp = valid.nonzero(as_tuple=True)  # only the real points
        pts = points[kk, pp]
        seg = kk * j + shell[kk, pp].to(kk.dtype)
        # phi over the points in chunks: bounded temporaries (no page-faulting
        # of huge buffers), per-shell max and per-candidate sum accumulated.
        shell_max = torch.full((k * j, d), float("-inf"), dtype=pts.dtype, device=pts.device)
        total = torch.zeros(k, d, dtype=pts.dtype, device=pts.device)
        grad = torch.is_grad_enabled()
        step = self.chunk if pts.device.type == "cpu" else max(1, len(pts))
        for s in range(0, len(pts), step):
            f = self.phi(pts[s:s + step]).float()  # float32 accumulation under autocast
            idx = seg[s:s + step, None].expand(-1, d)
            if grad:
                shell_max = shell_max.scatter_reduce(0, idx, f, reduce="amax", include_self=True)
                total = total.index_add(0, kk[s:s + step], f)
            else:
                shell_max.scatter_reduce_(0, idx, f, reduce="amax", include_self=True)
                total.index_add_(0, kk[s:s + step], f)
        n_shell = torch.bincount(seg, minlength=k * j).view(k, j)
        occupied = n_shell > 0  # m_ij
        eta = torch.where(occupied.view(-1, 1), shell_max, torch.zeros_like(shell_max)).view(k, j, d)
        any_point = occupied.any(dim=1)
        # All-empty candidates: attend over placeholder tokens (result discarded).
        pad = ~occupied & any_point[:, None]
        g = self.tf(self.lift(eta) + self.shell_embed, pad)
        m = occupied.to(eta.dtype)[..., None]
        z_shell = (g * m).sum(1) / m.sum(1).clamp(min=1.0)
        z_max = torch.where(occupied[..., None], eta, torch.full_like(eta, float("-inf"))).amax(1)
        z_max = torch.where(any_point[:, None], z_max, torch.zeros_like(z_max))
        z_mean = total / n_shell.sum(1).clamp(min=1).to(total.dtype)[:, None]
        u = self.proj(torch.cat([z_shell, z_max, z_mean], dim=1))
        return torch.where(any_point[:, None], u, self.empty_local.expand(k, -1))


class ObjectEncoder(nn.Module):
    """Point-MAE stand-in: patches (M, G, S, 3) + centres (M, G, 3) -> u_object per object (M, D)."""

    def __init__(self, cfg: GraReConfig):
        super().__init__()
        c1, c2 = cfg.object_point_mlp[0], cfg.object_point_mlp[-1]
        e = cfg.object_dim
        self.stage1 = _mlp((3, c1, c2), act=nn.ReLU)
        self.stage2 = _mlp((2 * c2, e, e), act=nn.ReLU)
        self.pos = _mlp((3, c1, e))
        self.tf = PreNormBlock(e, cfg.object_heads, cfg.ffn_mult, cfg.dropout)
        self.adapter = _mlp((2 * e, cfg.feature_dim, cfg.feature_dim), dropout=cfg.dropout)

    def forward(self, patches: torch.Tensor, centers: torch.Tensor) -> torch.Tensor:
        f = self.stage1(patches)  # (M, G, S, c2)
        g = f.amax(dim=2, keepdim=True).expand_as(f)
        f = self.stage2(torch.cat([f, g], dim=-1)).amax(dim=2)  # (M, G, e)
        tok = self.tf(f + self.pos(centers))
        pooled = torch.cat([tok.mean(dim=1), tok.amax(dim=1)], dim=-1)
        return self.adapter(pooled)


# --- The model -------------------------------------------------------------
class GraReModel(nn.Module):
    """GraRe: candidate + local geometry + object context -> grasp quality.

    ``forward(feats)`` takes the dict of :mod:`grare_sim.rerank.features`
    (keys the configured branches need) and returns a dict:

    * ``quality`` (K,): predicted g^ (a logit for ``target="binary"``);
    * ``collision_logit`` (K,), ``empty_logit`` (K,), ``object_logits``
      (K, n_object_classes): auxiliary heads, present only when
      ``cfg.aux_losses``;
    * ``object_valid`` (K,) bool: rows whose object logits come from a real
      object mask (all True when the object branch is off).
    """

    def __init__(self, cfg: GraReConfig | None = None):
        super().__init__()
        cfg = cfg or GraReConfig()
        self.cfg = cfg
        d = cfg.feature_dim
        self.types = [t for t, on in zip(_TYPES, (cfg.use_candidate, cfg.use_local, cfg.use_object)) if on]
        if cfg.use_candidate:
            self.candidate = _mlp((cfg.candidate_dim, cfg.candidate_hidden, d))
        if cfg.use_local:
            self.local = LocalEncoder(cfg)
        if cfg.use_object:
            self.object = ObjectEncoder(cfg)
            self.no_object = _token(d)
        concat = cfg.fusion == "concat"
        if concat:
            hidden = concat_hidden_width(cfg)
            self.concat_mlp = _mlp((d * len(self.types), hidden, hidden, d), dropout=cfg.dropout, final_act=True)
            out_dim = d
        else:
            if cfg.use_candidate and cfg.use_local:
                self.film_local = FiLM(d, d)
            if cfg.use_candidate and cfg.use_object:
                self.film_object = FiLM(d, d)
            self.type_embed = nn.Parameter(torch.randn(len(self.types), d) * 0.02)
            self.fusion_tf = PreNormBlock(d, cfg.fusion_heads, cfg.ffn_mult, cfg.dropout)
            self.f_fusion = _mlp((d, cfg.fusion_hidden), dropout=cfg.dropout, final_act=True)
            out_dim = cfg.fusion_hidden
        self.quality_head = nn.Linear(out_dim, 1)
        if cfg.aux_losses:
            self.collision_head = nn.Linear(out_dim, 1)
            self.empty_head = nn.Linear(out_dim, 1)
            self.object_head = nn.Linear(d if cfg.use_object else out_dim, cfg.n_object_classes)

    def forward(self, feats: dict) -> dict:
        cfg = self.cfg
        k = len(feats["candidate"])
        if k == 0:  # MultiheadAttention cannot take an empty batch in training mode
            return self._empty_outputs(feats["candidate"])
        tokens = {}
        h_c = None
        if cfg.use_candidate:
            h_c = self.candidate(feats["candidate"].float())
            tokens["candidate"] = h_c
        if cfg.use_local:
            u_l = self.local(feats["local_points"].float(), feats["local_valid"].bool(), feats["local_shell"])
            tokens["local"] = u_l
        if cfg.use_object:
            idx = feats["object_index"].long()
            obj_valid = idx >= 0
            patches = feats["object_patches"].float()
            if len(patches):
                u_unique = self.object(patches, feats["object_centers"].float())
                u_o = torch.where(obj_valid[:, None], u_unique[idx.clamp(min=0)], self.no_object.expand(k, -1))
            else:
                u_o = self.no_object.expand(k, -1)
            tokens["object"] = u_o
        else:
            obj_valid = torch.ones(k, dtype=torch.bool, device=feats["candidate"].device)

        if cfg.fusion == "concat":
            h = self.concat_mlp(torch.cat([tokens[t] for t in self.types], dim=1))
        else:
            if h_c is not None and cfg.use_local:
                tokens["local"] = self.film_local(tokens["local"], h_c)
            if h_c is not None and cfg.use_object:
                tokens["object"] = self.film_object(tokens["object"], h_c)
            z = torch.stack([tokens[t] for t in self.types], dim=1) + self.type_embed
            h = self.f_fusion(self.fusion_tf(z).mean(dim=1))
        out = {"quality": self.quality_head(h).squeeze(-1), "object_valid": obj_valid}
        if cfg.aux_losses:
            out["collision_logit"] = self.collision_head(h).squeeze(-1)
            out["empty_logit"] = self.empty_head(h).squeeze(-1)
            out["object_logits"] = self.object_head(u_o if cfg.use_object else h)
        return out

    def _empty_outputs(self, like: torch.Tensor) -> dict:
        z = self.quality_head.weight.sum() * 0.0  # keeps the graph connected
        e = z.expand(0).to(like.device)
        out = {"quality": e, "object_valid": torch.zeros(0, dtype=torch.bool, device=like.device)}
        if self.cfg.aux_losses:
            out.update(collision_logit=e, empty_logit=e,
                       object_logits=z.expand(0, self.cfg.n_object_classes).to(like.device))
        return out

    @torch.no_grad()
    def predict(self, feats: dict) -> np.ndarray:
        """(K,) float64 predicted quality in eval mode (restores the mode).

        ``feats`` are moved to the model's device.
        """
        was = self.training
        self.eval()
        device = self.quality_head.weight.device
        try:
            with torch.inference_mode():
                q = self.forward({k: v.to(device) for k, v in feats.items()})["quality"]
        finally:
            self.train(was)
        return q.double().cpu().numpy()

    # --- checkpoints -----------------------------------------------------
    def checkpoint_dict(self, **extra) -> dict:
        """{'format': 'grare-model', 'config': cfg.to_dict(), 'state_dict': ...} plus ``extra``."""
        return {"format": "grare-model", "config": self.cfg.to_dict(), "state_dict": self.state_dict(), **extra}

    @classmethod
    def from_checkpoint_dict(cls, ckpt: dict) -> GraReModel:
        if not isinstance(ckpt, dict) or ckpt.get("format") != "grare-model":
            raise CheckpointError("not a GraRe checkpoint (format != 'grare-model'); valid choices: grare-model")
        model = cls(GraReConfig.from_dict(ckpt["config"]))
        have, want = ckpt["state_dict"], model.state_dict()
        missing = [k for k in want if k not in have]
        unexpected = [k for k in have if k not in want]
        shapes = [k for k in want if k in have and tuple(getattr(have[k], "shape", ())) != tuple(want[k].shape)]
        if missing or unexpected or shapes:
            parts = []
            if shapes:
                k = shapes[0]
                parts.append(f"{len(shapes)} tensor(s) of another shape (first {k}: "
                             f"{tuple(getattr(have[k], 'shape', ()))} stored, {tuple(want[k].shape)} expected)")
            if missing:
                parts.append(f"{len(missing)} missing (first {missing[0]})")
            if unexpected:
                parts.append(f"{len(unexpected)} unexpected (first {unexpected[0]})")
            raise CheckpointError("its state dict does not match its config: " + "; ".join(parts))
        try:
            model.load_state_dict(have)
        except (RuntimeError, TypeError) as exc:
            raise CheckpointError(f"its state dict does not match its config: {' '.join(str(exc).split())[:300]}") \
                from exc
        return model


def _block_params(dim: int, ffn_mult: int) -> int:
    """Parameters of one :class:`PreNormBlock` (3 LayerNorms, MHA, FFN)."""
    return 3 * 2 * dim + (4 * dim * dim + 4 * dim) + (2 * ffn_mult * dim * dim + ffn_mult * dim + dim)


def concat_hidden_width(cfg: GraReConfig) -> int:
    """Hidden width H of the concat MLP (in -> H -> H -> D), capacity-matched.

    Its parameters are set equal to those of what it replaces in the
    transformer variant with the same branches: the FiLM layers, the type
    embeddings, the fusion Transformer and ``f_fusion`` (D -> fusion_hidden);
    the quality and auxiliary heads then differ only by their input width.
    """
    d, n = cfg.feature_dim, len([on for on in (cfg.use_candidate, cfg.use_local, cfg.use_object) if on])
    n_film = int(cfg.use_candidate and cfg.use_local) + int(cfg.use_candidate and cfg.use_object)
    target = n_film * (2 * d * d + 2 * d) + n * d + _block_params(d, cfg.ffn_mult) \
        + d * cfg.fusion_hidden + cfg.fusion_hidden
    # in*H + H + H*H + H + H*d + d = target  ->  H^2 + (in + d + 2) H + d - target = 0
    b = n * d + d + 2
    return max(1, int(round((-b + math.sqrt(b * b - 4 * (d - target))) / 2)))


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def parameter_report(print_fn=print) -> dict:
    """Trainable parameters of the paper's variants next to Table model_size."""
    out = {}
    for name in ("full", "no_candidate", "no_local", "no_object", "concat", "no_aux"):
        n = count_parameters(GraReModel(GraReConfig.variant(name)))
        out[name] = n
        ref = PAPER_PARAMETERS.get(name)
        ref_s = f"paper {ref / 1e6:.3f} M ({100 * (n - ref) / ref:+.1f} %)" if ref else ""
        if name == "concat":
            ref_s = "capacity-matched to no_object"
        print_fn(f"{name:>13}: {n:>9,} trainable ({n / 1e6:.3f} M)  {ref_s}")
    return out


if __name__ == "__main__":  # python -m grare_sim.rerank.model
    parameter_report()
