"""Pure-torch stand-ins for the torch-cluster / torch-geometric ops cgn-pytorch uses.

cgn-pytorch 0.4.3 imports, at module level::

    from torch_geometric.nn import knn_interpolate, fps, radius, global_max_pool
    from torch_geometric.nn.conv import PointNetConv

and torch-geometric in turn needs the compiled ``torch_cluster`` wheel for
``fps`` / ``radius`` / ``knn``, which has no build for torch 2.13 on CPU. This
module re-implements exactly those five names in plain torch, with the
semantics of torch-cluster 1.6 / torch-geometric 2.x the checkpoint was
trained with:

* ``fps``: farthest point sampling, ``ceil(ratio * n)`` points per batch.
  torch-cluster starts from a random point (``random_start=True``); here the
  start is point 0 unless ``random_start`` gets a ``torch.Generator``, so a
  caller that shuffles its cloud with a seeded generator gets reproducible,
  still random, samples.
* ``radius``: for each query ``y`` the first ``max_num_neighbors`` points of
  ``x`` *in index order* with squared distance ``< r**2`` (the CUDA kernel's
  order; on a shuffled cloud that is a random subset of the ball).
* ``knn`` / ``knn_interpolate``: inverse squared distance weighting over the
  ``k`` nearest points (``knn_interpolate`` is torch-geometric's formula).
* ``PointNetConv``: max aggregation of ``local_nn([x_j, pos_j - pos_i])``,
  including torch-geometric's self-loop handling for bipartite graphs
  (remove edges with equal source/target index, then add ``(i, i)`` for
  ``i < min(n_src, n_dst)``), which the trained weights saw.

:func:`shimmed_imports` installs these as fake ``torch_geometric`` modules (and
stubs for the visualisation-only ``meshcat`` and ``importlib_resources``
imports) for the duration of an import, then restores ``sys.modules``.
"""

from __future__ import annotations

import contextlib
import importlib.resources
import math
import sys
import types

import numpy as np
import torch
from torch import Tensor

#: Query rows per block in the dense k-NN distance computations (memory:
#: rows * n_points * 4 bytes per temporary).
_BLOCK = 512
#: Cloud points per column chunk in :func:`_radius_dense`.
_CHUNK = 4096
#: Neighbours a k-d tree query returns before a ball counts as dense.
_KD_K = 192


def _batches(batch: Tensor | None, n: int, device) -> list[Tensor]:
    """Index tensors of each batch id (one batch when ``batch`` is None)."""
    if batch is None:
        return [torch.arange(n, device=device)]
    ids = torch.unique(batch)
    return [torch.nonzero(batch == b, as_tuple=True)[0] for b in ids]


def _pairs(x: Tensor, y: Tensor, batch_x: Tensor | None, batch_y: Tensor | None):
    """(x indices, y indices) per batch id present in ``batch_y``."""
    if batch_x is None or batch_y is None:
        return [(torch.arange(x.size(0), device=x.device), torch.arange(y.size(0), device=y.device))]
    return [(torch.nonzero(batch_x == b, as_tuple=True)[0], torch.nonzero(batch_y == b, as_tuple=True)[0])
            for b in torch.unique(batch_y)]


def _sqdist(a: Tensor, b: Tensor) -> Tensor:
    """(len(a), len(b)) squared Euclidean distances (matrix-product form)."""
    d2 = torch.addmm((b * b).sum(1)[None, :], a, b.T, alpha=-2.0)
    d2 += (a * a).sum(1)[:, None]
    return d2.clamp_(min=0.0)


