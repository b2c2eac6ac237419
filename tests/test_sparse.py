"""The pure-torch sparse convolution against a dense brute-force reference (conv3d on a grid)."""

import pytest
import torch

from grare_sim.nets import sparse as S


def dense_reference(coords: torch.Tensor, feats: torch.Tensor, kernel: torch.Tensor, kernel_size: int,
                    stride: int = 1, transposed: bool = False,
                    out_coords: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The same convolution by brute force over a dense grid (``torch.nn.functional.conv3d``), for tests.

    One batch, unit input stride, non-negative coordinates. Returns the output
    coordinates (``[M, 4]``, sorted) and features. For a transposed convolution
    ``out_coords`` names the finer coordinates to read out.
    """
    K = kernel_size
    cin, cout = kernel.shape[-2], kernel.shape[-1]
    # [K^3, in, out] with x fastest -> conv3d's [out, in, kx, ky, kz].
    w = kernel.reshape(K, K, K, cin, cout).permute(4, 3, 2, 1, 0)
    xyz = coords[:, 1:].long()
    size = [int(v) + K + 2 for v in xyz.max(0).values]
    grid = feats.new_zeros(1, cin, *size)
    grid[0, :, xyz[:, 0], xyz[:, 1], xyz[:, 2]] = feats.T
    F = torch.nn.functional
    if transposed:
        dense = F.conv_transpose3d(grid, w.transpose(0, 1), stride=stride)  # out[s*p + k] += in[p] W[k]
        oc = out_coords
        xyz_o = oc[:, 1:].long()
    elif stride == 1:
        dense = F.conv3d(grid, w, padding=K // 2)  # out[o] = sum_k in[o + k - K//2] W[k]
        oc = coords
        xyz_o = xyz
    else:
        dense = F.conv3d(grid, w, stride=stride)  # out[j] = sum_k in[s*j + k] W[k]  (even K)
        down = torch.div(coords[:, 1:], stride, rounding_mode="floor") * stride
        oc = torch.unique(torch.cat([coords[:, :1], down], dim=1), dim=0)
        xyz_o = oc[:, 1:].long() // stride
    order = torch.argsort(S.pack_keys(oc))
    oc, xyz_o = oc[order], xyz_o[order]
    return oc, dense[0][:, xyz_o[:, 0], xyz_o[:, 1], xyz_o[:, 2]].T


def _cloud(n=60, extent=9, seed=0):
    g = torch.Generator().manual_seed(seed)
    xyz = torch.randint(0, extent, (n, 3), generator=g)
    coords = torch.unique(torch.cat([torch.zeros(n, 1, dtype=torch.long), xyz], 1), dim=0)
    feats = torch.randn(len(coords), 4, generator=g, dtype=torch.float64)
    return coords, feats


def _sorted(t: S.SparseTensor):
    order = torch.argsort(S.pack_keys(t.C))
    return t.C[order], t.F[order]


def _conv(cin, cout, K, stride=1, transposed=False, seed=1):
    torch.manual_seed(seed)
    return S.SparseConv(cin, cout, K, stride=stride, transposed=transposed).double()


@pytest.mark.parametrize("K", [1, 3, 5])
def test_stride1_conv_matches_dense(K):
    coords, feats = _cloud()
    conv = _conv(4, 5, K)
    out = conv(S.SparseTensor.from_coords(feats, coords))
    kernel = conv.kernel.detach().reshape(K ** 3, 4, 5)
    oc, ref = dense_reference(coords, feats, kernel, K)
    c, f = _sorted(out)
    assert torch.equal(c, oc)
    torch.testing.assert_close(f, ref, rtol=1e-10, atol=1e-10)


def test_strided_and_transposed_conv_match_dense():
    coords, feats = _cloud(n=120, extent=12)
    x = S.SparseTensor.from_coords(feats, coords)
    down = _conv(4, 6, 2, stride=2)
    y = down(x)
    assert y.stride == 2
    oc, ref = dense_reference(coords, feats, down.kernel.detach(), 2, stride=2)
    c, f = _sorted(y)
    assert torch.equal(c, oc)
    assert torch.all(c[:, 1:] % 2 == 0)
    torch.testing.assert_close(f, ref, rtol=1e-10, atol=1e-10)

    up = _conv(6, 3, 2, stride=2, transposed=True, seed=2)
    z = up(y)
    assert z.stride == 1 and torch.equal(z.C, x.C)  # back onto the existing finer coordinates
    # Dense: scatter y onto the coarse grid (coordinate / 2), conv_transpose, read at the fine coordinates.
    yc, yf = _sorted(y)
    coarse = torch.cat([yc[:, :1], yc[:, 1:] // 2], 1)
    oc, ref = dense_reference(coarse, yf, up.kernel.detach(), 2, stride=2, transposed=True, out_coords=coords)
    c, f = _sorted(z)
    assert torch.equal(c, oc)
    torch.testing.assert_close(f, ref, rtol=1e-10, atol=1e-10)


def test_offset_order_is_x_fastest():
    # Two voxels, a feature only at the origin: the voxel at +x reads the origin through
    # displacement -x, i.e. k_x = 0, k_y = k_z = 1 -> k = 0 + 3 + 9 = 12 (z-fastest would give 4).
    coords = torch.tensor([[0, 0, 0, 0], [0, 1, 0, 0]])
    feats = torch.tensor([[1.0], [0.0]], dtype=torch.float64)
    conv = S.SparseConv(1, 1, 3).double()
    with torch.no_grad():
        conv.kernel.copy_(torch.arange(27, dtype=torch.float64).view(27, 1, 1))
    out = conv(S.SparseTensor.from_coords(feats, coords))
    assert out.F[1, 0].item() == 12.0
    assert out.F[0, 0].item() == 13.0  # centre tap
    assert S.kernel_offsets(3)[12].tolist() == [-1, 0, 0]


def test_negative_coordinates_floor_when_strided():
    coords = torch.tensor([[0, -1, -3, 2], [0, 0, -2, 3], [0, 1, 1, 1]])
    x = S.SparseTensor.from_coords(torch.ones(3, 2), coords)
    y = S.SparseConv(2, 2, 2, stride=2)(x)
    assert sorted(map(tuple, y.C.tolist())) == [(0, -2, -4, 2), (0, 0, -2, 2), (0, 0, 0, 0)]


def test_batches_do_not_mix():
    coords = torch.tensor([[0, 0, 0, 0], [1, 1, 0, 0]])
    feats = torch.tensor([[1.0], [0.0]])
    out = S.SparseConv(1, 1, 3)(S.SparseTensor.from_coords(feats, coords))
    assert out.F[1, 0].item() == 0.0


def test_quantize_matches_unique_rows():
    coords = torch.tensor([[0, 2, 1, 0], [0, -1, 0, 0], [0, 2, 1, 0], [1, 2, 1, 0]])
    uniq, first, inverse = S.quantize(coords)
    assert torch.equal(uniq[inverse], coords)
    assert first.tolist() == [1, 0, 3]


def test_bad_coordinates_are_refused():
    with pytest.raises(ValueError, match="unique"):
        S.CoordinateManager(torch.tensor([[0, 1, 1, 1], [0, 1, 1, 1]]))
    with pytest.raises(ValueError, match=r"\[N, 4\]"):
        S.CoordinateManager(torch.zeros(3, 3, dtype=torch.long))
    with pytest.raises(ValueError, match="must lie in"):
        S.pack_keys(torch.tensor([[0, 1 << 18, 0, 0]]))
    edge = torch.tensor([[0, (1 << 17) - 1, 0, 0]])  # in range, but its neighbours are not
    with pytest.raises(ValueError, match="must lie in"):
        S.SparseConv(1, 1, 3)(S.SparseTensor.from_coords(torch.ones(1, 1), edge))


def test_basic_block_and_cat_keep_names_and_coordinates():
    coords, feats = _cloud()
    x = S.SparseTensor.from_coords(feats.float(), coords)
    down = torch.nn.Sequential(S.SparseConv(4, 8, 1), S.SparseBatchNorm(8))
    block = S.BasicBlock(4, 8, downsample=down).eval()
    y = block(x)
    assert y.F.shape == (len(coords), 8) and torch.all(y.F >= 0)
    keys = set(block.state_dict())
    assert {"conv1.kernel", "norm1.bn.running_var", "downsample.0.kernel", "downsample.1.bn.weight"} <= keys
    assert block.downsample[0].kernel.shape == (4, 8)
    assert S.cat(y, x).F.shape == (len(coords), 12)
