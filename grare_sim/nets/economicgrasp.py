"""EconomicGrasp (Wu et al., ECCV 2024) in plain PyTorch, inference only.

Written from the paper and the public architecture of
iSEE-Laboratory/EconomicGrasp (models/economicgrasp.py, backbone.py,
modules_economicgrasp.py); module and parameter names follow the official
state dict, so a published checkpoint loads by name (the ``rotation`` head of
the July-2024 files is renamed ``view`` on load, see :func:`official_rename`).

Stages (one cloud, camera frame, metres):

1. voxels: ``floor(p / 0.005)`` (float32 division, as upstream's
   ``cloud / voxel_size`` then ``floor``), unique rows, all-ones features;
2. ``backbone``: TDUnet (:mod:`.economicgrasp_backbone`), a MinkUNet14-style sparse UNet (:mod:`.sparse`),
   512 features per voxel, read back per point;
3. ``graspable``: objectness (2 logits) and graspness per point; graspable =
   ``argmax == 1`` and ``graspness > 0.1``;
4. furthest point sampling of ``m_point`` (1024) graspable seeds;
5. ``view``: 300 view scores per seed (Fibonacci sphere), the best view, and
   a residual feature added to the seed feature;
6. ``cy_group``: a cylinder (r = 5 cm, -2..4 cm along the approach) of 16
   points per seed, a shared MLP, self-attention over the 16, a second MLP,
   max-pool;
7. ``grasp_head``: angle / depth / width / score features with attention
   across the four, then 13 angle, 5 depth, 1 width and 6 score-class logits;
8. :func:`decode`: upstream's ``pred_decode`` -> a (M, 17) GraspNet array.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from . import pointops
from . import sparse as S
from .economicgrasp_backbone import SEED_FEAT_DIM, TDUNET_INIT_DIM, TDUNET_PLANES, TDUnet

# utils/arguments.py defaults of upstream.
NUM_VIEW = 300
NUM_ANGLE = 12
NUM_DEPTH = 4
M_POINT = 1024
NUM_POINT = 20000
VOXEL_SIZE = 0.005
GRASPNESS_THRESHOLD = 0.1
GRASP_MAX_WIDTH = 0.1
# models/economicgrasp.py, modules_economicgrasp.py.
CYLINDER_RADIUS = 0.05
CYLINDER_HMIN = -0.02
CYLINDER_HMAX = 0.04
CYLINDER_NSAMPLE = 16
GRASP_HEIGHT = 0.02


class GraspableNet(nn.Module):
    def __init__(self, seed_feature_dim: int):
        super().__init__()
        self.conv_graspable = nn.Conv1d(seed_feature_dim, 3, 1)

    def forward(self, feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, C, N) -> objectness logits (B, 2, N), graspness (B, N)."""
        out = self.conv_graspable(feats)
        return out[:, :2], out[:, 2]


def grasp_views(n: int = NUM_VIEW) -> torch.Tensor:
    """(n, 3) float32 Fibonacci-lattice views on the unit sphere (upstream generate_grasp_views)."""
    phi = (np.sqrt(5) - 1) / 2
    i = np.arange(n)
    z = (2 * i + 1) / n - 1
    r = np.sqrt(1 - z ** 2)
    views = np.stack([r * np.cos(2 * i * np.pi * phi), r * np.sin(2 * i * np.pi * phi), z], axis=1)
    return torch.from_numpy(views.astype(np.float32))


