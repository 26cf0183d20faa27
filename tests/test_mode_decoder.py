"""The shared multi-mode decoder: the sparse evaluation of the BEV value projection is the dense one."""

import torch
import torch.nn.functional as F

from mapworld.models.mode_decoder import WaypointBEVAttention, sample_projected


def test_sample_projected_equals_grid_sample_of_the_dense_convolution():
    torch.manual_seed(0)
    conv = torch.nn.Conv2d(16, 24, 3, padding=1)
    bev = torch.randn(3, 16, 9, 7)
    grid = torch.rand(3, 5, 8, 2) * 2.6 - 1.3  # a share of the points lies off the map
    grid[0, 0, :3] = torch.tensor([[-1.0, 1.0], [0.0, 0.0], [1.0, -1.0]])  # corners and centre exactly
    grid[1, 1] = grid[1, 0]  # repeated points share pixels
    dense = F.grid_sample(F.relu(conv(bev)), grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    sparse = sample_projected(conv, bev, grid)
    assert sparse.shape == dense.shape == (3, 24, 5, 8)
    assert torch.allclose(sparse, dense, atol=1e-5), (sparse - dense).abs().max()
    assert (dense[grid.abs().amax(-1)[:, None].expand_as(dense) > 1.2] == 0).all()  # off the map reads zero


def test_waypoint_attention_reads_the_same_in_training_and_in_eval():
    torch.manual_seed(0)
    attention = WaypointBEVAttention(32, 8, bev_range=32.0, dropout=0.0)
    torch.nn.init.normal_(attention.attention_weights.weight)  # zero-initialised: make the weights matter
    queries, bev = torch.randn(2, 4, 32), torch.randn(2, 32, 16, 16)
    points = torch.randn(2, 4, 8, 2) * 20
    dense = attention.train()(queries, points, bev)
    sparse = attention.eval()(queries, points, bev)
    assert torch.allclose(dense, sparse, atol=1e-5), (dense - sparse).abs().max()
    assert not torch.allclose(dense, queries)  # the read changed the queries
