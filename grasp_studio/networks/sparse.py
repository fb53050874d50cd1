"""The paper's three networks computed only on occupied voxels (the default networks).

The same stages, widths, skips and blocks as :mod:`grasp_studio.networks.dense`, built from the
submanifold convolutions of :mod:`grasp_studio.networks.sparse_conv` (the layout of Graham,
Engelcke and van der Maaten's sparse U-Net):

* encoder: per level a block at the occupied voxels, then a strided 2×2×2 convolution
  (+ batch norm + ReLU) down to the coarser level, whose sites are the occupied children's
  parents; channels double per level;
* decoder: per level a transposed 2×2×2 convolution back onto that level's encoder sites,
  the skip (U-Net, Res-U-Net) concatenated, and a block;
* head: a linear map to one logit per site.

With ``dense_levels`` = d > 0 the d coarsest levels (d = 1: the bottleneck at 4³; d = 2: 8³
too) compute on every cell of their grid instead: the features of the occupied coarse sites are
spread over the whole grid (zeros elsewhere), the same layers then are ordinary dense
convolutions with zero padding, and on the way up the occupied cells are handed back to the
finer sparse level (the only cells its transposed convolution reads). A submanifold convolution
never passes information across empty space, nor sees the grid's border; at these levels the
network does both, where the grid has a few hundred cells. The weights are the same tensors
either way, so ``dense_levels`` is recorded in the checkpoint, not implied by its shapes.

Only occupied voxels get a prediction: the graspable labels of the dataset are a subset of the
occupied voxels, so an empty voxel is never graspable and its logit is :data:`EMPTY_LOGIT`.
``forward`` takes and returns dense grids, so the training, evaluation and prediction code is
the same for both kinds of network; the dense grid is only the interface.

Inference (eval mode with gradients off, as :class:`~grasp_studio.predict.Predictor` runs)
takes a shorter path with the same result to float rounding: each batch norm that follows a
convolution is folded into its weights and a bias, the others become one multiply-add, and a
residual block's shortcut is added in its second convolution's matrix product. The folded
weights are kept until a parameter or running statistic changes. Training, and evaluation with
gradients on, run the layers as written.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import torch
from torch import nn

from grasp_studio.errors import GraspStudioError
from grasp_studio.networks.base import DEFAULT_BASE_WIDTH, DEFAULT_LEVELS, PRIOR_LOGIT, GraspNet
from grasp_studio.networks.sparse_conv import (
    DownConv3d,
    SparseVoxels,
    SubmanifoldConv3d,
    UpConv3d,
    gather_from_every_cell,
    gather_matmul_inference,
    spread_to_every_cell,
)

# The logit of an empty voxel: probability ~1e-13, and no loss where the label is 0.
EMPTY_LOGIT = -30.0


def _inference(module: nn.Module) -> bool:
    """Whether ``module`` runs the folded inference path: eval mode, gradients off."""
    return not module.training and not torch.is_grad_enabled()


def _folded(module: nn.Module, build: Callable[[], Any]) -> Any:
    """``build()``'s tensors, kept on ``module`` until one of its parameters or buffers changes
    (another tensor, or its version counter moved by an in-place update)."""
    try:
        key = tuple(
            (t.data_ptr(), t._version)
            for t in itertools.chain(module.parameters(), module.buffers())
        )
    except RuntimeError:  # inference tensors have no version counter: nothing to key on
        return build()
    cached = module.__dict__.get("_folded_cache")
    if cached is None or cached[0] != key:
        cached = (key, build())
        module.__dict__["_folded_cache"] = cached
    return cached[1]


def _norm_affine(norm: nn.Module) -> tuple[torch.Tensor, torch.Tensor]:
    """An eval-mode ``BatchNorm1d`` as ``x * scale + shift``."""
    assert isinstance(norm, nn.BatchNorm1d)
    assert norm.running_mean is not None and norm.running_var is not None
    scale = norm.weight * torch.rsqrt(norm.running_var + norm.eps)
    return scale, norm.bias - norm.running_mean * scale


def _fold(weight: torch.Tensor, norm: nn.Module) -> tuple[torch.Tensor, torch.Tensor]:
    """(offsets, in, out) weights of a convolution followed by ``norm``, and the bias, as one."""
    scale, shift = _norm_affine(norm)
    return weight * scale, shift


class SparseBlock(nn.Module):
    """A block of two 3×3×3 submanifold convolutions; subclasses wire them."""

    def forward(self, features: torch.Tensor, sites: SparseVoxels) -> torch.Tensor:
        raise NotImplementedError


class SparsePlainBlock(SparseBlock):
    """Two conv + BN + ReLU layers, as the dense ``PlainBlock``."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.first = SubmanifoldConv3d(in_channels, out_channels)
        self.first_norm = nn.BatchNorm1d(out_channels)
        self.second = SubmanifoldConv3d(out_channels, out_channels)
        self.second_norm = nn.BatchNorm1d(out_channels)

    def forward(self, features: torch.Tensor, sites: SparseVoxels) -> torch.Tensor:
        if _inference(self):
            first, first_bias, second, second_bias = _folded(
                self,
                lambda: (
                    *_fold(self.first.weight, self.first_norm),
                    *_fold(self.second.weight, self.second_norm),
                ),
            )
            neighbours = sites.neighbours()
            x = gather_matmul_inference(features, neighbours, first, first_bias).relu_()
            return gather_matmul_inference(x, neighbours, second, second_bias).relu_()
        x = torch.relu(self.first_norm(self.first(features, sites)))
        return torch.relu(self.second_norm(self.second(x, sites)))