def _fps_numpy(pts: np.ndarray, k: int, start: int) -> np.ndarray:
    """Farthest point sampling of ``k`` rows of (n, 3) ``pts``, from ``start``.

    A per-iteration numpy loop over separate coordinate columns: much faster
    than the same loop in torch on a busy 2-core CPU (dispatch overhead).
    """
    n = len(pts)
    cols = [np.ascontiguousarray(pts[:, j], dtype=np.float64) for j in range(3)]
    sel = np.empty(k, dtype=np.int64)
    mind = np.full(n, np.inf)
    tmp = np.empty(n)
    tmp2 = np.empty(n)
    cur = start
    for i in range(k):
        sel[i] = cur
        np.subtract(cols[0], cols[0][cur], out=tmp)
        np.multiply(tmp, tmp, out=tmp)
        for c in cols[1:]:
            np.subtract(c, c[cur], out=tmp2)
            np.multiply(tmp2, tmp2, out=tmp2)
            tmp += tmp2
        np.minimum(mind, tmp, out=mind)
        cur = int(mind.argmax())
    return sel


def fps(src: Tensor, batch: Tensor | None = None, ratio: float = 0.5,
        random_start: bool | torch.Generator = False, batch_size: int | None = None,
        ptr=None) -> Tensor:
    """Farthest point sampling; returns indices into ``src`` (long)."""
    del batch_size, ptr
    if isinstance(ratio, Tensor):
        ratio = float(ratio.reshape(-1)[0])
    out = []
    for idx in _batches(batch, src.size(0), src.device):
        pts = src[idx].detach().cpu().numpy()
        n = len(pts)
        # torch-cluster: k = ceil(n * ratio); guard against 2048.0000001.
        k = min(n, max(1, math.ceil(n * float(ratio) - 1e-6)))
        if isinstance(random_start, torch.Generator):
            start = int(torch.randint(n, (1,), generator=random_start))
        else:
            start = 0
        sel = torch.from_numpy(_fps_numpy(pts, k, start)).to(idx.device)
        out.append(idx[sel])
    return torch.cat(out)


def _radius_dense(py: Tensor, px: Tensor, r2: float, cap: int) -> tuple[Tensor, Tensor]:
    """First ``cap`` points of ``px`` in index order within the ball, for each row of ``py``.

    Scans ``px`` in column chunks and retires a query once it is full; meant
    for dense balls, which fill within a chunk or two.
    """
    rows, cols = [], []
    active = torch.arange(py.size(0))
    counts = torch.zeros(py.size(0), dtype=torch.int32)
    for c0 in range(0, px.size(0), _CHUNK):
        if active.numel() == 0:
            break
        mask = _sqdist(py[active], px[c0:c0 + _CHUNK]) < r2
        have = counts[active]
        sub = (torch.cumsum(mask, dim=1, dtype=torch.int32) + have[:, None]) <= cap
        mask &= sub
        rr, cc = torch.nonzero(mask, as_tuple=True)
        rows.append(active[rr])
        cols.append(cc + c0)
        counts[active] = have + torch.count_nonzero(mask, dim=1).to(torch.int32)
        active = active[counts[active] < cap]
    if not rows:
        return torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long)
    return torch.cat(rows), torch.cat(cols)


