"""The TDUnet backbone of EconomicGrasp (upstream backbone.py): a MinkUNet14-style sparse UNet.

Parameter names follow the official state dict (see :mod:`grare_sim.nets.economicgrasp`).
"""

from __future__ import annotations

from torch import nn

from . import sparse as S

# utils/arguments.py default of upstream.
SEED_FEAT_DIM = 512
# backbone.py TDUnet: INIT_DIM and PLANES.
TDUNET_INIT_DIM = 32
TDUNET_PLANES = (32, 64, 128, 256, 192, 192, 192, 192)


class TDUnet(nn.Module):
    """The sparse UNet backbone (TDUnet of backbone.py, one BasicBlock per stage), official names."""

    def __init__(self, in_channels: int = 3, out_channels: int = SEED_FEAT_DIM,
                 planes=TDUNET_PLANES, init_dim: int = TDUNET_INIT_DIM):
        super().__init__()
        P = tuple(planes)
        self.inplanes = init_dim
        self.conv0p1s1 = S.SparseConv(in_channels, init_dim, 5)
        self.bn0 = S.SparseBatchNorm(init_dim)
        self.conv1p1s2 = S.SparseConv(init_dim, init_dim, 2, stride=2)
        self.bn1 = S.SparseBatchNorm(init_dim)
        self.block1 = self._layer(P[0])
        self.conv2p2s2 = S.SparseConv(P[0], P[0], 2, stride=2)
        self.bn2 = S.SparseBatchNorm(P[0])
        self.block2 = self._layer(P[1])
        self.conv3p4s2 = S.SparseConv(P[1], P[1], 2, stride=2)
        self.bn3 = S.SparseBatchNorm(P[1])
        self.block3 = self._layer(P[2])
        self.conv4p8s2 = S.SparseConv(P[2], P[2], 2, stride=2)
        self.bn4 = S.SparseBatchNorm(P[2])
        self.block4 = self._layer(P[3])
        self.convtr4p16s2 = S.SparseConv(P[3], P[4], 2, stride=2, transposed=True)
        self.bntr4 = S.SparseBatchNorm(P[4])
        self.inplanes = P[4] + P[2]
        self.block5 = self._layer(P[4])
        self.convtr5p8s2 = S.SparseConv(P[4], P[5], 2, stride=2, transposed=True)
        self.bntr5 = S.SparseBatchNorm(P[5])
        self.inplanes = P[5] + P[1]
        self.block6 = self._layer(P[5])
        self.convtr6p4s2 = S.SparseConv(P[5], P[6], 2, stride=2, transposed=True)
        self.bntr6 = S.SparseBatchNorm(P[6])
        self.inplanes = P[6] + P[0]
        self.block7 = self._layer(P[6])
        self.convtr7p2s2 = S.SparseConv(P[6], P[7], 2, stride=2, transposed=True)
        self.bntr7 = S.SparseBatchNorm(P[7])
        self.inplanes = P[7] + init_dim
        self.block8 = self._layer(P[7])
        self.final = S.SparseConv(P[7], out_channels, 1, bias=True)
        self.relu = S.SparseReLU()

    def _layer(self, planes: int) -> nn.Sequential:
        # ResNetBase._make_layer with one block, stride 1: a 1x1 projection when widths differ.
        down = None
        if self.inplanes != planes:
            down = nn.Sequential(S.SparseConv(self.inplanes, planes, 1), S.SparseBatchNorm(planes))
        block = S.BasicBlock(self.inplanes, planes, downsample=down)
        self.inplanes = planes
        return nn.Sequential(block)

    def forward(self, x: S.SparseTensor, stages: dict | None = None) -> S.SparseTensor:
        """Features at the input coordinates; ``stages`` (if given) collects each stage's output."""
        def keep(name, t):
            if stages is not None:
                stages[name] = t
            return t

        r = self.relu
        p1 = keep("p1", r(self.bn0(self.conv0p1s1(x))))
        b1 = keep("b1p2", self.block1(r(self.bn1(self.conv1p1s2(p1)))))
        b2 = keep("b2p4", self.block2(r(self.bn2(self.conv2p2s2(b1)))))
        b3 = keep("b3p8", self.block3(r(self.bn3(self.conv3p4s2(b2)))))
        out = keep("b4p16", self.block4(r(self.bn4(self.conv4p8s2(b3)))))
        out = keep("b5p8", self.block5(S.cat(r(self.bntr4(self.convtr4p16s2(out))), b3)))
        out = keep("b6p4", self.block6(S.cat(r(self.bntr5(self.convtr5p8s2(out))), b2)))
        out = keep("b7p2", self.block7(S.cat(r(self.bntr6(self.convtr6p4s2(out))), b1)))
        out = keep("b8p1", self.block8(S.cat(r(self.bntr7(self.convtr7p2s2(out))), p1)))
        return keep("final", self.final(out))
