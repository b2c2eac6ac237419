"""A small sparse 3-D convolution on plain torch ops (MinkowskiEngine's conventions).

Enough of MinkowskiEngine 0.5.4 to run a MinkUNet on a CPU without the compiled
engine: a sparse tensor that shares a coordinate manager with everything
derived from it, strided and transposed convolutions, batch norm, ReLU and
channel concatenation of tensors on the same coordinates.

Conventions kept from MinkowskiEngine (its src/kernel_region.hpp and
MinkowskiConvolution.py, checked numerically by ``benchmarks/parity_eg.py``):

* coordinates are integer rows ``(batch, x, y, z)``; a tensor at tensor stride
  ``s`` holds coordinates that are multiples of ``s``; striding maps ``c`` to
  ``floor(c / s') * s'``;
* a kernel of size ``K`` is a ``[K**3, in, out]`` parameter named ``kernel``
  (``[in, out]`` for ``K == 1``), the bias a ``(1, out)`` parameter;
* offset ``k`` runs x fastest: ``k_x = k % K``, ``k_y = (k // K) % K``,
  ``k_z = k // K**2``; its displacement is ``(k_a - K // 2) * dilation * s``
  for odd ``K`` and ``k_a * dilation * s`` for even ``K`` (``s`` the input
  tensor stride, or the output's for a transposed convolution);
* convolution: ``out[o] += in[o + d_k] @ W[k]`` over the output coordinates
  (the input's for stride 1, the strided unique set otherwise);
* transposed convolution: the strided convolution's pairs reversed, onto the
  finer coordinates that already exist in the manager (MinkowskiEngine's
  default ``expand_coordinates=False``): ``out[c] += in[p] @ W[k]`` for
  ``c = p + d_k``.

Neighbour lookup: coordinates are packed into one int64 key, sorted once per
coordinate set, and every offset is a ``searchsorted``; each kernel map is
cached in the manager, so the convolutions of one resolution share it.
"""

from __future__ import annotations

import torch
from torch import nn

#: Bits per spatial axis in a packed key: coordinates in [-2**17, 2**17), batch in [0, 2**9).
_AXIS_BITS = 18
_BATCH_LIMIT = 1 << (63 - 3 * _AXIS_BITS)
_AXIS_OFFSET = 1 << (_AXIS_BITS - 1)
_AXIS_MASK = (1 << _AXIS_BITS) - 1


def pack_keys(coords: torch.Tensor) -> torch.Tensor:
    """One int64 per ``(b, x, y, z)`` row, order-preserving in ``(b, x, y, z)``."""
    c = coords.to(torch.int64)
    spatial = c[:, 1:] + _AXIS_OFFSET
    if spatial.numel() and (int(spatial.min()) < 0 or int(spatial.max()) > _AXIS_MASK):
        raise ValueError(f"sparse coordinates must lie in [-{_AXIS_OFFSET}, {_AXIS_OFFSET}); "
                         f"got {int(c[:, 1:].min())}..{int(c[:, 1:].max())}")
    if c.numel() and (int(c[:, 0].min()) < 0 or int(c[:, 0].max()) >= _BATCH_LIMIT):
        raise ValueError(f"sparse batch indices must lie in [0, {_BATCH_LIMIT})")
    key = c[:, 0]
    for a in range(3):
        key = (key << _AXIS_BITS) | spatial[:, a]
    return key