def radius(x: Tensor, y: Tensor, r: float, batch_x: Tensor | None = None,
           batch_y: Tensor | None = None, max_num_neighbors: int = 32,
           num_workers: int = 1, batch_size: int | None = None) -> Tensor:
    """Ball query: (2, E) long tensor of (index into ``y``, index into ``x``).

    A k-d tree returns the ``_KD_K`` nearest points of each query inside the
    ball; where that is the whole ball, the ``max_num_neighbors`` smallest
    indices are kept, and the (dense) balls that hold more points go through
    :func:`_radius_dense`. Same result as torch-cluster's CUDA kernel.
    """
    from scipy.spatial import cKDTree

    del num_workers, batch_size
    rows, cols = [], []
    cap = int(max_num_neighbors) if max_num_neighbors and max_num_neighbors > 0 else None
    for xi, yi in _pairs(x, y, batch_x, batch_y):
        px = x[xi].detach().float().cpu()
        py = y[yi].detach().float().cpu()
        n = px.size(0)
        if n == 0 or py.size(0) == 0:
            continue
        tree = cKDTree(px.numpy().astype(np.float64))
        qy = py.numpy().astype(np.float64)
        if cap is None:
            lists = tree.query_ball_point(qy, float(r), return_sorted=True)
            lens = np.fromiter((len(nb) for nb in lists), dtype=np.int64, count=len(lists))
            rr = np.repeat(np.arange(len(lists)), lens)
            cc = np.concatenate([np.asarray(nb, dtype=np.int64) for nb in lists]) if lens.sum() else rr
        else:
            k = min(_KD_K, n)
            _, nb = tree.query(qy, k=k, distance_upper_bound=float(r))
            nb = nb.reshape(len(qy), k)
            dense = nb[:, -1] < n if k < n else np.zeros(len(qy), dtype=bool)
            srt = np.sort(nb[~dense], axis=1)[:, :cap]
            ok = srt < n
            rr = np.repeat(np.flatnonzero(~dense), ok.sum(1))
            cc = srt[ok]
            if dense.any():
                drows = np.flatnonzero(dense)
                dr, dc = _radius_dense(py[torch.from_numpy(drows)], px, float(r) ** 2, cap)
                rr = np.concatenate([rr, drows[dr.numpy()]])
                cc = np.concatenate([cc, dc.numpy()])
        rr_t = torch.from_numpy(np.ascontiguousarray(rr, dtype=np.int64)).to(yi.device)
        cc_t = torch.from_numpy(np.ascontiguousarray(cc, dtype=np.int64)).to(xi.device)
        rows.append(yi[rr_t])
        cols.append(xi[cc_t])
    if not rows:
        e = torch.zeros(0, dtype=torch.long, device=x.device)
        return torch.stack([e, e])
    return torch.stack([torch.cat(rows), torch.cat(cols)]).to(x.device)


def knn(x: Tensor, y: Tensor, k: int, batch_x: Tensor | None = None,
        batch_y: Tensor | None = None, cosine: bool = False, num_workers: int = 1,
        batch_size: int | None = None) -> Tensor:
    """k nearest points of ``x`` for each ``y``: (2, E) of (y index, x index)."""
    del num_workers, batch_size
    if cosine:
        raise ValueError("cosine knn is not supported (cgn-pytorch does not use it)")
    rows, cols = [], []
    for xi, yi in _pairs(x, y, batch_x, batch_y):
        kk = min(k, xi.numel())
        if kk == 0:
            continue
        px = x[xi].float()
        for s in range(0, yi.numel(), _BLOCK):
            yq = yi[s:s + _BLOCK]
            d2 = _sqdist(y[yq].float(), px)
            nn_idx = torch.topk(d2, kk, dim=1, largest=False).indices
            rows.append(yq[:, None].expand(-1, kk).reshape(-1))
            cols.append(xi[nn_idx.reshape(-1)])
    if not rows:
        e = torch.zeros(0, dtype=torch.long, device=x.device)
        return torch.stack([e, e])
    return torch.stack([torch.cat(rows), torch.cat(cols)])


def knn_interpolate(x: Tensor, pos_x: Tensor, pos_y: Tensor, batch_x: Tensor | None = None,
                    batch_y: Tensor | None = None, k: int = 3, num_workers: int = 1) -> Tensor:
    """torch-geometric's inverse-squared-distance k-NN feature interpolation."""
    with torch.no_grad():
        y_idx, x_idx = knn(pos_x, pos_y, k, batch_x=batch_x, batch_y=batch_y)
        diff = pos_x[x_idx] - pos_y[y_idx]
        sq = (diff * diff).sum(dim=-1, keepdim=True)
        weights = 1.0 / torch.clamp(sq, min=1e-16)
    num = torch.zeros((pos_y.size(0), x.size(1)), dtype=x.dtype, device=x.device)
    num.index_add_(0, y_idx, x[x_idx] * weights)
    den = torch.zeros((pos_y.size(0), 1), dtype=weights.dtype, device=x.device)
    den.index_add_(0, y_idx, weights)
    return num / den


def global_max_pool(x: Tensor, batch: Tensor | None, size: int | None = None) -> Tensor:
    """Per-batch feature maximum, (n_batches, C)."""
    if batch is None:
        return x.max(dim=0, keepdim=True).values
    n = int(batch.max()) + 1 if size is None else size
    out = torch.zeros((n, x.size(1)), dtype=x.dtype, device=x.device)
    return out.scatter_reduce_(0, batch[:, None].expand(-1, x.size(1)), x, "amax", include_self=False)


