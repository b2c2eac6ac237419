"""Pure-torch point ops vs plain-loop references of the pointnet2 CUDA kernels' semantics."""

import numpy as np
import pytest
import torch

from grare_sim.nets import pointops as P


def _f(v):
    return np.float32(v)


def ref_fps(pts, m):
    """sampling_gpu.cu, one thread per index: tie -> the lower (k % block, k)."""
    n = len(pts)
    bs = P._block_size(n)
    temp = np.full(n, 1e10, np.float32)
    out = [0]
    old = 0
    for _ in range(1, m):
        best, besti = None, None
        for k in sorted(range(n), key=lambda k: (k % bs, k)):
            x2, y2, z2 = pts[k]
            if x2 * x2 + y2 * y2 + z2 * z2 <= _f(1e-3):
                continue
            d = (x2 - pts[old, 0]) ** 2 + (y2 - pts[old, 1]) ** 2 + (z2 - pts[old, 2]) ** 2
            temp[k] = min(np.float32(d), temp[k])
            if best is None or temp[k] > best:
                best, besti = temp[k], k
        old = 0 if besti is None else besti
        out.append(old)
    return np.array(out)


def ref_first_hits(hit, nsample):
    out = np.zeros(nsample, np.int64)
    cnt = 0
    for k, h in enumerate(hit):
        if h and cnt < nsample:
            if cnt == 0:
                out[:] = k
            out[cnt] = k
            cnt += 1
    return out


def _cloud(n, seed, scale=0.1):
    g = np.random.default_rng(seed)
    return (g.normal(size=(n, 3)) * scale + [0.0, 0.0, 0.5]).astype(np.float32)


def test_fps_matches_loop_with_near_origin_points_and_duplicates():
    pts = _cloud(700, 0)  # > 512: the block is 512 threads, ties fall by k % 512
    pts[3] = 0.0          # near origin: never picked
    pts[10] = [0.01, 0.01, 0.01]
    pts[600] = pts[88]    # exact duplicates: ties
    pts[650] = pts[88]
    idx = P.furthest_point_sample(torch.from_numpy(pts)[None], 64)[0].numpy()
    assert np.array_equal(idx, ref_fps(pts, 64))
    assert 3 not in idx[1:] and 10 not in idx[1:] and idx[0] == 0
    small = _cloud(20, 1)
    assert np.array_equal(P.furthest_point_sample(torch.from_numpy(small)[None], 20)[0].numpy(), ref_fps(small, 20))
    # all near origin: the kernel returns index 0 throughout
    zeros = np.zeros((30, 3), np.float32)
    assert not P.furthest_point_sample(torch.from_numpy(zeros)[None], 5).any()
    # batched = per cloud
    two = torch.from_numpy(np.stack([pts[:300], _cloud(300, 2)]))
    got = P.furthest_point_sample(two, 16)
    assert np.array_equal(got[1].numpy(), ref_fps(two[1].numpy(), 16))


def test_ball_query_first_hits_padding_and_empty():
    pts = _cloud(400, 3, 0.05)
    centres = np.concatenate([pts[:20], [[5.0, 5.0, 5.0]]]).astype(np.float32)  # last: no hit -> zeros
    r, ns = 0.03, 8
    got = P.ball_query(r, ns, torch.from_numpy(pts)[None], torch.from_numpy(centres)[None])[0].numpy()
    r2 = _f(r) * _f(r)
    for j, c in enumerate(centres):
        d2 = ((c[0] - pts[:, 0]) ** 2 + (c[1] - pts[:, 1]) ** 2) + (c[2] - pts[:, 2]) ** 2
        assert np.array_equal(got[j], ref_first_hits(d2 < r2, ns)), j
    assert not got[-1].any()
    counts = [(((c - pts) ** 2).sum(1) < r2).sum() for c in centres[:20]]
    assert min(counts) < ns < max(counts)  # both "fewer hits than n" and "more" occur


def _rot(g):
    q, _ = np.linalg.qr(g.normal(size=(3, 3)))
    return (q * np.sign(np.linalg.det(q))).astype(np.float32)


