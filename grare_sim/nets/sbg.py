"""Scale-Balanced-Grasp (Ma et al., CoRL 2022) for inference, pure torch.

Written from the published architecture (mahaoxiang822/Scale-Balanced-Grasp,
``models/graspnet.py`` ``GraspNet_MSCQ`` as ``test.py`` builds it, object
balanced sampling off) with upstream's module names, so the published
``model_state_dict`` loads one to one. GraspNet-baseline's layout
(:mod:`grare_sim.nets.graspnet`) with:

* ``view_estimator.backbone``: two set-abstraction layers (as GN's sa1, sa2)
  each followed by a point-transformer block over the 16 nearest centres
  (``transformer1`` 128 channels on the 2048 sa1 centres, ``transformer2``
  256 channels on the 1024 seeds); the seeds' features are the second
  block's output (no feature propagation).
* ``grasp_generator``: four cylinder crops of radius 0.02 / 0.04 / 0.06 /
  0.08 m (``crop1``..``crop4``; 0.25-1 x test.py's 0.08), their features
  concatenated and fused by ``fuse_multi_scale`` (1x1, 1024 -> 256), plus
  the seed features gated by ``gate_fusion`` (1x1 + sigmoid); then GN's
  operation and tolerance heads.
* :func:`pred_decode`: GN's decode with the score also multiplied by the
  softmax objectness.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from . import pointops as P
from .graspnet import (GRASP_MAX_TOLERANCE, GRASP_MAX_WIDTH, HMAX_LIST, HMIN, NUM_ANGLE, ApproachNet, CloudCrop,
                       OperationNet, SAModule, ToleranceNet, crop_max_features, viewpoint_to_matrix)

#: test.py: GraspNet_MSCQ(cylinder_radius=0.08); crops at 0.25, 0.5, 0.75 and 1 times it.
CYLINDER_RADIUS = 0.08
CROP_SCALES = (0.25, 0.5, 0.75, 1.0)
KNN = 16  # pct_zh.py TransformerBlock(..., k=16)


def square_distance(src: torch.Tensor, dst: torch.Tensor) -> torch.Tensor:
    """(B, N, M) squared distances, summed as pointnet2_util.square_distance does."""
    return torch.sum((src[:, :, None] - dst[:, None]) ** 2, dim=-1)


def index_points(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(B, N, C) points at (B, S[, K]) indices -> (B, S[, K], C)."""
    raw = idx.size()
    flat = idx.reshape(raw[0], -1)
    return torch.gather(points, 1, flat[..., None].expand(-1, -1, points.size(-1))).reshape(*raw, -1)


class TransformerBlock(nn.Module):
    """Point-transformer layer: vector attention over the k nearest points with a learned position encoding."""

    def __init__(self, d_points: int, d_model: int, k: int = KNN):
        super().__init__()
        self.fc1 = nn.Linear(d_points, d_model)
        self.fc2 = nn.Linear(d_model, d_points)
        self.fc_delta = nn.Sequential(nn.Linear(3, d_model), nn.ReLU(), nn.Linear(d_model, d_model))
        self.fc_gamma = nn.Sequential(nn.Linear(d_model, d_model), nn.ReLU(), nn.Linear(d_model, d_model))
        self.w_qs = nn.Linear(d_model, d_model, bias=False)
        self.w_ks = nn.Linear(d_model, d_model, bias=False)
        self.w_vs = nn.Linear(d_model, d_model, bias=False)
        self.k = k

    def forward(self, xyz, features):
        """xyz (B, N, 3), features (B, C, N) -> (B, C, N)."""
        feats = features.permute(0, 2, 1)
        knn = square_distance(xyz, xyz).argsort()[:, :, : self.k]  # the same sort as upstream: same neighbours
        knn_xyz = index_points(xyz, knn)
        x = self.fc1(feats)
        q, k, v = self.w_qs(x), index_points(self.w_ks(x), knn), index_points(self.w_vs(x), knn)
        pos = self.fc_delta(xyz[:, :, None] - knn_xyz)
        attn = self.fc_gamma(q[:, :, None] - k + pos)
        attn = F.softmax(attn / np.sqrt(k.size(-1)), dim=-2)
        res = torch.einsum("bmnf,bmnf->bmf", attn, v + pos)
        res = self.fc2(res) + feats
        return res.permute(0, 2, 1).contiguous()


class Backbone(nn.Module):
    """pct_zh.PointTransformerBackbone_light."""

    def __init__(self):
        super().__init__()
        self.sa1 = SAModule(2048, 0.04, 64, (3, 64, 64, 128))
        self.sa2 = SAModule(1024, 0.1, 32, (128 + 3, 128, 128, 256))
        self.transformer1 = TransformerBlock(128, 128)
        self.transformer2 = TransformerBlock(256, 256)

    def forward(self, xyz, end_points: dict):
        end_points["input_xyz"] = xyz
        xyz1, f, inds1 = self.sa1(xyz, None)
        f = self.transformer1(xyz1, f)
        end_points["sa1_inds"], end_points["sa1_xyz"], end_points["sa1_features"] = inds1, xyz1, f
        xyz2, f, inds2 = self.sa2(xyz1, f)
        end_points["sa2_inds"], end_points["sa2_xyz"], end_points["sa2_prefeatures"] = inds2, xyz2, f
        f = self.transformer2(xyz2, f)
        end_points["fp2_features"] = f
        end_points["fp2_xyz"] = xyz2
        end_points["fp2_inds"] = torch.gather(inds1, 1, inds2.long())
        return f, xyz2, end_points


