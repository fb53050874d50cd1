"""The sparse layers against dense torch convolutions with the same weights, on the occupied
voxels of random grids: values and gradients, to float64 tolerance."""

from __future__ import annotations

import pytest
import torch
from torch.nn import functional

from grasp_studio.networks.sparse import SparsePreActivationBlock
from grasp_studio.networks.sparse_conv import (
    DownConv3d,
    SparseVoxels,
    SubmanifoldConv3d,
    UpConv3d,
    gather_from_every_cell,
    spread_to_every_cell,
)

IN, OUT = 3, 5


def _random_sites(seed: int, *, batch: int = 2, side: int = 8) -> SparseVoxels:
    generator = torch.Generator().manual_seed(seed)
    occupancy = (torch.rand(batch, 1, side, side, side, generator=generator) < 0.3).double()
    return SparseVoxels.from_dense(occupancy)


def _at_sites(dense: torch.Tensor, sites: SparseVoxels) -> torch.Tensor:
    b, x, y, z = sites.coordinates.unbind(1)
    return dense[b, :, x, y, z]


def _dense_kernel(weight: torch.Tensor, side: int, *, transposed: bool) -> torch.Tensor:
    """(offsets, in, out) sparse weights as the (out, in, k, k, k) / (in, out, k, k, k) kernel."""
    cells = weight if transposed else weight.transpose(1, 2)
    return cells.permute(1, 2, 0).reshape(*cells.shape[1:], side, side, side)


def _features(sites: SparseVoxels, channels: int, seed: int) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    features = torch.randn(sites.n_sites, channels, generator=generator, dtype=torch.float64)
    return features.requires_grad_()


def _compare(sparse_out: torch.Tensor, dense_out: torch.Tensor, inputs: list[torch.Tensor]):
    assert torch.allclose(sparse_out, dense_out, atol=1e-12)
    upstream = torch.randn_like(sparse_out)
    sparse_grads = torch.autograd.grad(sparse_out, inputs, upstream, retain_graph=True)
    dense_grads = torch.autograd.grad(dense_out, inputs, upstream)
    for ours, theirs in zip(sparse_grads, dense_grads, strict=True):
        assert torch.allclose(ours, theirs, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_submanifold_convolution_is_a_dense_convolution_at_the_occupied_voxels(seed: int) -> None:
    sites = _random_sites(seed)
    conv = SubmanifoldConv3d(IN, OUT).double()
    features = _features(sites, IN, seed)
    dense_in = sites.to_dense(features)
    dense = functional.conv3d(dense_in, _dense_kernel(conv.weight, 3, transposed=False), padding=1)
    _compare(conv(features, sites), _at_sites(dense, sites), [features, conv.weight])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_strided_convolution_is_a_dense_stride_2_convolution(seed: int) -> None:
    sites = _random_sites(seed)
    conv = DownConv3d(IN, OUT).double()
    features = _features(sites, IN, seed)
    dense = functional.conv3d(
        sites.to_dense(features), _dense_kernel(conv.weight, 2, transposed=False), stride=2
    )
    coarse = sites.coarser()[0]
    _compare(conv(features, sites), _at_sites(dense, coarse), [features, conv.weight])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_transposed_convolution_is_a_dense_transposed_convolution(seed: int) -> None:
    sites = _random_sites(seed)
    coarse = sites.coarser()[0]
    conv = UpConv3d(IN, OUT).double()
    with torch.no_grad():
        conv.bias.normal_()
    features = _features(coarse, IN, seed)
    dense = functional.conv_transpose3d(
        coarse.to_dense(features),
        _dense_kernel(conv.weight, 2, transposed=True),
        conv.bias,
        stride=2,
    )
    _compare(conv(features, sites), _at_sites(dense, sites), [features, conv.weight, conv.bias])


def test_coarser_sites_are_the_parents_of_the_occupied_voxels() -> None:
    occupancy = torch.zeros(1, 1, 4, 4, 4)
    occupancy[0, 0, 0, 0, 0] = occupancy[0, 0, 1, 1, 1] = occupancy[0, 0, 3, 2, 0] = 1
    coarse, children, _ = SparseVoxels.from_dense(occupancy).coarser()
    assert coarse.coordinates.tolist() == [[0, 0, 0, 0], [0, 1, 1, 0]]
    # Both fine voxels of the first parent, at child offsets 0 and 7; one of the second's.
    assert (children < 3).sum(1).tolist() == [2, 1]


def test_every_cell_rows_are_the_flat_indices() -> None:
    every = SparseVoxels.every_cell(2, 4)
    assert every.n_sites == 2 * 4**3
    assert torch.equal(every.flat_index(), torch.arange(every.n_sites))
    assert every.coarser()[0].n_sites == 2 * 2**3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_dense_level_is_a_dense_residual_block_with_zero_padding(seed: int) -> None:
    # Spread the occupied sites' features over the grid, run a pre-activation block (batch
    # norm over every cell, as a dense BatchNorm3d in training), hand the sites back: that is
    # the dense block on the zero-filled grid, read at the sites.
    sites = _random_sites(seed, side=4)
    block = SparsePreActivationBlock(IN, OUT).double().train()
    with torch.no_grad():
        for norm in (block.first_norm, block.second_norm):
            norm.weight.uniform_(0.5, 1.5)
            norm.bias.normal_()
    features = _features(sites, IN, seed)
    spread, every = spread_to_every_cell(features, sites)
    ours = gather_from_every_cell(block(spread, every), sites)

    def norm(x: torch.Tensor, module: torch.nn.Module) -> torch.Tensor:
        return functional.batch_norm(
            x, None, None, module.weight, module.bias, training=True, eps=module.eps
        )

    dense_in = sites.to_dense(features)
    x = torch.relu(norm(dense_in, block.first_norm))
    x = functional.conv3d(x, _dense_kernel(block.first.weight, 3, transposed=False), padding=1)
    x = torch.relu(norm(x, block.second_norm))
    x = functional.conv3d(x, _dense_kernel(block.second.weight, 3, transposed=False), padding=1)
    shortcut = block.shortcut.weight[:, :, None, None, None]
    dense = x + functional.conv3d(dense_in, shortcut)
    weights = [block.first.weight, block.second.weight, block.shortcut.weight]
    norms = [block.first_norm.weight, block.first_norm.bias, block.second_norm.bias]
    _compare(ours, _at_sites(dense, sites), [features, *weights, *norms])


@pytest.mark.parametrize("seed", [0, 1])
def test_down_and_up_between_dense_levels_are_dense_convolutions(seed: int) -> None:
    sites = _random_sites(seed, side=4)
    features = _features(sites, IN, seed)
    spread, every = spread_to_every_cell(features, sites)
    down = DownConv3d(IN, OUT).double()
    dense_in = sites.to_dense(features)
    dense_down = functional.conv3d(
        dense_in, _dense_kernel(down.weight, 2, transposed=False), stride=2
    )
    coarse = every.coarser()[0]
    _compare(down(spread, every), _at_sites(dense_down, coarse), [features, down.weight])
    up = UpConv3d(IN, OUT).double()
    coarse_features = _features(coarse, IN, seed + 10)
    dense_up = functional.conv_transpose3d(
        coarse.to_dense(coarse_features),
        _dense_kernel(up.weight, 2, transposed=True),
        up.bias,
        stride=2,
    )
    _compare(up(coarse_features, every), _at_sites(dense_up, every), [coarse_features, up.weight])