class SparsePreActivationBlock(SparseBlock):
    """BN-ReLU-conv-BN-ReLU-conv plus a shortcut (identity or a 1×1×1 projection), as the dense
    ``PreActivationResidualBlock`` of the shipped Res-U-Net.

    The network's first block takes the raw input, which on the occupied sites is the constant
    1: batch norm would turn it into zeros (its variance is 0) and blind the first convolution,
    so that block convolves its input directly (``normalize_input=False``). A dense network's
    input also holds the zeros of empty space, which is why its first unit can normalize.
    """

    def __init__(
        self, in_channels: int, out_channels: int, *, normalize_input: bool = True
    ) -> None:
        super().__init__()
        self.first_norm: nn.Module = (
            nn.BatchNorm1d(in_channels) if normalize_input else nn.Identity()
        )
        self.normalize_input = normalize_input
        self.first = SubmanifoldConv3d(in_channels, out_channels)
        self.second_norm = nn.BatchNorm1d(out_channels)
        self.second = SubmanifoldConv3d(out_channels, out_channels)
        self.shortcut: nn.Module = (
            nn.Identity()
            if in_channels == out_channels
            else nn.Linear(in_channels, out_channels, bias=False)
        )

    def _folded_weights(self) -> tuple[torch.Tensor | None, ...]:
        scale, shift = _norm_affine(self.first_norm) if self.normalize_input else (None, None)
        return (scale, shift, *_fold(self.first.weight, self.second_norm), self.second.weight)

    def forward(self, features: torch.Tensor, sites: SparseVoxels) -> torch.Tensor:
        if _inference(self):
            scale, shift, first, first_bias, second = _folded(self, self._folded_weights)
            activated = (
                features
                if scale is None or shift is None
                else torch.addcmul(shift, features, scale).relu_()
            )
            neighbours = sites.neighbours()
            x = gather_matmul_inference(activated, neighbours, first, first_bias).relu_()
            return gather_matmul_inference(x, neighbours, second, self.shortcut(features))
        activated = torch.relu(self.first_norm(features)) if self.normalize_input else features
        x = self.first(activated, sites)
        x = self.second(torch.relu(self.second_norm(x)), sites)
        return x + self.shortcut(features)