class _Stage1(nn.Module):
    def __init__(self):
        super().__init__()
        self.backbone = Backbone()
        self.vpmodule = ApproachNet()


class _Stage2(nn.Module):
    def __init__(self):
        super().__init__()
        for i, s in enumerate(CROP_SCALES, start=1):
            setattr(self, f"crop{i}", CloudCrop(64, CYLINDER_RADIUS * s, HMIN, HMAX_LIST))
        self.operation = OperationNet()
        self.tolerance = ToleranceNet()
        self.fuse_multi_scale = nn.Conv1d(256 * len(CROP_SCALES), 256, 1)
        self.gate_fusion = nn.Sequential(nn.Conv1d(256, 256, 1), nn.Sigmoid())

    def forward(self, end_points: dict) -> dict:
        xyz, seeds, rot = end_points["input_xyz"], end_points["fp2_xyz"], end_points["grasp_top_view_rot"]
        mods = [getattr(self, f"crop{i}") for i in range(1, len(CROP_SCALES) + 1)]
        # one cylinder pass for the four radii (shared rotated coordinates), then each crop's features
        idxs = P.cylinder_query([m.radius for m in mods], HMIN, list(HMAX_LIST), mods[0].nsample, xyz, seeds, rot)
        crops = [crop_max_features(m.mlps, xyz, seeds, rot, ix) for m, ix in zip(mods, idxs)]
        B, _, S, D = crops[0].shape
        end_points["crop_features"] = crops
        fused = self.fuse_multi_scale(torch.cat(crops, dim=1).view(B, -1, S * D)).view(B, -1, S, D)
        seed = end_points["fp2_features"]
        gated = (self.gate_fusion(seed) * seed).unsqueeze(3).repeat(1, 1, 1, D)
        vp = fused + gated
        end_points["vp_features"] = vp
        end_points = self.operation(vp, end_points)
        return self.tolerance(vp, end_points)


class SBG(nn.Module):
    """Scale-Balanced-Grasp (GraspNet_MSCQ) at the published settings; returns upstream's ``end_points``."""

    def __init__(self):
        super().__init__()
        self.view_estimator = _Stage1()
        self.grasp_generator = _Stage2()

    def forward(self, point_clouds: torch.Tensor) -> dict:
        end_points = {"point_clouds": point_clouds}
        s1 = self.view_estimator
        feats, seed_xyz, end_points = s1.backbone(point_clouds, end_points)
        end_points = s1.vpmodule(seed_xyz, feats, end_points)
        return self.grasp_generator(end_points)


def pred_decode(end_points: dict) -> list:
    """Upstream SBG decode: GN's, with the score times the softmax objectness (K, 17) per cloud."""
    out = []
    for i in range(len(end_points["point_clouds"])):
        objectness = end_points["objectness_score"][i].float()
        score = end_points["grasp_score_pred"][i].float()
        center = end_points["fp2_xyz"][i].float()
        approach = -end_points["grasp_top_view_xyz"][i].float()
        angle_cls = end_points["grasp_angle_cls_pred"][i]
        width = torch.clamp(1.2 * end_points["grasp_width_pred"][i], min=0, max=GRASP_MAX_WIDTH)
        tol = end_points["grasp_tolerance_pred"][i]

        a = torch.argmax(angle_cls, 0).unsqueeze(0)
        angle = a.squeeze(0).float() / NUM_ANGLE * np.pi
        score = torch.gather(score, 0, a).squeeze(0)
        width = torch.gather(width, 0, a).squeeze(0)
        tol = torch.gather(tol, 0, a).squeeze(0)

        d = torch.argmax(score, 1, keepdim=True)
        depth = (d.float() + 1) * 0.01
        score = torch.gather(score, 1, d)
        angle = torch.gather(angle, 1, d)
        width = torch.gather(width, 1, d)
        tol = torch.gather(tol, 1, d)

        keep = torch.argmax(objectness, 0) == 1
        score = score * torch.softmax(objectness, dim=0)[1, :].unsqueeze(1)
        score, width, depth, approach = score[keep], width[keep], depth[keep], approach[keep]
        angle, center, tol = angle[keep], center[keep], tol[keep]
        score = score * tol / GRASP_MAX_TOLERANCE

        n = angle.size(0)
        rot = viewpoint_to_matrix(approach.view(n, 3), angle.view(n)).view(n, 9)
        height = 0.02 * torch.ones_like(score)
        obj = -1 * torch.ones_like(score)
        out.append(torch.cat([score, width, height, depth, rot, center, obj], dim=-1))
    return out
