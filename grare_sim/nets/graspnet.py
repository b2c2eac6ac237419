"""GraspNet-baseline (Fang et al., CVPR 2020) for inference, pure torch.

Written from the published architecture (graspnet/graspnet-baseline,
``models/``) with the module tree named as upstream's, so the published
``model_state_dict`` keys (162 tensors) load one to one:

* ``view_estimator.backbone``: PointNet++ with four set-abstraction layers
  (2048/1024/512/256 centres, radii 0.04/0.1/0.2/0.3 m, 64/32/16/16
  neighbours, grouped xyz divided by the radius) and two feature-propagation
  layers back to the 1024 seeds (256 channels).
* ``view_estimator.vpmodule`` (ApproachNet): per seed, objectness (2) and a
  score for each of 300 approach views on a Fibonacci sphere; the best view
  gives the approach.
* ``grasp_generator.crop`` (CloudCrop): per seed, 64 points of the input
  cloud in a cylinder of radius 0.05 m along the approach, from -0.02 m to
  each of the four depths 0.01-0.04 m, in the approach frame, through a
  shared MLP (3-64-128-256) and max-pooled.
* ``grasp_generator.operation`` (OperationNet): score, angle class and
  width for 12 in-plane angles x 4 depths; ``grasp_generator.tolerance``
  (ToleranceNet): the tolerance per angle and depth.
* :func:`pred_decode`: upstream's decode to GraspGroup rows.

Point ops are :mod:`grare_sim.nets.pointops`. ``torch.no_grad()`` and
``eval()`` are the caller's.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from . import pointops as P

#: demo.py / test.py settings of the published checkpoints.
NUM_POINTS = 20000
NUM_VIEW = 300
NUM_ANGLE = 12
NUM_DEPTH = 4
CYLINDER_RADIUS = 0.05
HMIN = -0.02
HMAX_LIST = (0.01, 0.02, 0.03, 0.04)
#: utils/loss_utils.py
GRASP_MAX_WIDTH = 0.1
GRASP_MAX_TOLERANCE = 0.05
#: models/backbone.py: (npoint, radius, nsample, mlp) of sa1..sa4.
SA_CONFIG = ((2048, 0.04, 64, (3, 64, 64, 128)), (1024, 0.1, 32, (128 + 3, 128, 128, 256)),
             (512, 0.2, 16, (256 + 3, 128, 128, 256)), (256, 0.3, 16, (256 + 3, 128, 128, 256)))


# --------------------------------------------------------------------------
# building blocks (named as pointnet2/pytorch_utils.py so the keys match)
# --------------------------------------------------------------------------
class _BN(nn.Sequential):
    """``bn.bn``: upstream wraps each BatchNorm in a Sequential named ``bn``."""

    def __init__(self, c: int):
        super().__init__()
        self.add_module("bn", nn.BatchNorm2d(c))


class _ConvBNReLU(nn.Sequential):
    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.add_module("conv", nn.Conv2d(cin, cout, 1, bias=False))
        self.add_module("bn", _BN(cout))
        self.add_module("activation", nn.ReLU(inplace=True))


class SharedMLP(nn.Sequential):
    """1x1 Conv2d + BatchNorm2d + ReLU per layer (``layer0``, ``layer1``, ...)."""

    def __init__(self, widths):
        super().__init__()
        for i in range(len(widths) - 1):
            self.add_module(f"layer{i}", _ConvBNReLU(widths[i], widths[i + 1]))


class SAModule(nn.Module):
    """Set abstraction: FPS centres, ball query, (xyz - centre) / radius [+ features], MLP, max-pool."""

    def __init__(self, npoint: int, radius: float, nsample: int, mlp):
        super().__init__()
        self.npoint, self.radius, self.nsample = npoint, radius, nsample
        self.mlp_module = SharedMLP(mlp)

    def forward(self, xyz, features=None):
        inds = P.furthest_point_sample(xyz, self.npoint)
        new_xyz = P.gather_points(xyz.transpose(1, 2).contiguous(), inds).transpose(1, 2).contiguous()
        idx = P.ball_query(self.radius, self.nsample, xyz, new_xyz)
        grouped = P.group_points(xyz.transpose(1, 2).contiguous(), idx)
        grouped = (grouped - new_xyz.transpose(1, 2).unsqueeze(-1)) / self.radius
        if features is not None:
            grouped = torch.cat([grouped, P.group_points(features, idx)], dim=1)
        out = self.mlp_module(grouped)
        out = F.max_pool2d(out, kernel_size=[1, out.size(3)]).squeeze(-1)
        return new_xyz, out, inds


class FPModule(nn.Module):
    """Feature propagation: inverse-distance weights of the three nearest known points, concat, MLP."""

    def __init__(self, mlp):
        super().__init__()
        self.mlp = SharedMLP(mlp)

    def forward(self, unknown, known, unknow_feats, known_feats):
        dist, idx = P.three_nn(unknown, known)
        recip = 1.0 / (dist + 1e-8)
        weight = recip / torch.sum(recip, dim=2, keepdim=True)
        interp = P.three_interpolate(known_feats, idx, weight)
        feats = torch.cat([interp, unknow_feats], dim=1) if unknow_feats is not None else interp
        return self.mlp(feats.unsqueeze(-1)).squeeze(-1)


class Backbone(nn.Module):
    """PointNet++ backbone (models/backbone.py, input_feature_dim=0)."""

    def __init__(self):
        super().__init__()
        for i, (npoint, radius, nsample, mlp) in enumerate(SA_CONFIG, start=1):
            setattr(self, f"sa{i}", SAModule(npoint, radius, nsample, mlp))
        self.fp1 = FPModule((512, 256, 256))
        self.fp2 = FPModule((512, 256, 256))

    def forward(self, xyz, end_points: dict):
        end_points["input_xyz"] = xyz
        feats = None
        cur = xyz
        for i in range(1, 5):
            cur, feats, inds = getattr(self, f"sa{i}")(cur, feats)
            end_points[f"sa{i}_inds"] = inds
            end_points[f"sa{i}_xyz"] = cur
            end_points[f"sa{i}_features"] = feats
        ep = end_points
        f = self.fp1(ep["sa3_xyz"], ep["sa4_xyz"], ep["sa3_features"], ep["sa4_features"])
        f = self.fp2(end_points["sa2_xyz"], end_points["sa3_xyz"], end_points["sa2_features"], f)
        end_points["fp2_features"] = f
        end_points["fp2_xyz"] = end_points["sa2_xyz"]
        end_points["fp2_inds"] = end_points["sa1_inds"][:, : f.shape[2]]
        return f, end_points["fp2_xyz"], end_points


# --------------------------------------------------------------------------
# views and rotations (utils/loss_utils.py semantics)
# --------------------------------------------------------------------------
def grasp_views(n: int = NUM_VIEW) -> torch.Tensor:
    """(n, 3) float32 Fibonacci-lattice views on the unit sphere (phi = (sqrt 5 - 1) / 2).

    Scalar float64 numpy per view, then float32, exactly as generate_grasp_views.
    """
    phi = (np.sqrt(5) - 1) / 2
    views = []
    for i in range(n):
        z = (2 * i + 1) / n - 1
        r = np.sqrt(1 - z ** 2)
        views.append([r * np.cos(2 * i * np.pi * phi), r * np.sin(2 * i * np.pi * phi), z])
    return torch.from_numpy(np.array(views).astype(np.float32))


def viewpoint_to_matrix(towards: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """(N, 3) approach vectors and (N,) in-plane angles -> (N, 3, 3) rotations (columns x = approach, y, z)."""
    x = towards
    ones = torch.ones(x.shape[0], dtype=x.dtype, device=x.device)
    zeros = torch.zeros_like(ones)
    y = torch.stack([-x[:, 1], x[:, 0], zeros], dim=-1)
    y[torch.norm(y, dim=-1) == 0, 1] = 1
    x = x / torch.norm(x, dim=-1, keepdim=True)
    y = y / torch.norm(y, dim=-1, keepdim=True)
    z = torch.cross(x, y, dim=-1)
    s, c = torch.sin(angle), torch.cos(angle)
    R1 = torch.stack([ones, zeros, zeros, zeros, c, -s, zeros, s, c], dim=-1).reshape(-1, 3, 3)
    R2 = torch.stack([x, y, z], dim=-1)
    return torch.matmul(R2, R1)


# --------------------------------------------------------------------------
# heads (models/modules.py)
# --------------------------------------------------------------------------
class ApproachNet(nn.Module):
    views: torch.Tensor  # a buffer (register_buffer), declared for the checker

    def __init__(self, num_view: int = NUM_VIEW, dim: int = 256):
        super().__init__()
        self.num_view = num_view
        self.conv1 = nn.Conv1d(dim, dim, 1)
        self.conv2 = nn.Conv1d(dim, 2 + num_view, 1)
        self.conv3 = nn.Conv1d(2 + num_view, 2 + num_view, 1)
        self.bn1 = nn.BatchNorm1d(dim)
        self.bn2 = nn.BatchNorm1d(2 + num_view)
        self.register_buffer("views", grasp_views(num_view), persistent=False)

    def forward(self, seed_xyz, seed_features, end_points: dict):
        B, S, _ = seed_xyz.shape
        f = F.relu(self.bn1(self.conv1(seed_features)))
        f = F.relu(self.bn2(self.conv2(f)))
        f = self.conv3(f)
        end_points["objectness_score"] = f[:, :2]
        view_score = f[:, 2:2 + self.num_view].transpose(1, 2).contiguous()
        end_points["view_score"] = view_score
        top_scores, top_inds = torch.max(view_score, dim=2)
        vp_xyz = self.views[top_inds]  # (B, S, 3)
        flat = vp_xyz.reshape(-1, 3)
        vp_rot = viewpoint_to_matrix(-flat, torch.zeros(flat.shape[0], dtype=flat.dtype)).view(B, S, 3, 3)
        end_points["grasp_top_view_inds"] = top_inds
        end_points["grasp_top_view_score"] = top_scores
        end_points["grasp_top_view_xyz"] = vp_xyz
        end_points["grasp_top_view_rot"] = vp_rot
        return end_points


def crop_max_features(mlp: nn.Module, pointcloud, seed_xyz, vp_rot, idxs) -> torch.Tensor:
    """(B, C, S, D) max-pooled MLP features of each seed's crops, each distinct point through the MLP once.

    Equal to upstream's group -> MLP over (S * D, nsample) -> max-pool: the
    MLP is pointwise and a point's rotated local xyz is the same in every
    depth crop of a seed (the crops share the cylinder axis), so each
    distinct (seed, point) is computed once (about 100 of the 256 slots) and
    every crop takes the max over its members; repeated slots (the padding)
    do not change a max.
    """
    B, S, ns = idxs[0].shape
    D = len(idxs)
    slots = torch.stack(idxs, dim=2).reshape(B, S, D * ns)
    srt, perm = slots.sort(dim=2)
    first = torch.ones_like(srt, dtype=torch.bool)
    first[..., 1:] = srt[..., 1:] != srt[..., :-1]
    bi, si, ki = torch.nonzero(first, as_tuple=True)  # distinct (b, s, point), row-major
    pi = srt[bi, si, ki]
    local = (pointcloud[bi, pi] - seed_xyz[bi, si]).unsqueeze(1)  # (P, 1, 3)
    local = torch.matmul(local, vp_rot[bi, si]).squeeze(1)  # rows p^T R: the approach frame
    feats = mlp(local.t().contiguous()[None, :, :, None])[0, :, :, 0].t().contiguous()  # (P, C): rows gather fast
    counts = first.sum(dim=2).reshape(-1)
    offset = (torch.cumsum(counts, 0) - counts).reshape(B, S, 1)
    uid_sorted = torch.cumsum(first, dim=2) - 1 + offset
    uid = torch.empty_like(uid_sorted).scatter_(2, perm, uid_sorted).reshape(B, S, D, ns)
    out = [feats[uid[:, :, d].reshape(-1)].reshape(B, S, ns, -1).amax(dim=2) for d in range(D)]
    return torch.stack(out, dim=3).permute(0, 2, 1, 3).contiguous()  # (B, C, S, D)


class CloudCrop(nn.Module):
    """Cylinder crops at each depth (CylinderQueryAndGroup, rotated local xyz), shared MLP, max-pool."""

    def __init__(self, nsample: int = 64, radius: float = CYLINDER_RADIUS, hmin: float = HMIN,
                 hmax_list=HMAX_LIST, widths=(3, 64, 128, 256)):
        super().__init__()
        self.nsample, self.radius, self.hmin, self.hmax_list = nsample, radius, hmin, tuple(hmax_list)
        self.mlps = SharedMLP(widths)

    def forward(self, seed_xyz, pointcloud, vp_rot):
        idxs = P.cylinder_query(self.radius, self.hmin, list(self.hmax_list), self.nsample, pointcloud, seed_xyz,
                                vp_rot)
        return crop_max_features(self.mlps, pointcloud, seed_xyz, vp_rot, idxs)


class _Head(nn.Module):
    def __init__(self, cout: int, cin: int = 256, mid: int = 128):
        super().__init__()
        self.conv1 = nn.Conv1d(cin, mid, 1)
        self.conv2 = nn.Conv1d(mid, mid, 1)
        self.conv3 = nn.Conv1d(mid, cout, 1)
        self.bn1 = nn.BatchNorm1d(mid)
        self.bn2 = nn.BatchNorm1d(mid)

    def run(self, vp_features):
        B, _, S, D = vp_features.shape
        f = vp_features.reshape(B, -1, S * D)
        f = F.relu(self.bn1(self.conv1(f)))
        f = F.relu(self.bn2(self.conv2(f)))
        return self.conv3(f).view(B, -1, S, D)


class OperationNet(_Head):
    def __init__(self, num_angle: int = NUM_ANGLE):
        super().__init__(3 * num_angle)
        self.num_angle = num_angle

    def forward(self, vp_features, end_points: dict):
        f = self.run(vp_features)
        a = self.num_angle
        end_points["grasp_score_pred"] = f[:, :a]
        end_points["grasp_angle_cls_pred"] = f[:, a:2 * a]
        end_points["grasp_width_pred"] = f[:, 2 * a:3 * a]
        return end_points


class ToleranceNet(_Head):
    def __init__(self, num_angle: int = NUM_ANGLE):
        super().__init__(num_angle)

    def forward(self, vp_features, end_points: dict):
        end_points["grasp_tolerance_pred"] = self.run(vp_features)
        return end_points


class _Stage1(nn.Module):
    def __init__(self):
        super().__init__()
        self.backbone = Backbone()
        self.vpmodule = ApproachNet()


class _Stage2(nn.Module):
    def __init__(self):
        super().__init__()
        self.crop = CloudCrop()
        self.operation = OperationNet()
        self.tolerance = ToleranceNet()


class GraspNet(nn.Module):
    """GraspNet-baseline at the published settings; ``forward`` returns upstream's ``end_points``."""

    def __init__(self):
        super().__init__()
        self.view_estimator = _Stage1()
        self.grasp_generator = _Stage2()

    def forward(self, point_clouds: torch.Tensor) -> dict:
        """``point_clouds``: (B, N, 3) float32 camera-frame points."""
        end_points = {"point_clouds": point_clouds}
        s1 = self.view_estimator
        feats, seed_xyz, end_points = s1.backbone(point_clouds, end_points)
        end_points = s1.vpmodule(seed_xyz, feats, end_points)
        s2 = self.grasp_generator
        vp = s2.crop(end_points["fp2_xyz"], end_points["input_xyz"], end_points["grasp_top_view_rot"])
        end_points["vp_features"] = vp
        end_points = s2.operation(vp, end_points)
        end_points = s2.tolerance(vp, end_points)
        return end_points