def viewpoint_to_matrix(towards: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """(N, 3) approach vectors and (N,) in-plane angles -> (N, 3, 3) rotations (columns x, y, z).

    x = the approach, y = ``(-x_y, x_x, 0)`` normalised (``(0, 1, 0)`` when
    that vanishes), z = x cross y, then a rotation by ``angle`` about x
    (upstream batch_viewpoint_params_to_matrix).
    """
    ax = towards
    zeros = torch.zeros_like(ax[:, 0])
    ones = torch.ones_like(zeros)
    ay = torch.stack([-ax[:, 1], ax[:, 0], zeros], dim=-1)
    ay[torch.norm(ay, dim=-1) == 0, 1] = 1
    ax = ax / torch.norm(ax, dim=-1, keepdim=True)
    ay = ay / torch.norm(ay, dim=-1, keepdim=True)
    az = torch.cross(ax, ay, dim=-1)
    s, c = torch.sin(angle), torch.cos(angle)
    r1 = torch.stack([ones, zeros, zeros, zeros, c, -s, zeros, s, c], dim=-1).reshape(-1, 3, 3)
    return torch.matmul(torch.stack([ax, ay, az], dim=-1), r1)


class ViewNet(nn.Module):
    views: torch.Tensor  # a buffer (register_buffer), declared for the checker

    def __init__(self, num_view: int, seed_feature_dim: int):
        super().__init__()
        self.num_view = num_view
        self.conv1 = nn.Conv1d(seed_feature_dim, seed_feature_dim, 1)
        self.conv2 = nn.Conv1d(seed_feature_dim, num_view, 1)
        self.register_buffer("views", grasp_views(num_view), persistent=False)

    def forward(self, feats: torch.Tensor) -> dict:
        """(B, C, M) -> view_score (B, M, V), best view xyz (B, M, 3), its rotation, residual (B, C, M)."""
        B, _, M = feats.shape
        res = F.relu(self.conv1(feats))
        score = self.conv2(res).transpose(1, 2).contiguous()
        best = torch.argmax(score, dim=2)
        xyz = self.views[best]  # (B, M, 3)
        flat = xyz.reshape(-1, 3)
        rot = viewpoint_to_matrix(-flat, torch.zeros_like(flat[:, 0])).view(B, M, 3, 3)
        return {"view_score": score, "view_inds": best, "view_xyz": xyz, "view_rot": rot, "res": res}


class _ConvBN2d(nn.Sequential):
    """pytorch_utils.Conv2d with bn: ``conv`` (no bias), ``bn.bn`` (BatchNorm2d), ReLU."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 1, bias=False)
        self.bn = nn.Sequential()
        self.bn.add_module("bn", nn.BatchNorm2d(cout))
        self.activation = nn.ReLU()


class SharedMLP(nn.Sequential):
    """pytorch_utils.SharedMLP(widths, bn=True): ``layer{i}`` 1x1 conv + BN + ReLU."""

    def __init__(self, widths):
        super().__init__()
        for i in range(len(widths) - 1):
            self.add_module(f"layer{i}", _ConvBN2d(widths[i], widths[i + 1]))


class MultiHeadAttn(nn.Module):
    """Upstream's MultiHeadAttn: q, k, v and output projections in ``linears``, scaled dot product."""

    def __init__(self, dim: int, nhead: int = 1):
        super().__init__()
        self.dim, self.nhead, self.head_dim = dim, nhead, dim // nhead
        self.linears = nn.ModuleList([nn.Linear(dim, dim) for _ in range(4)])

    def forward(self, q, k, v):
        B = q.size(0)
        q, k, v = [lin(x).view(B, -1, self.nhead, self.head_dim).transpose(1, 2)
                   for lin, x in zip(self.linears[:3], (q, k, v))]
        att = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(self.head_dim), dim=-1)  # dropout: eval no-op
        out = (att @ v).transpose(1, 2).contiguous().view(B, -1, self.dim)
        return self.linears[-1](out)


class AttentionModule(nn.Module):
    """``norm1(v + msa(q, k, v))``."""

    def __init__(self, dim: int, nhead: int = 1):
        super().__init__()
        self.msa = MultiHeadAttn(dim, nhead)
        self.norm1 = nn.LayerNorm(dim)

    def forward(self, q, k, v):
        return self.norm1(v + self.msa(q, k, v))


class CylinderGrouping(nn.Module):
    """Cylinder_Grouping_Global_Interaction: group 16 points per seed, MLP, attention, MLP, max-pool."""

    def __init__(self, seed_feature_dim: int, nsample: int = CYLINDER_NSAMPLE, radius: float = CYLINDER_RADIUS,
                 hmin: float = CYLINDER_HMIN, hmax: float = CYLINDER_HMAX):
        super().__init__()
        self.nsample, self.radius, self.hmin, self.hmax = nsample, radius, hmin, hmax
        self.mlps = SharedMLP([3 + seed_feature_dim, 256, 256])
        self.local_interaction_module = AttentionModule(3 + 256)
        self.mlps2 = SharedMLP([3 + 256, 256, 256])

    def group(self, xyz: torch.Tensor, feats: torch.Tensor, rot: torch.Tensor) -> torch.Tensor:
        """(B, 3 + C, M, nsample): rotated, radius-normalised offsets and the grouped features."""
        B, M, _ = xyz.shape
        idx = pointops.cylinder_query(self.radius, self.hmin, self.hmax, self.nsample, xyz, xyz, rot)
        gxyz = pointops.group_points(xyz.transpose(1, 2).contiguous(), idx)
        gxyz = (gxyz - xyz.transpose(1, 2).unsqueeze(-1)) / self.radius
        gxyz = torch.matmul(gxyz.permute(0, 2, 3, 1), rot).permute(0, 3, 1, 2)
        return torch.cat([gxyz, pointops.group_points(feats, idx)], dim=1)

    def forward(self, xyz: torch.Tensor, feats: torch.Tensor, rot: torch.Tensor) -> torch.Tensor:
        B, M, _ = xyz.shape
        ns = self.nsample
        x = self.mlps(self.group(xyz, feats, rot))
        coords = xyz.transpose(1, 2).unsqueeze(-1).expand(-1, -1, -1, ns)
        x = torch.cat([x, coords], dim=1).permute(0, 2, 3, 1).reshape(-1, ns, 256 + 3)
        x = self.local_interaction_module(x, x, x)
        x = self.mlps2(x.view(B, M, ns, 259).permute(0, 3, 1, 2))
        return x.max(dim=3).values


