"""GraRe hyperparameters: one frozen dataclass, serialisable into checkpoints.

Every number taken from the paper names its table in ``shared/reference/
grare_paper.tex``: ``feature_hparams`` (candidate and feature construction),
``model_hparams`` (network, objective, re-ranking), ``ablation`` (main
ablation table), ``model_size`` (parameter counts). Numbers the paper does not
give are marked "ours".

Variants of the paper's ablations are built with :meth:`GraReConfig.variant`,
e.g. ``GraReConfig.variant("no_object")``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from grare_sim.errors import ConfigError, unknown
from grare_sim.perception.masks import MaskParams
from grare_sim.rerank.fusion import DEFAULT_LAM

#: Format version of :meth:`GraReConfig.to_dict`; bump on incompatible change.
CONFIG_VERSION = 1

FUSIONS = ("transformer", "concat")
TARGETS = ("continuous", "binary")
CONFIDENCE_NORMS = ("zscore", "raw")


#: Ablation variants (paper Table ablation): the config fields each one changes.
VARIANT_PRESETS: dict[str, dict[str, object]] = {
    "full": {},
    "no_candidate": {"use_candidate": False},
    "no_local": {"use_local": False},
    "no_object": {"use_object": False},
    "concat": {"fusion": "concat", "use_object": False},
    "no_aux": {"aux_losses": False},
    "binary": {"target": "binary"},
    "random_labels": {"permute_targets": True},
    # not in the paper: permuted targets with no true auxiliary labels to learn from
    "random_labels_no_aux": {"permute_targets": True, "aux_losses": False},
}


@dataclass(frozen=True, kw_only=True)
class GraReConfig:
    """All GraRe hyperparameters (lengths in the names' units).

    Feature construction (paper Table ``feature_hparams`` unless "ours"):
        voxel_size_mm: scene cloud voxel size, 8 mm (Table feature_hparams).
            Both the local shells and the object points are taken from the
            cloud voxelised at this size (the paper's S). Note: at 8 mm a
            40 mm ball around a grasp holds ~65 points (shells ~1 / 9 / 17 /
            38 on the benchmark scene), so the shell budgets rarely bind and
            FPS rarely runs; a finer voxel makes them bind (and costs time).
        shell_edges_mm: radial shell boundaries (r_0..r_J), (0,5,15,25,40) mm
            (Table feature_hparams); r_J = 40 mm is the outer shell boundary.
        shell_budgets: FPS budgets kappa_j per shell, (64,128,128,192)
            (Table feature_hparams); their sum is the local point budget 512.
        object_points: object point budget, 512 (Table feature_hparams).
        object_patches / patch_size: patch groups / size, 32 / 32 points
            (Table feature_hparams).
        prompt_radius_mm: prompt cluster radius, 30 mm (Table feature_hparams).
        mask_min_area_px: minimum mask area, 200 px (Table feature_hparams).
        mask_max_area_frac: maximum mask area, 40 % of the image (Table
            feature_hparams).
        cloud_stride: pixel stride used to back-project the depth image
            before voxelisation (ours; at D435 resolution and bin distances
            a stride of 2 samples the surface every ~1.5 mm, far below the
            8 mm voxel, so the voxelised cloud is practically unchanged).
        max_depth: back-projection depth limit [m] (ours).
        width_scale: the jaw width enters the candidate vector divided by
            this [m] (ours; 0.1 m = GraspNet's width clip).
        confidence_norm: "zscore" (default; z-score within the candidate set,
            std 0 -> 0) or "raw" detector confidence (ours; see
            :func:`grare_sim.rerank.features.candidate_vectors`).

    Network (paper Table ``model_hparams`` unless "ours"):
        candidate_dim: 14 (Table model_hparams).
        feature_dim: dim(h^r) = 128 (Table model_hparams).
        shell_heads / fusion_heads: 4 (Table model_hparams), one layer each.
        ffn_mult: FFN expansion 2x for both Transformers (Table model_hparams).
        dropout: 0.1 (Table model_hparams).
        candidate_hidden, point_mlp, local_hidden, fusion_hidden,
        object_dim, object_point_mlp: hidden widths (ours), tuned so the
            trainable parameter counts land near Table model_size
            (0.547 M full, 0.415 M without object context).

    Objective (paper Table ``model_hparams``):
        tau: success threshold 0.4 (Table model_hparams).
        mu_worst: mu_bar for non-finite mu (ours; the paper names mu_worst but
            gives no value). 1.6 lies two 0.2-steps above the largest official
            friction threshold 1.2 (protocol), so every failure's target
            g = -1.2 sits clearly below the worst successful grasp's (-0.8).
        binary_tau: success threshold of the "Binary Loss" ablation, 0.6
            (Table ablation caption).
        w_coll / w_empty / w_obj: auxiliary weights 0.10 / 0.05 / 0.05
            (Table model_hparams).
        n_object_classes: size of the object-classification head (ours:
            default 88 = GraspNet-1Billion's object count; set it to the
            simulated object set's size).
        lam: score-fusion weight lambda = 1.0 (Table model_hparams).

    Ablation switches (paper Table ``ablation``):
        use_candidate, use_local, use_object: feature branches.
        fusion: "transformer" (FiLM + fusion Transformer) or "concat"
            (capacity-matched concatenation + MLP, no FiLM).
        aux_losses: train with the collision / empty / object heads.
        target: "continuous" (g = tau - mu_bar) or "binary" (success at
            binary_tau, BCE).
        permute_targets: "Random Labels": the training pipeline permutes the
            quality targets once over the training set (see
            :func:`grare_sim.rerank.loss.permute_targets`); the model and the
            loss themselves do not change.
    """

    # --- feature construction (Table feature_hparams) ---------------------
    voxel_size_mm: float = 8.0  # Table feature_hparams: voxel size
    shell_edges_mm: tuple[float, ...] = (0.0, 5.0, 15.0, 25.0, 40.0)  # Table feature_hparams
    shell_budgets: tuple[int, ...] = (64, 128, 128, 192)  # Table feature_hparams (sum 512)
    object_points: int = 512  # Table feature_hparams: object point budget
    object_patches: int = 32  # Table feature_hparams: patch groups
    patch_size: int = 32  # Table feature_hparams: points per patch
    # the mask providers' parameters: their defaults live in MaskParams (perception)
    prompt_radius_mm: float = MaskParams.prompt_radius_mm
    mask_min_area_px: int = MaskParams.mask_min_area_px
    mask_max_area_frac: float = MaskParams.mask_max_area_frac
    cloud_stride: int = MaskParams.cloud_stride
    max_depth: float = MaskParams.max_depth
    width_scale: float = 0.1  # ours [m]
    confidence_norm: str = "zscore"  # ours

    # --- network (Table model_hparams) -----------------------------------
    candidate_dim: int = 14  # Table model_hparams: candidate-feature input dimension
    feature_dim: int = 128  # Table model_hparams: dim(h^r)
    shell_heads: int = 4  # Table model_hparams: shell Transformer 1 layer / 4 heads
    fusion_heads: int = 4  # Table model_hparams: TF_fusion 1 layer / 4 heads
    ffn_mult: int = 2  # Table model_hparams: FFN expansion 2x (both Transformers)
    dropout: float = 0.1  # Table model_hparams
    candidate_hidden: int = 128  # ours
    point_mlp: tuple[int, ...] = (32, 64)  # ours: phi_local widths; pooled, then lifted to feature_dim
    local_hidden: int = 128  # ours: f_local (D + 2 * point_mlp[-1]) -> local_hidden -> D
    fusion_hidden: int = 128  # ours: f_fusion D -> fusion_hidden (linear quality head after)
    object_dim: int = 64  # ours: patch-token width of the Point-MAE stand-in
    object_point_mlp: tuple[int, ...] = (32, 64)  # ours: per-patch mini-PointNet widths
    object_heads: int = 4  # ours: heads of the patch-token Transformer

    # --- objective (Table model_hparams) ---------------------------------
    tau: float = 0.4  # Table model_hparams: success threshold
    mu_worst: float = 1.6  # ours: not given in the paper; > largest threshold 1.2
    binary_tau: float = 0.6  # Table ablation caption: binary success at tau = 0.6
    w_coll: float = 0.10  # Table model_hparams
    w_empty: float = 0.05  # Table model_hparams
    w_obj: float = 0.05  # Table model_hparams
    smooth_l1_beta: float = 1.0  # ours (PyTorch default)
    n_object_classes: int = 88  # ours: GraspNet-1Billion has 88 objects
    lam: float = DEFAULT_LAM  # Table model_hparams: score-fusion weight

    # --- ablation switches (Table ablation) ------------------------------
    use_candidate: bool = True
    use_local: bool = True
    use_object: bool = True
    fusion: str = "transformer"
    aux_losses: bool = True
    target: str = "continuous"
    permute_targets: bool = False

    def __post_init__(self):
        if self.fusion not in FUSIONS:
            raise unknown("fusion", self.fusion, FUSIONS)
        if self.target not in TARGETS:
            raise unknown("target", self.target, TARGETS)
        if self.confidence_norm not in CONFIDENCE_NORMS:
            raise unknown("confidence_norm", self.confidence_norm, CONFIDENCE_NORMS)
        if not (self.use_candidate or self.use_local or self.use_object):
            raise ConfigError("GraReConfig needs at least one of use_candidate, use_local, use_object")
        edges = tuple(float(e) for e in self.shell_edges_mm)
        if len(edges) < 2 or edges[0] != 0.0 or any(b <= a for a, b in zip(edges, edges[1:])):
            raise ConfigError(f"shell_edges_mm must start at 0 and increase strictly, got {edges}")
        if len(self.shell_budgets) != len(edges) - 1 or min(self.shell_budgets) < 1:
            raise ConfigError(
                f"shell_budgets needs {len(edges) - 1} positive entries (one per shell), got {self.shell_budgets}")
        if self.feature_dim % self.shell_heads or self.feature_dim % self.fusion_heads:
            raise ConfigError(f"feature_dim {self.feature_dim} must be divisible by the head counts")
        if self.object_dim % self.object_heads:
            raise ConfigError(f"object_dim {self.object_dim} must be divisible by object_heads")
        if self.patch_size > self.object_points or self.object_patches > self.object_points:
            raise ConfigError("object_patches and patch_size must not exceed object_points")
        if not 0.0 <= self.lam <= 1.0:
            raise ConfigError(f"lam must lie in [0, 1], got {self.lam}")
        if not 0.0 < self.mask_max_area_frac <= 1.0:
            raise ConfigError(f"mask_max_area_frac must lie in (0, 1], got {self.mask_max_area_frac}")
        # Normalise sequences to tuples so that from_dict(to_dict()) round-trips.
        for name in ("shell_edges_mm", "shell_budgets", "point_mlp", "object_point_mlp"):
            object.__setattr__(self, name, tuple(getattr(self, name)))

    # --- derived quantities ----------------------------------------------
    @property
    def n_shells(self) -> int:
        return len(self.shell_edges_mm) - 1

    @property
    def local_points(self) -> int:
        """Local point budget: the sum of the shell budgets (512 by default)."""
        return int(sum(self.shell_budgets))

    @property
    def local_radius(self) -> float:
        """Outer shell boundary r_J [m]; local points are divided by it."""
        return self.shell_edges_mm[-1] / 1000.0

    @property
    def voxel_size(self) -> float:
        return self.voxel_size_mm / 1000.0

    @property
    def prompt_radius(self) -> float:
        return self.prompt_radius_mm / 1000.0

    def shell_slots(self) -> list[tuple[int, int]]:
        """[start, stop) slot ranges of each shell in the padded local tensor."""
        out, start = [], 0
        for b in self.shell_budgets:
            out.append((start, start + int(b)))
            start += int(b)
        return out

    # --- variants and serialisation ---------------------------------------
    VARIANTS = tuple(VARIANT_PRESETS)

    @classmethod
    def variant(cls, name: str, **overrides) -> GraReConfig:
        """The paper's ablation variants (Table ablation), plus ``overrides``.

        ``concat`` is the capacity-matched Concat Fusion row, which (per the
        table caption) uses candidate and local features only.
        """
        if name not in VARIANT_PRESETS:
            raise unknown("GraRe variant", name, VARIANT_PRESETS)
        return cls(**{**VARIANT_PRESETS[name], **overrides})

    def replace(self, **changes) -> GraReConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-safe dict (tuples become lists) with a format version."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d = {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}
        d["config_version"] = CONFIG_VERSION
        return d

    @classmethod
    def from_dict(cls, d: dict) -> GraReConfig:
        """Inverse of :meth:`to_dict`; unknown keys or another version raise."""
        from grare_sim.errors import CheckpointError

        d = dict(d)
        version = d.pop("config_version", CONFIG_VERSION)
        if version != CONFIG_VERSION:
            raise CheckpointError(f"GraReConfig version {version} is not supported; valid choices: {CONFIG_VERSION}")
        names = {f.name for f in dataclasses.fields(cls)}
        extra = sorted(set(d) - names)
        if extra:
            raise CheckpointError(f"unknown GraReConfig keys {extra}; valid choices: {', '.join(sorted(names))}")
        return cls(**d)
