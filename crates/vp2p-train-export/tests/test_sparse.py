"""Sparse operators over the plan against dense references."""

import numpy as np
import torch
import torch.nn.functional as F

from vp2p_train import bridge
from vp2p_train.sparse import DownConv3d, SubmanifoldConv3d, UpConv3d, scatter_mean, segment_mean, trilinear_devoxelize

SIZE = 0.5


def _grid_points(seed=0, n_vox=60, extent=6):
    """Points at the centres of random voxels of a small grid (and a few more inside them)."""
    rng = np.random.default_rng(seed)
    cells = np.unique(rng.integers(0, extent, size=(n_vox, 3)), axis=0)
    jitter = rng.uniform(0.1, 0.9, size=(cells.shape[0] * 3, 3))
    pts = (np.repeat(cells, 3, axis=0) + jitter) * SIZE
    return pts.astype(np.float32), cells


def _plan(pts, levels=2):
    opts = {"voxel_size_m": SIZE, "levels": levels, "trilinear_levels": list(range(levels)), "sa1_centers": 16,
            "sa1_neighbors": 4, "sa2_centers": 4, "sa2_neighbors": 4, "attention_neighbors": 2}
    return {k: torch.from_numpy(v) for k, v in bridge.build_plan(pts, opts).items()}


def _voxel_coords(pts, plan, level):
    """Integer coordinates of each voxel of a level, from its points (test oracle)."""
    size = np.float32(SIZE * 2**level)
    keys = np.floor(pts / size).astype(np.int64)
    idx = plan[f"v{level}_point_index"].numpy()
    v = plan[f"v{level}_segment_offsets"].shape[0] - 1
    coords = np.zeros((v, 3), np.int64)
    coords[idx] = keys
    assert (coords[idx] == keys).all()
    return coords


def _dense(feats, coords, extent):
    grid = torch.zeros(1, feats.shape[1], extent, extent, extent, dtype=feats.dtype)
    c = torch.from_numpy(coords)
    grid[0, :, c[:, 0], c[:, 1], c[:, 2]] = feats.T
    return grid


def test_submanifold_conv_equals_dense_conv3d():
    pts, _ = _grid_points()
    plan = _plan(pts)
    coords = _voxel_coords(pts, plan, 0)
    torch.manual_seed(0)
    x = torch.randn(coords.shape[0], 5, dtype=torch.float64)
    conv = SubmanifoldConv3d(5, 4).double()
    y = conv(x, plan["v0_neighbors"], (plan["v0_kmap_in"], plan["v0_kmap_out"], plan["v0_kmap_offsets"]))
    # The export form (one gather of the 27 neighbours, one product) gives the same sums.
    torch.testing.assert_close(conv(x, plan["v0_neighbors"]).detach(), y.detach(), rtol=1e-10, atol=1e-10)
    # Dense: weight [Cout x Cin x 3 x 3 x 3], kernel index (dx+1, dy+1, dz+1) = offset k.
    w = conv.weight.detach().reshape(3, 3, 3, 5, 4).permute(4, 3, 0, 1, 2)
    dense = F.conv3d(_dense(x, coords, 8), w, padding=1)
    c = torch.from_numpy(coords)
    ref = dense[0, :, c[:, 0], c[:, 1], c[:, 2]].T
    torch.testing.assert_close(y.detach(), ref, rtol=1e-10, atol=1e-10)
    # The kernel maps list the very same (in, out) pairs per offset.
    by_kmap = x @ conv.weight.detach()[13]
    for k in range(27):
        if k == 13:
            continue
        a, b = int(plan["v0_kmap_offsets"][k]), int(plan["v0_kmap_offsets"][k + 1])
        by_kmap = by_kmap.index_add(0, plan["v0_kmap_out"][a:b], x[plan["v0_kmap_in"][a:b]] @ conv.weight.detach()[k])
    torch.testing.assert_close(y.detach(), by_kmap, rtol=1e-10, atol=1e-10)