class GraspHead(nn.Module):
    """Grasp_Head_Local_Interaction: attention across the angle / depth / width / score features."""

    def __init__(self, num_angle: int = NUM_ANGLE, num_depth: int = NUM_DEPTH):
        super().__init__()
        self.conv_angle_feature = nn.Conv1d(256, 64, 1)
        self.conv_depth_feature = nn.Conv1d(256, 64, 1)
        self.conv_width_feature = nn.Conv1d(256, 64, 1)
        self.conv_score_feature = nn.Conv1d(256, 64, 1)
        self.global_interaction_module = AttentionModule(64)
        self.conv_angle = nn.Conv1d(64, num_angle + 1, 1)
        self.conv_depth = nn.Conv1d(64, num_depth + 1, 1)
        self.conv_width = nn.Conv1d(64, 1, 1)
        self.conv_score = nn.Conv1d(64, 6, 1)

    def forward(self, feats: torch.Tensor) -> dict:
        B, _, M = feats.shape
        parts = [conv(feats).permute(0, 2, 1).reshape(-1, 1, 64) for conv in
                 (self.conv_angle_feature, self.conv_depth_feature, self.conv_width_feature, self.conv_score_feature)]
        x = torch.cat(parts, dim=1)
        x = self.global_interaction_module(x, x, x)
        heads = (self.conv_angle, self.conv_depth, self.conv_width, self.conv_score)
        out = [head(x[:, i, :].view(B, M, 64).permute(0, 2, 1)) for i, head in enumerate(heads)]
        return {"grasp_angle_pred": out[0], "grasp_depth_pred": out[1], "grasp_width_pred": out[2],
                "grasp_score_pred": out[3]}


class EconomicGrasp(nn.Module):
    """The full network; ``forward`` takes one (N, 3) float32 camera-frame cloud.

    Args:
        seed_feat_dim, planes, init_dim: widths (upstream: 512, TDUNET_PLANES, 32);
            narrower ones only for small test fixtures.
        m_point: graspable seeds kept by furthest point sampling.
    """

    def __init__(self, seed_feat_dim: int = SEED_FEAT_DIM, planes=TDUNET_PLANES, init_dim: int = TDUNET_INIT_DIM,
                 num_view: int = NUM_VIEW, num_angle: int = NUM_ANGLE, num_depth: int = NUM_DEPTH,
                 m_point: int = M_POINT, voxel_size: float = VOXEL_SIZE,
                 graspness_threshold: float = GRASPNESS_THRESHOLD):
        super().__init__()
        self.m_point, self.voxel_size = m_point, voxel_size
        self.num_angle, self.graspness_threshold = num_angle, graspness_threshold
        self.backbone = TDUnet(3, seed_feat_dim, planes, init_dim)
        self.graspable = GraspableNet(seed_feat_dim)
        self.view = ViewNet(num_view, seed_feat_dim)
        self.cy_group = CylinderGrouping(seed_feat_dim)
        self.grasp_head = GraspHead(num_angle, num_depth)

    def voxelize(self, points: torch.Tensor) -> tuple[S.SparseTensor, torch.Tensor]:
        """Sparse input (all-ones features) and the voxel row of each point."""
        # torch's stubs omit numpy scalars; the float32 divisor is kept for its exact rounding
        grid = torch.floor(points.float() / np.float32(self.voxel_size)).to(torch.int64)  # type: ignore[operator]
        coords = torch.cat([torch.zeros(len(grid), 1, dtype=torch.int64), grid], dim=1)
        uniq, _, inverse = S.quantize(coords)
        feats = torch.ones(len(uniq), 3, dtype=points.dtype)
        return S.SparseTensor.from_coords(feats, uniq), inverse

    def forward(self, points: torch.Tensor, stages: dict | None = None) -> dict | None:
        """End points as upstream names them, or None when no point is graspable.

        ``stages`` (if given) also receives the backbone's sparse stages.
        """
        x, inverse = self.voxelize(points)
        vox = self.backbone(x, stages).F  # (V, C)
        # Upstream spreads the voxel features to the points first; the 1x1 head is per row, so
        # running it on the voxels and spreading its output gives the same numbers for less work.
        objectness, graspness = self.graspable(vox.T.unsqueeze(0))
        objectness, graspness = objectness[:, :, inverse], graspness[:, inverse]
        end = {"objectness_score": objectness, "graspness_score": graspness}
        if stages is not None:
            end["seed_features"] = vox[inverse].T.unsqueeze(0)
        mask = (torch.argmax(objectness, 1) == 1) & (graspness > self.graspness_threshold)
        end["graspable_mask"] = mask
        sel = mask[0]
        if not bool(sel.any()):
            return None if stages is None else end
        xyz = points[sel].unsqueeze(0).float()
        fps = pointops.furthest_point_sample(xyz, self.m_point)
        end["fps_idxs"] = fps
        xyz = pointops.gather_points(xyz.transpose(1, 2).contiguous(), fps).transpose(1, 2).contiguous()
        feats = vox[inverse[sel][fps[0]]].T.unsqueeze(0).contiguous()  # (1, C, M)
        end["xyz_graspable"] = xyz
        v = self.view(feats)
        end.update(view_score=v["view_score"], grasp_top_view_inds=v["view_inds"],
                   grasp_top_view_xyz=v["view_xyz"], grasp_top_view_rot=v["view_rot"])
        feats = feats + v["res"]
        group = self.cy_group(xyz, feats, v["view_rot"])
        end["group_features"] = group
        end.update(self.grasp_head(group))
        return end


