"""Sparse 3D convolutions on occupied voxels, in plain torch.

A :class:`SparseVoxels` holds the active sites of a batch of grids at one resolution: their
coordinates, and a dense index map of the (padded) grid that turns every neighbour lookup into
one gather. At 32³ and below the map is small (a 16-grid batch at 32³: 16 × 34³ entries), so no
hash table is needed.

Three layers, as in Graham & van der Maaten's submanifold sparse convolutional networks:

* :class:`SubmanifoldConv3d`: 3×3×3, stride 1, outputs only at the input's active sites, so the
  active set does not dilate from layer to layer;
* :class:`DownConv3d`: 2×2×2, stride 2; a coarse site is active when any of its 8 children is;
* :class:`UpConv3d`: its transpose, back onto the finer level's active sites.

At the coarse levels a network may compute densely instead: :func:`spread_to_every_cell` puts
the sites' features on every cell of the grid (:meth:`SparseVoxels.every_cell`), where the same
layers are ordinary dense convolutions with zero padding, and :func:`gather_from_every_cell`
hands the occupied cells back.

Each is one gather of the neighbours' features into a (sites, offsets × channels) matrix and one
matrix product with the weights ("gather-GEMM"); a missing neighbour points at an appended zero
row. One large product per layer keeps the arithmetic efficient at these sizes; spconv 2.3's
CPU kernels were about twice as slow per layer here (``docs/networks.md``).

Weights are stored as (offsets, in, out) with offset ``k = 9 i + 3 j + l`` for the kernel cell
``(i, j, l)``, which is ``dense.weight[:, :, i, j, l].T`` of the equivalent ``nn.Conv3d``
(``ConvTranspose3d``: ``dense.weight[:, :, i, j, l]``), so tests compare them directly.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

SUBMANIFOLD_OFFSETS = 27
CHILD_OFFSETS = 8


@dataclass(eq=False)
class SparseVoxels:
    """Active sites of a batch of cubic grids at one resolution.

    Attributes:
        coordinates: (N, 4) int64 rows ``(batch, x, y, z)``, sorted (row-major), unique.
        resolution: Grid side length R at this level.
        batch_size: Number of grids B.
    """

    coordinates: torch.Tensor
    resolution: int
    batch_size: int
    _neighbours: torch.Tensor | None = field(default=None, repr=False)
    _children: tuple[SparseVoxels, torch.Tensor, torch.Tensor] | None = field(
        default=None, repr=False
    )

    @property
    def n_sites(self) -> int:
        """Number of active sites N."""
        return int(self.coordinates.shape[0])

    @classmethod
    def from_dense(cls, occupancy: torch.Tensor, *, threshold: float = 0.5) -> SparseVoxels:
        """The occupied voxels of a dense batch (B, 1, R, R, R) (or (B, R, R, R))."""
        grids = occupancy[:, 0] if occupancy.ndim == 5 else occupancy
        coordinates = torch.nonzero(grids > threshold)
        return cls(coordinates, int(grids.shape[-1]), int(grids.shape[0]))

    def flat_index(self, *, pad: int = 0) -> torch.Tensor:
        """Each site's index into a flattened (B, R + 2 pad, ...) grid, shifted by ``pad``."""
        side = self.resolution + 2 * pad
        b, x, y, z = self.coordinates.unbind(1)
        return ((b * side + x + pad) * side + y + pad) * side + z + pad

    def _numpy_coordinates(self) -> np.ndarray:
        # The tables are built in numpy: at these sizes a torch op's fixed cost is most of its
        # time, and the numpy tables took a third of the time (zero-copy on the CPU).
        return self.coordinates.detach().cpu().numpy()

    def _as_tensor(self, table: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(table).to(self.coordinates.device)

    def neighbours(self) -> torch.Tensor:
        """(N, 27) row of each 3×3×3 neighbour, N where it is not active (the zero row)."""
        if self._neighbours is None:
            side = self.resolution + 2
            b, x, y, z = self._numpy_coordinates().T
            centres = ((b * side + x + 1) * side + y + 1) * side + z + 1
            index_map = np.full(self.batch_size * side**3, self.n_sites, dtype=np.int64)
            index_map[centres] = np.arange(self.n_sites)
            self._neighbours = self._as_tensor(index_map[centres[:, None] + _neighbour_steps(side)])
        return self._neighbours

    def coarser(self) -> tuple[SparseVoxels, torch.Tensor, torch.Tensor]:
        """The level below (R / 2) and, per coarse site, the rows of its 8 children.

        Returns:
            The coarse sites; a (M, 8) table of child rows (N where a child is not active);
            and, per fine site, the row of its parent times 8 plus its child offset.
        """
        if self._children is None:
            side = self.resolution // 2
            b, x, y, z = self._numpy_coordinates().T
            parent_flat = ((b * side + (x >> 1)) * side + (y >> 1)) * side + (z >> 1)
            # A map of the coarse grid sorts and numbers the parents (as a unique would).
            occupied = np.zeros(self.batch_size * side**3, dtype=bool)
            occupied[parent_flat] = True
            unique_flat = np.flatnonzero(occupied)
            parent_row = (np.cumsum(occupied) - 1)[parent_flat]
            coarse_coordinates = np.stack(
                [
                    unique_flat // side**3,
                    unique_flat // side**2 % side,
                    unique_flat // side % side,
                    unique_flat % side,
                ],
                axis=1,
            )
            slot = parent_row * CHILD_OFFSETS + (x & 1) * 4 + (y & 1) * 2 + (z & 1)
            table = np.full(len(unique_flat) * CHILD_OFFSETS, self.n_sites, dtype=np.int64)
            table[slot] = np.arange(self.n_sites)
            coarse = SparseVoxels(self._as_tensor(coarse_coordinates), side, self.batch_size)
            self._children = (
                coarse,
                self._as_tensor(table.reshape(-1, CHILD_OFFSETS)),
                self._as_tensor(slot),
            )
        return self._children

    @classmethod
    def every_cell(
        cls, batch_size: int, resolution: int, device: torch.device | str = "cpu"
    ) -> SparseVoxels:
        """Every cell of ``batch_size`` grids of side ``resolution`` active, in row-major order,
        so a cell's row is its :meth:`flat_index`. A submanifold convolution on this set is a
        dense convolution with zero padding."""
        cells = np.indices((batch_size, resolution, resolution, resolution), dtype=np.int64)
        coordinates = np.ascontiguousarray(cells.reshape(4, -1).T)
        return cls(torch.from_numpy(coordinates).to(device), resolution, batch_size)

    def to_dense(self, features: torch.Tensor, *, fill: float = 0.0) -> torch.Tensor:
        """Scatter (N, C) features into a dense (B, C, R, R, R) grid, ``fill`` elsewhere."""
        channels = features.shape[1]
        dense = features.new_full(
            (self.batch_size * self.resolution**3, channels), fill, dtype=features.dtype
        )
        dense = dense.index_copy(0, self.flat_index(), features)
        side = self.resolution
        return dense.view(self.batch_size, side, side, side, channels).permute(0, 4, 1, 2, 3)


@functools.lru_cache(maxsize=8)
def _neighbour_steps(side: int) -> np.ndarray:
    """(27,) flat offsets of the 3×3×3 neighbours in a grid of ``side``³ (row-major)."""
    steps = np.arange(-1, 2)
    return (
        steps[:, None, None] * side**2 + steps[None, :, None] * side + steps[None, None, :]
    ).reshape(-1)


def _gather_columns(features: torch.Tensor, table: torch.Tensor) -> torch.Tensor:
    """(M, K × C): row m holds ``features[table[m, k]]`` for each k, zeros where it is N."""
    # index_select on the flat table is several times faster than advanced indexing.
    padded = torch.cat([features, features.new_zeros(1, features.shape[1])])
    return padded.index_select(0, table.reshape(-1)).view(table.shape[0], -1)


class _GatherMatmul(torch.autograd.Function):
    """``Σ_k features[table[:, k]] @ weight[k]`` whose input gradient is a gather too.

    Autograd's backward of an index is a scatter-add over every (site, offset) pair, which is
    slow on a CPU. The input gradient is instead computed by ``backward_input``, which each layer
    writes as a gather and a matrix product of its own (see :func:`gather_matmul`).
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: torch.autograd.function.FunctionCtx,
        features: torch.Tensor,
        table: torch.Tensor,
        weight: torch.Tensor,
        backward_input: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    ) -> torch.Tensor:
        columns = _gather_columns(features, table)
        ctx.save_for_backward(columns, weight)
        ctx.backward_input = backward_input  # type: ignore[attr-defined]
        return columns @ weight.flatten(0, 1)

    @staticmethod
    def backward(  # type: ignore[override]
        ctx: torch.autograd.function.FunctionCtx, grad_output: torch.Tensor
    ) -> tuple[torch.Tensor | None, None, torch.Tensor | None, None]:
        columns, weight = ctx.saved_tensors  # type: ignore[attr-defined]
        grad_features = grad_weight = None
        if ctx.needs_input_grad[2]:  # type: ignore[attr-defined]
            grad_weight = (columns.T @ grad_output).view_as(weight)
        if ctx.needs_input_grad[0]:  # type: ignore[attr-defined]
            grad_features = ctx.backward_input(grad_output, weight)  # type: ignore[attr-defined]
        return grad_features, None, grad_weight, None


def gather_matmul_inference(
    features: torch.Tensor,
    table: torch.Tensor,
    weight: torch.Tensor,
    bias: torch.Tensor | None = None,
) -> torch.Tensor:
    """(M, out) = bias + Σ_k features[table[:, k]] @ weight[k], without autograd's bookkeeping.

    The inference path (see :mod:`grasp_studio.networks.sparse`): ``bias`` is (out,) or an
    (M, out) term added in the same matrix product (a residual block's shortcut).
    """
    columns = _gather_columns(features, table)
    if bias is None:
        return columns @ weight.flatten(0, 1)
    return torch.addmm(bias, columns, weight.flatten(0, 1))


def gather_matmul(
    features: torch.Tensor,
    table: torch.Tensor,
    weight: torch.Tensor,
    backward_input: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
) -> torch.Tensor:
    """(M, out) = Σ_k features[table[:, k]] @ weight[k] (zeros where table is N).

    Args:
        features: (N, in) features.
        table: (M, K) rows of ``features``, N for none.
        weight: (K, in, out).
        backward_input: The gradient with respect to ``features`` given the gradient of the
            output and ``weight``; must equal the transpose of this map.
    """
    return _GatherMatmul.apply(features, table, weight, backward_input)  # type: ignore[no-any-return]


def _children_to_parents(
    coarse: torch.Tensor, weight: torch.Tensor, slot: torch.Tensor
) -> torch.Tensor:
    """Each fine site's ``coarse[parent] @ weight[child offset]``, for (8, in, out) weights.

    The transposed 2×2×2 convolution, and so also the input gradient of the strided one.
    """
    out_channels = weight.shape[2]
    # Each coarse site's 8 children at once: (M, in) @ (in, 8 × out).
    every_child = coarse @ weight.permute(1, 0, 2).reshape(weight.shape[1], -1)
    return every_child.view(-1, out_channels).index_select(0, slot)


def _kaiming(offsets: int, in_channels: int, out_channels: int) -> nn.Parameter:
    # The fan-in of the equivalent dense layer, as nn.Conv3d initialises it.
    bound = 1.0 / math.sqrt(offsets * in_channels)
    weight = torch.empty(offsets, in_channels, out_channels).uniform_(-bound, bound)
    return nn.Parameter(weight)


class SubmanifoldConv3d(nn.Module):
    """3×3×3 convolution evaluated only at the active sites (no bias: batch norm follows)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.weight = _kaiming(SUBMANIFOLD_OFFSETS, in_channels, out_channels)

    def forward(self, features: torch.Tensor, sites: SparseVoxels) -> torch.Tensor:
        """(N, out) features for (N, in) features at ``sites``."""
        neighbours = sites.neighbours()

        def backward_input(grad_output: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
            # The neighbour relation is symmetric: the transpose is the same convolution
            # with the kernel mirrored and each offset's matrix transposed.
            mirrored = weight.flip(0).transpose(1, 2)
            return _gather_columns(grad_output, neighbours) @ mirrored.flatten(0, 1)

        return gather_matmul(features, neighbours, self.weight, backward_input)


class DownConv3d(nn.Module):
    """2×2×2 convolution of stride 2: fine sites' features onto the coarser level."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.weight = _kaiming(CHILD_OFFSETS, in_channels, out_channels)

    def forward(self, features: torch.Tensor, sites: SparseVoxels) -> torch.Tensor:
        """(M, out) features at ``sites.coarser()[0]`` for (N, in) features at ``sites``."""
        _, children, slot = sites.coarser()

        def backward_input(grad_output: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
            # Every fine site is one child of one parent: the transpose is the up-sampling.
            return _children_to_parents(grad_output, weight.transpose(1, 2), slot)

        return gather_matmul(features, children, self.weight, backward_input)


class UpConv3d(nn.Module):
    """Transposed 2×2×2 convolution of stride 2: coarse features back onto the fine sites."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.weight = _kaiming(CHILD_OFFSETS, in_channels, out_channels)
        self.bias = nn.Parameter(torch.zeros(out_channels))

    def forward(self, coarse_features: torch.Tensor, fine_sites: SparseVoxels) -> torch.Tensor:
        """(N, out) features at ``fine_sites`` for (M, in) features at its coarser level."""
        _, _, slot = fine_sites.coarser()
        return _children_to_parents(coarse_features, self.weight, slot) + self.bias


def spread_to_every_cell(
    features: torch.Tensor, sites: SparseVoxels
) -> tuple[torch.Tensor, SparseVoxels]:
    """The sites' (N, C) features on every cell of their grids, zeros at the inactive cells,
    with that active set (:meth:`SparseVoxels.every_cell`): from here on the layers compute
    densely, so context crosses empty space."""
    every = SparseVoxels.every_cell(sites.batch_size, sites.resolution, sites.coordinates.device)
    spread = features.new_zeros(every.n_sites, features.shape[1])
    return spread.index_copy(0, sites.flat_index(), features), every


def gather_from_every_cell(features: torch.Tensor, sites: SparseVoxels) -> torch.Tensor:
    """The rows of ``sites`` from features on every cell of their grids: the inverse of
    :func:`spread_to_every_cell` on the sites, the hand-back to the sparse levels."""
    return features.index_select(0, sites.flat_index())