def test_down_and_up_conv_equal_dense_strided_convs():
    pts, _ = _grid_points(seed=1)
    plan = _plan(pts)
    fine, coarse = _voxel_coords(pts, plan, 0), _voxel_coords(pts, plan, 1)
    torch.manual_seed(1)
    x = torch.randn(fine.shape[0], 3, dtype=torch.float64)
    down = DownConv3d(3, 2).double()
    y = down(x, plan["down0_children"])
    # Slot (x&1)*4 + (y&1)*2 + (z&1) = kernel index of a 2x2x2 stride-2 convolution.
    w = down.weight.detach().reshape(2, 2, 2, 3, 2).permute(4, 3, 0, 1, 2)
    dense = F.conv3d(_dense(x, fine, 8), w, stride=2)
    c = torch.from_numpy(coarse)
    torch.testing.assert_close(y.detach(), dense[0, :, c[:, 0], c[:, 1], c[:, 2]].T, rtol=1e-10, atol=1e-10)
    up = UpConv3d(2, 3).double()
    z = up(y.detach(), plan["down0_parent"], plan["down0_slot"])
    wt = up.weight.detach().reshape(2, 2, 2, 2, 3).permute(3, 4, 0, 1, 2)  # [Cin x Cout x 2 x 2 x 2]
    dense_up = F.conv_transpose3d(_dense(y.detach(), coarse, 4), wt, stride=2)
    f = torch.from_numpy(fine)
    torch.testing.assert_close(z, dense_up[0, :, f[:, 0], f[:, 1], f[:, 2]].T, rtol=1e-10, atol=1e-10)


def test_scatter_mean():
    src = torch.tensor([[1.0], [3.0], [5.0]])
    out = scatter_mean(src, torch.tensor([0, 0, 2]), 3)
    torch.testing.assert_close(out, torch.tensor([[2.0], [0.0], [5.0]]))


def test_segment_mean_equals_scatter_mean_on_a_plan():
    pts, _ = _grid_points(seed=3)
    plan = _plan(pts)
    torch.manual_seed(3)
    src = (torch.randn(pts.shape[0], 6) * 50).requires_grad_(True)
    for level in (0, 1):
        idx = plan[f"v{level}_point_index"]
        ref = scatter_mean(src, idx, plan[f"v{level}_segment_offsets"].shape[0] - 1)
        got = segment_mean(src, plan[f"v{level}_point_order"], plan[f"v{level}_segment_offsets"])
        torch.testing.assert_close(got, ref, rtol=1e-5, atol=1e-5)
    got.sum().backward()
    assert src.grad is not None and torch.isfinite(src.grad).all()


def test_trilinear_reproduces_linear_fields_and_is_differentiable():
    rng = np.random.default_rng(2)
    # A dense block of voxels, so inner points have all 8 corners.
    pts = rng.uniform(0.0, 3.0, size=(800, 3)).astype(np.float32)
    plan = _plan(pts)
    coords = _voxel_coords(pts, plan, 0)
    centres = torch.from_numpy((coords + 0.5) * SIZE)
    a, b = torch.tensor([0.3, -1.2, 2.0], dtype=torch.float64), 0.7
    field = (centres @ a + b).unsqueeze(1)  # [V x 1]
    idx, w = plan["v0_trilinear_index"], plan["v0_trilinear_weight"].double()
    out = trilinear_devoxelize(field, idx, w)[:, 0]
    full = (idx < coords.shape[0]).all(1) & (w > 0).all(1)
    assert full.sum() > 100
    ref = torch.from_numpy(pts.astype(np.float64)) @ a + b
    torch.testing.assert_close(out[full], ref[full], rtol=0, atol=1e-5)
    # Missing corners: the sentinel row is zero and the weights renormalised (convex combination).
    torch.testing.assert_close(w.sum(1), torch.ones(w.shape[0], dtype=torch.float64), rtol=0, atol=1e-6)
    feats = torch.randn(coords.shape[0], 2, dtype=torch.float64, requires_grad=True)
    sub = idx[:40]
    assert torch.autograd.gradcheck(lambda f: trilinear_devoxelize(f, sub, w[:40]), (feats,))