def kernel_offsets(kernel_size: int, dilation: int = 1) -> torch.Tensor:
    """``[K**3, 3]`` integer displacements in MinkowskiEngine's order (x fastest), unit stride."""
    K = kernel_size
    k = torch.arange(K ** 3)
    idx = torch.stack([k % K, (k // K) % K, k // (K * K)], dim=1)
    if K % 2:
        idx = idx - K // 2
    return idx * dilation


def quantize(coords: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Unique integer rows as ``sparse_quantize`` gives them: ``(unique, first_index, inverse)``.

    ``unique[inverse]`` rebuilds the input rows; ``first_index`` picks one input
    row per unique row (the first, in input order).
    """
    keys = pack_keys(coords)
    uniq, inverse = torch.unique(keys, return_inverse=True)
    first = torch.full((len(uniq),), len(keys), dtype=torch.int64)
    first.scatter_reduce_(0, inverse, torch.arange(len(keys)), reduce="amin")
    return coords[first], first, inverse


class CoordinateManager:
    """Coordinate sets by tensor stride and the kernel maps between them."""

    def __init__(self, coords: torch.Tensor):
        coords = coords.to(torch.int64)
        if coords.ndim != 2 or coords.shape[1] != 4:
            raise ValueError(f"coordinates must be an [N, 4] (batch, x, y, z) tensor, got {tuple(coords.shape)}")
        keys = pack_keys(coords)
        if len(torch.unique(keys)) != len(keys):
            raise ValueError("coordinates must be unique rows (quantize them first)")
        self._coords: dict[int, torch.Tensor] = {1: coords}
        self._sorted: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
        self._maps: dict[tuple, list[tuple[torch.Tensor, torch.Tensor]]] = {}

    def coords(self, stride: int) -> torch.Tensor:
        if stride not in self._coords:
            raise ValueError(f"no coordinates at tensor stride {stride}; have {sorted(self._coords)}")
        return self._coords[stride]

    def strided(self, stride: int, factor: int) -> int:
        """Make (once) the coordinates at ``stride * factor`` from those at ``stride``; return the new stride."""
        new = stride * factor
        if new not in self._coords:
            c = self.coords(stride)
            down = torch.cat([c[:, :1], torch.div(c[:, 1:], new, rounding_mode="floor") * new], dim=1)
            self._coords[new] = torch.unique(down, dim=0)
        return new

    def _lookup(self, stride: int, keys: torch.Tensor) -> torch.Tensor:
        """Row index of each packed key at ``stride``, -1 where absent."""
        if stride not in self._sorted:
            own = pack_keys(self.coords(stride))
            order = torch.argsort(own)
            self._sorted[stride] = (own[order], order)
        skeys, order = self._sorted[stride]
        pos = torch.searchsorted(skeys, keys).clamp_(max=len(skeys) - 1)
        found = skeys[pos] == keys
        return torch.where(found, order[pos], torch.full_like(pos, -1))

    def kernel_map(self, in_stride: int, out_stride: int, kernel_size: int, dilation: int,
                   transposed: bool) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Per offset ``k``: ``(in_rows, out_rows)`` with ``out[out_rows] += in[in_rows] @ W[k]``."""
        key = (in_stride, out_stride, kernel_size, dilation, transposed)
        if key in self._maps:
            return self._maps[key]
        # The region is centred on the coarse side and steps at the fine stride.
        coarse, fine = (in_stride, out_stride) if transposed else (out_stride, in_stride)
        base = self.coords(coarse)
        offsets = kernel_offsets(kernel_size, dilation) * fine
        reach = int(offsets.abs().max())
        if len(base):  # range check of the farthest displaced corners, once
            lo, hi = base[:, 1:].min(0).values - reach, base[:, 1:].max(0).values + reach
            pack_keys(torch.cat([base[:1, :1].expand(2, 1), torch.stack([lo, hi])], dim=1))
        base_keys = pack_keys(base)
        # In range, a displacement adds to each packed field independently: add its packed value.
        weights = torch.tensor([1 << (2 * _AXIS_BITS), 1 << _AXIS_BITS, 1], dtype=torch.int64)
        deltas = (offsets.to(torch.int64) * weights).sum(1)
        pairs = []
        for delta in deltas:
            hit = self._lookup(fine, base_keys + delta)
            rows = torch.nonzero(hit >= 0).squeeze(1)
            pairs.append((rows, hit[rows]) if transposed else (hit[rows], rows))
        self._maps[key] = pairs
        return pairs


class SparseTensor:
    """Features ``[N, C]`` on the coordinates of ``manager`` at ``stride``."""

    def __init__(self, feats: torch.Tensor, manager: CoordinateManager, stride: int = 1):
        if feats.ndim != 2 or len(feats) != len(manager.coords(stride)):
            raise ValueError(f"features {tuple(feats.shape)} do not match {len(manager.coords(stride))} "
                             f"coordinates at stride {stride}")
        self.F = feats
        self.manager = manager
        self.stride = stride

    @classmethod
    def from_coords(cls, feats: torch.Tensor, coords: torch.Tensor) -> SparseTensor:
        return cls(feats, CoordinateManager(coords), 1)

    @property
    def C(self) -> torch.Tensor:
        return self.manager.coords(self.stride)

    def replace(self, feats: torch.Tensor) -> SparseTensor:
        return SparseTensor(feats, self.manager, self.stride)


def cat(*tensors: SparseTensor) -> SparseTensor:
    """Channel concatenation of tensors on the same coordinates (``ME.cat``)."""
    first = tensors[0]
    for t in tensors[1:]:
        if t.manager is not first.manager or t.stride != first.stride:
            raise ValueError("sparse cat needs tensors on the same coordinates")
    return first.replace(torch.cat([t.F for t in tensors], dim=1))


class SparseConv(nn.Module):
    """``ME.MinkowskiConvolution`` / ``MinkowskiConvolutionTranspose`` (3-D), same parameter layout."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1,
                 dilation: int = 1, bias: bool = False, transposed: bool = False):
        super().__init__()
        self.in_channels, self.out_channels = in_channels, out_channels
        self.kernel_size, self.stride, self.dilation = kernel_size, stride, dilation
        self.transposed = transposed
        shape = (in_channels, out_channels) if kernel_size == 1 else (kernel_size ** 3, in_channels, out_channels)
        self.kernel = nn.Parameter(torch.empty(shape))
        self.bias = nn.Parameter(torch.zeros(1, out_channels)) if bias else None
        # MinkowskiEngine's reset_parameters: uniform(+-1/sqrt(fan)).
        fan = (out_channels if transposed else in_channels) * kernel_size ** 3
        nn.init.uniform_(self.kernel, -fan ** -0.5, fan ** -0.5)

    def forward(self, x: SparseTensor) -> SparseTensor:
        if self.kernel_size == 1 and self.stride == 1:
            out = x.F @ self.kernel  # MinkowskiEngine's use_mm path
            out_stride = x.stride
        else:
            if self.transposed:
                if x.stride % self.stride:
                    raise ValueError(f"transposed stride {self.stride} does not divide tensor stride {x.stride}")
                out_stride = x.stride // self.stride
            else:
                out_stride = x.manager.strided(x.stride, self.stride)
            pairs = x.manager.kernel_map(x.stride, out_stride, self.kernel_size, self.dilation, self.transposed)
            W = self.kernel.view(-1, self.in_channels, self.out_channels)
            out = x.F.new_zeros(len(x.manager.coords(out_stride)), self.out_channels)
            for k, (src, dst) in enumerate(pairs):
                if len(src) == 0:
                    continue
                if len(src) == len(out) and len(src) == len(x.F) and _is_identity(src, dst):
                    out += x.F @ W[k]
                else:
                    out.index_add_(0, dst, x.F.index_select(0, src) @ W[k])
        if self.bias is not None:
            out = out + self.bias
        return SparseTensor(out, x.manager, out_stride)

    def extra_repr(self) -> str:
        kind = "transposed, " if self.transposed else ""
        return (f"{kind}{self.in_channels}->{self.out_channels}, kernel={self.kernel_size}, "
                f"stride={self.stride}, dilation={self.dilation}")


def _is_identity(src: torch.Tensor, dst: torch.Tensor) -> bool:
    n = len(src)
    ar = torch.arange(n)
    return bool(torch.equal(src, ar) and torch.equal(dst, ar))


class SparseBatchNorm(nn.Module):
    """``ME.MinkowskiBatchNorm``: a ``BatchNorm1d`` named ``bn`` over the feature rows."""

    def __init__(self, channels: int, eps: float = 1e-5, momentum: float = 0.1):
        super().__init__()
        self.bn = nn.BatchNorm1d(channels, eps=eps, momentum=momentum)

    def forward(self, x: SparseTensor) -> SparseTensor:
        return x.replace(self.bn(x.F))


class SparseReLU(nn.Module):
    def forward(self, x: SparseTensor) -> SparseTensor:
        return x.replace(torch.relu(x.F))


class BasicBlock(nn.Module):
    """MinkowskiEngine's ``modules.resnet_block.BasicBlock`` (expansion 1), same names."""

    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1, dilation: int = 1,
                 downsample: nn.Module | None = None, bn_momentum: float = 0.1):
        super().__init__()
        self.conv1 = SparseConv(inplanes, planes, 3, stride=stride, dilation=dilation)
        self.norm1 = SparseBatchNorm(planes, momentum=bn_momentum)
        self.conv2 = SparseConv(planes, planes, 3, stride=1, dilation=dilation)
        self.norm2 = SparseBatchNorm(planes, momentum=bn_momentum)
        self.relu = SparseReLU()
        self.downsample = downsample

    def forward(self, x: SparseTensor) -> SparseTensor:
        out = self.relu(self.norm1(self.conv1(x)))
        out = self.norm2(self.conv2(out))
        residual = self.downsample(x) if self.downsample is not None else x
        return out.replace(torch.relu(out.F + residual.F))


__all__ = ["SparseTensor", "CoordinateManager", "SparseConv", "SparseBatchNorm", "SparseReLU", "BasicBlock",
           "cat", "quantize", "pack_keys", "kernel_offsets"]