def test_cylinder_query_matches_loop_for_each_height():
    g = np.random.default_rng(4)
    pts = _cloud(500, 5, 0.04)
    centres = np.concatenate([pts[:15], [[9.0, 9.0, 9.0]]]).astype(np.float32)
    rot = np.stack([_rot(g) for _ in centres])
    hmaxs = [0.01, 0.02, 0.04]
    got = P.cylinder_query(0.02, -0.02, hmaxs, 16, torch.from_numpy(pts)[None], torch.from_numpy(centres)[None],
                           torch.from_numpy(rot)[None])
    single = P.cylinder_query(0.02, -0.02, 0.02, 16, torch.from_numpy(pts)[None], torch.from_numpy(centres)[None],
                              torch.from_numpy(rot)[None])
    assert torch.equal(single, got[1])
    for h, out in zip(hmaxs, got):
        for j, (c, R) in enumerate(zip(centres, rot)):
            r = R.reshape(9)
            hits = []
            for p in pts:
                x, y, z = p - c
                xr = r[0] * x + r[3] * y + r[6] * z
                yr = r[1] * x + r[4] * y + r[7] * z
                zr = r[2] * x + r[5] * y + r[8] * z
                hits.append(yr * yr + zr * zr < _f(0.02) * _f(0.02) and _f(-0.02) < xr < _f(h))
            assert np.array_equal(out[0, j].numpy(), ref_first_hits(hits, 16)), (h, j)
        assert not out[0, -1].any()


def test_three_nn_interpolate_and_grouping():
    unknown = _cloud(50, 6)
    known = _cloud(12, 7)
    known[5] = known[2]  # tie: the lower index first
    unknown[0] = known[2]
    dist, idx = P.three_nn(torch.from_numpy(unknown)[None], torch.from_numpy(known)[None])
    for j, u in enumerate(unknown):
        d = ((u[0] - known[:, 0]) ** 2 + (u[1] - known[:, 1]) ** 2) + (u[2] - known[:, 2]) ** 2
        order = sorted(range(len(known)), key=lambda k: (d[k], k))[:3]
        assert list(idx[0, j].numpy()) == order
        # float32 sums: torch's vector kernels may round once less (FMA) than numpy, so 1 ulp apart
        np.testing.assert_allclose(dist[0, j].numpy(), np.sqrt(d[order]).astype(np.float32), rtol=2.0**-22, atol=0)
    assert list(idx[0, 0, :2].numpy()) == [2, 5] and dist[0, 0, 0] == 0
    d2, i2 = P.three_nn(torch.from_numpy(unknown[:4])[None], torch.from_numpy(known[:2])[None])  # M < 3
    assert torch.isinf(d2[0, :, 2]).all() and (i2[0, :, 2] == 0).all()
    feats = torch.randn(1, 5, 12)
    w = torch.rand(1, 50, 3)
    out = P.three_interpolate(feats, idx, w)
    f = feats[0].numpy()
    for j in range(50):
        i, ww = idx[0, j].numpy(), w[0, j].numpy()
        assert np.allclose(out[0, :, j].numpy(), f[:, i[0]] * ww[0] + f[:, i[1]] * ww[1] + f[:, i[2]] * ww[2], atol=0)
    gi = torch.randint(0, 12, (1, 7, 4))
    grouped = P.group_points(feats, gi)
    assert torch.equal(grouped[0, :, 3, 2], feats[0, :, gi[0, 3, 2]])
    assert torch.equal(P.gather_points(feats, gi[:, :, 0])[0, :, 6], feats[0, :, gi[0, 6, 0]])


@pytest.mark.parametrize("n,expected", [(1, 1), (3, 2), (512, 512), (20000, 512), (300, 256)])
def test_block_size(n, expected):
    assert P._block_size(n) == expected


def test_cylinder_query_over_several_radii_equals_one_radius_at_a_time():
    g = np.random.default_rng(8)
    pts = torch.from_numpy(_cloud(600, 9, 0.05))[None]
    centres = pts[:, :40].contiguous()
    rot = torch.from_numpy(np.stack([_rot(g) for _ in range(40)]))[None]
    many = P.cylinder_query([0.01, 0.03], -0.02, [0.01, 0.04], 16, pts, centres, rot)
    for r, per_r in zip([0.01, 0.03], many):
        for h, got in zip([0.01, 0.04], per_r):
            assert torch.equal(got, P.cylinder_query(r, -0.02, h, 16, pts, centres, rot))
