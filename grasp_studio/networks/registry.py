"""The networks by name: :func:`build_network` constructs one from the name checkpoints record."""

from __future__ import annotations

from torch import nn

from grasp_studio.errors import GraspStudioError
from grasp_studio.networks.base import DEFAULT_BASE_WIDTH, DEFAULT_LEVELS, GraspNet
from grasp_studio.networks.dense import EncoderDecoder, ResUNet, ResUNetPreActivation, UNet
from grasp_studio.networks.names import ARCHITECTURES, Architecture
from grasp_studio.networks.sparse import (
    SparseEncoderDecoder,
    SparseGraspNet,
    SparseResUNet,
    SparseUNet,
)

NETWORKS: dict[Architecture, type[GraspNet]] = {
    "sparse-resunet": SparseResUNet,
    "sparse-unet": SparseUNet,
    "sparse-encdec": SparseEncoderDecoder,
    "resunet-pre": ResUNetPreActivation,
    "resunet": ResUNet,
    "unet": UNet,
    "encdec": EncoderDecoder,
}


def build_network(
    architecture: Architecture,
    *,
    base_width: int = DEFAULT_BASE_WIDTH,
    levels: int = DEFAULT_LEVELS,
    dropout: float = 0.0,
    dense_levels: int = 0,
) -> GraspNet:
    """Construct one of the networks by name.

    Args:
        architecture: One of :data:`ARCHITECTURES`.
        base_width: Channels of the first stage (doubled per level).
        levels: Down-sampling stages.
        dropout: Channel dropout after the bottleneck (training only).
        dense_levels: Sparse networks: how many of the coarsest levels compute on every cell
            of their grid (see :mod:`grasp_studio.networks.sparse`); 0 for a dense network.

    Raises:
        GraspStudioError: for an unknown architecture name, non-positive widths or levels, a
            dropout outside [0, 1), or ``dense_levels`` out of range or set on a dense network.
    """
    if architecture not in NETWORKS:
        raise GraspStudioError(
            f"unknown architecture {architecture!r}; choose one of {', '.join(ARCHITECTURES)}"
        )
    network = NETWORKS[architecture]
    if issubclass(network, SparseGraspNet):
        return network(
            base_width=base_width, levels=levels, dropout=dropout, dense_levels=dense_levels
        )
    if dense_levels:
        raise GraspStudioError(
            f"dense_levels applies to the sparse networks; {architecture} is dense throughout"
        )
    return network(base_width=base_width, levels=levels, dropout=dropout)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