class SparseDown(nn.Module):
    """Strided 2×2×2 convolution + BN + ReLU onto the coarser level."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv = DownConv3d(channels, channels)
        self.norm = nn.BatchNorm1d(channels)

    def forward(self, features: torch.Tensor, sites: SparseVoxels) -> torch.Tensor:
        if _inference(self):
            weight, bias = _folded(self, lambda: _fold(self.conv.weight, self.norm))
            children = sites.coarser()[1]
            return gather_matmul_inference(features, children, weight, bias).relu_()
        return torch.relu(self.norm(self.conv(features, sites)))


class SparseGraspNet(GraspNet):
    """Shared sparse encoder/decoder skeleton; subclasses pick the block and the skips."""

    sparse = True
    uses_skips: bool
    block: type[SparseBlock]

    def __init__(
        self,
        *,
        base_width: int = DEFAULT_BASE_WIDTH,
        levels: int = DEFAULT_LEVELS,
        dropout: float = 0.0,
        dense_levels: int = 0,
    ) -> None:
        super().__init__(base_width=base_width, levels=levels, dropout=dropout)
        if not 0 <= dense_levels <= levels:
            raise GraspStudioError(
                f"dense_levels must be in [0, levels = {levels}] (the finest level stays "
                f"sparse), got {dense_levels}"
            )
        widths = self.widths
        self.dropout = dropout
        self.dense_levels = dense_levels
        self.encoder = nn.ModuleList()
        self.down = nn.ModuleList()
        in_channels = 1
        for width in widths[:-1]:
            # The first block sees the raw input, the constant 1 at every occupied site.
            first = in_channels == 1
            self.encoder.append(
                self.block(in_channels, width, normalize_input=False)
                if first and self.block is SparsePreActivationBlock
                else self.block(in_channels, width)
            )
            self.down.append(SparseDown(width))
            in_channels = width
        self.bottleneck = self.block(widths[-2], widths[-1])
        self.upsample = nn.ModuleList()
        self.decoder = nn.ModuleList()
        for level in reversed(range(levels)):
            self.upsample.append(UpConv3d(widths[level + 1], widths[level]))
            decoder_in = widths[level] * (2 if self.uses_skips else 1)
            self.decoder.append(self.block(decoder_in, widths[level]))
        self.head = nn.Linear(widths[0], 1)
        nn.init.constant_(self.head.bias, PRIOR_LOGIT)

    def _channel_dropout(self, features: torch.Tensor, sites: SparseVoxels) -> torch.Tensor:
        """Drop whole channels per grid, as ``Dropout3d`` does on a dense grid."""
        if not self.training or self.dropout == 0.0:
            return features
        keep = features.new_empty(sites.batch_size, features.shape[1]).bernoulli_(
            1.0 - self.dropout
        )
        return features * keep[sites.coordinates[:, 0]] / (1.0 - self.dropout)

    def forward_sparse(self, sites: SparseVoxels) -> torch.Tensor:
        """(N, 1) graspable logits at the occupied sites."""
        x = torch.ones(sites.n_sites, 1, device=sites.coordinates.device)
        first_dense = self.levels + 1 - self.dense_levels  # levels + 1: none
        levels = [sites]  # the active set each level computes on
        handover = sites  # the occupied sites of the first dense level
        skips = []
        for level, (stage, down) in enumerate(zip(self.encoder, self.down, strict=True)):
            if level == first_dense:
                handover = levels[-1]
                x, levels[-1] = spread_to_every_cell(x, handover)
            x = stage(x, levels[-1])
            skips.append(x)
            x = down(x, levels[-1])
            levels.append(levels[-1].coarser()[0])
        if first_dense == self.levels:
            handover = levels[-1]
            x, levels[-1] = spread_to_every_cell(x, handover)
        x = self._channel_dropout(self.bottleneck(x, levels[-1]), levels[-1])
        for level, up, stage, skip in zip(
            reversed(range(self.levels)), self.upsample, self.decoder, reversed(skips), strict=True
        ):
            if level + 1 == first_dense:
                x = gather_from_every_cell(x, handover)
            x = up(x, levels[level])
            if self.uses_skips:
                x = torch.cat([x, skip], dim=1)
            x = stage(x, levels[level])
        return self.head(x)

    def forward(self, occupancy: torch.Tensor) -> torch.Tensor:
        """Graspable logits (B, 1, R, R, R) for occupancy (B, 1, R, R, R); empty voxels get
        :data:`EMPTY_LOGIT`."""
        sites = SparseVoxels.from_dense(occupancy.float())
        if sites.n_sites == 0:
            return occupancy.new_full(occupancy.shape, EMPTY_LOGIT, dtype=torch.float32)
        return sites.to_dense(self.forward_sparse(sites), fill=EMPTY_LOGIT)


class SparseEncoderDecoder(SparseGraspNet):
    """Baseline 1, sparse: no connection from encoder to decoder."""

    architecture = "sparse-encdec"
    uses_skips = False
    block = SparsePlainBlock


class SparseUNet(SparseGraspNet):
    """Baseline 2, sparse: encoder stages concatenated into the decoder."""

    architecture = "sparse-unet"
    uses_skips = True
    block = SparsePlainBlock


class SparseResUNet(SparseGraspNet):
    """The Res-U-Net, sparse, with the shipped network's pre-activation residual units."""

    architecture = "sparse-resunet"
    uses_skips = True
    block = SparsePreActivationBlock