class PointNetConv(torch.nn.Module):
    """torch-geometric's ``PointNetConv`` (max aggregation), same parameter names."""

    def __init__(self, local_nn=None, global_nn=None, add_self_loops: bool = True, **kwargs):
        super().__init__()
        if kwargs.get("aggr", "max") != "max":
            raise ValueError("only max aggregation is supported (what cgn-pytorch uses)")
        self.local_nn = local_nn
        self.global_nn = global_nn
        self.add_self_loops = add_self_loops

    def forward(self, x, pos, edge_index: Tensor) -> Tensor:
        if not isinstance(x, tuple):
            x = (x, None)
        if isinstance(pos, Tensor):
            pos = (pos, pos)
        src, dst = edge_index[0], edge_index[1]
        if self.add_self_loops:
            keep = src != dst
            src, dst = src[keep], dst[keep]
            loop = torch.arange(min(pos[0].size(0), pos[1].size(0)), device=src.device)
            src = torch.cat([src, loop])
            dst = torch.cat([dst, loop])
        msg = pos[0][src] - pos[1][dst]
        if x[0] is not None:
            msg = torch.cat([x[0][src], msg], dim=1)
        if self.local_nn is not None:
            msg = self.local_nn(msg)
        out = torch.zeros((pos[1].size(0), msg.size(1)), dtype=msg.dtype, device=msg.device)
        out.scatter_reduce_(0, dst[:, None].expand(-1, msg.size(1)), msg, "amax", include_self=False)
        if self.global_nn is not None:
            out = self.global_nn(out)
        return out


def _fake_modules() -> dict[str, types.ModuleType]:
    """Modules to place in ``sys.modules`` while cgn_pytorch is imported."""
    tg = types.ModuleType("torch_geometric")
    tg.__path__ = []  # a package, so submodule imports resolve through sys.modules
    nn = types.ModuleType("torch_geometric.nn")
    nn.__path__ = []
    conv = types.ModuleType("torch_geometric.nn.conv")
    for name in ("fps", "radius", "knn", "knn_interpolate", "global_max_pool"):
        setattr(nn, name, globals()[name])
    # attributes of modules made here at runtime: the checker knows no ModuleType attributes
    conv.PointNetConv = PointNetConv  # type: ignore[attr-defined]
    nn.PointNetConv = PointNetConv  # type: ignore[attr-defined]
    nn.conv = conv  # type: ignore[attr-defined]
    tg.nn = nn  # type: ignore[attr-defined]

    tc = types.ModuleType("torch_cluster")
    tc.fps, tc.radius, tc.knn = fps, radius, knn  # type: ignore[attr-defined]

    # Visualisation-only imports of cgn_pytorch (never called by the adapter).
    meshcat = types.ModuleType("meshcat")
    meshcat.__path__ = []
    geometry = types.ModuleType("meshcat.geometry")
    meshcat.geometry = geometry  # type: ignore[attr-defined]

    # cgn_pytorch.util.mesh_utils imports the importlib_resources backport.
    ilr = types.ModuleType("importlib_resources")
    ilr.files = importlib.resources.files  # type: ignore[attr-defined]

    return {
        "torch_geometric": tg, "torch_geometric.nn": nn, "torch_geometric.nn.conv": conv,
        "torch_cluster": tc, "meshcat": meshcat, "meshcat.geometry": geometry,
        "importlib_resources": ilr,
    }


@contextlib.contextmanager
def shimmed_imports():
    """Temporarily route cgn-pytorch's third-party imports to this module.

    The previous ``sys.modules`` entries (real packages, or nothing) are put
    back on exit, so other code importing torch_geometric later is unaffected;
    modules imported inside the block keep references to the shims.
    """
    fakes = _fake_modules()
    saved = {name: sys.modules.get(name) for name in fakes}
    sys.modules.update(fakes)
    try:
        yield
    finally:
        for name, mod in saved.items():
            if mod is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = mod