def decode(end: dict, num_angle: int = NUM_ANGLE, max_width: float = GRASP_MAX_WIDTH) -> np.ndarray:
    """Upstream pred_decode for batch element 0 -> (M, 17) float32 GraspNet array.

    Score: the six score-class logits weighted by 0, 0.2, .., 1 and summed (as
    upstream, no softmax); angle ``argmax * pi / 12``; depth ``(argmax + 1) *
    1 cm``; width ``1.2 * pred / 10`` clipped to [0, 0.1]; height 2 cm;
    rotation from the approach ``-view`` and the angle.
    """
    center = end["xyz_graspable"][0].float()
    logits = end["grasp_score_pred"][0].float()
    levels = torch.tensor([0, 0.2, 0.4, 0.6, 0.8, 1]).view(-1, 1)
    score = (levels * logits).sum(0).view(-1, 1)
    angle = torch.argmax(end["grasp_angle_pred"][0], 0) * np.pi / num_angle
    depth = ((torch.argmax(end["grasp_depth_pred"][0], 0) + 1) * 0.01).view(-1, 1)
    width = torch.clamp(1.2 * end["grasp_width_pred"][0] / 10.0, min=0.0, max=max_width).view(-1, 1)
    rot = viewpoint_to_matrix(-end["grasp_top_view_xyz"][0].float(), angle).reshape(-1, 9)
    height = torch.full_like(score, GRASP_HEIGHT)
    obj = -torch.ones_like(score)
    return torch.cat([score, width, height, depth, rot, center, obj], dim=1).numpy().astype(np.float32)


def official_rename(key: str) -> str:
    """Official checkpoint key -> ours: the pre-rename ``rotation.`` head is ``view.``; the rest carry over."""
    return "view." + key[len("rotation."):] if key.startswith("rotation.") else key


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def random_state_dict(reference, seed: int = 0) -> dict:
    """Random weights for the names and shapes of ``reference`` (a state dict), reproducible per name.

    Each tensor draws from its own generator seeded by ``seed`` and the CRC of
    its name, so the same weights come out whatever the key order or the
    code that asks (upstream's model in the parity harness, ours in the
    tests). Kernels and weights ~ N(0, 1/fan_in), biases ~ N(0, 0.1^2),
    norm scales 1 + N(0, 0.1^2), running means N(0, 0.1^2), running
    variances U(0.5, 1.5).
    """
    import zlib

    out = {}
    for name, ref in reference.items():
        g = torch.Generator().manual_seed(int(seed) * 1_000_003 + zlib.crc32(name.encode()))
        shape = tuple(ref.shape)
        leaf = name.rsplit(".", 1)[-1]
        if leaf == "num_batches_tracked":
            t = torch.zeros(shape, dtype=ref.dtype)
        elif leaf == "running_var":
            t = 0.5 + torch.rand(shape, generator=g)
        elif leaf in ("running_mean", "bias"):
            t = 0.1 * torch.randn(shape, generator=g)
        elif leaf == "kernel":  # MinkowskiEngine [K^3, in, out] or [in, out]
            fan = ref.numel() // shape[-1]
            t = torch.randn(shape, generator=g) / math.sqrt(fan)
        elif leaf == "weight" and len(shape) >= 2:  # torch conv / linear [out, in, ...]
            fan = ref.numel() // shape[0]
            t = torch.randn(shape, generator=g) / math.sqrt(fan)
        elif leaf == "weight":  # batch / layer norm scale
            t = 1.0 + 0.1 * torch.randn(shape, generator=g)
        else:
            raise ValueError(f"no random rule for state-dict entry {name!r}")
        out[name] = t.to(ref.dtype)
    return out