def pred_decode(end_points: dict) -> list:
    """Upstream's decode: per cloud a (K, 17) GraspGroup tensor of the seeds predicted as objects.

    Per seed: the angle class by argmax, then the depth (0.01-0.04 m) of the
    best score at that angle; width ``1.2 * pred`` clamped to [0, 0.1];
    score ``score * tolerance / 0.05``; height 0.02; object id -1.
    """
    out = []
    for i in range(len(end_points["point_clouds"])):
        objectness = end_points["objectness_score"][i].float()
        score = end_points["grasp_score_pred"][i].float()
        center = end_points["fp2_xyz"][i].float()
        approach = -end_points["grasp_top_view_xyz"][i].float()
        angle_cls = end_points["grasp_angle_cls_pred"][i]
        width = torch.clamp(1.2 * end_points["grasp_width_pred"][i], min=0, max=GRASP_MAX_WIDTH)
        tol = end_points["grasp_tolerance_pred"][i]

        a = torch.argmax(angle_cls, 0).unsqueeze(0)  # (1, S, D)
        angle = a.squeeze(0).float() / NUM_ANGLE * np.pi
        score = torch.gather(score, 0, a).squeeze(0)
        width = torch.gather(width, 0, a).squeeze(0)
        tol = torch.gather(tol, 0, a).squeeze(0)

        d = torch.argmax(score, 1, keepdim=True)  # (S, 1)
        depth = (d.float() + 1) * 0.01
        score = torch.gather(score, 1, d)
        angle = torch.gather(angle, 1, d)
        width = torch.gather(width, 1, d)
        tol = torch.gather(tol, 1, d)

        keep = torch.argmax(objectness, 0) == 1
        score, width, depth, approach = score[keep], width[keep], depth[keep], approach[keep]
        angle, center, tol = angle[keep], center[keep], tol[keep]
        score = score * tol / GRASP_MAX_TOLERANCE

        n = angle.size(0)
        rot = viewpoint_to_matrix(approach.view(n, 3), angle.view(n)).view(n, 9)
        height = 0.02 * torch.ones_like(score)
        obj = -1 * torch.ones_like(score)
        out.append(torch.cat([score, width, height, depth, rot, center, obj], dim=-1))
    return out
