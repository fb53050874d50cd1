"""The paper's three 3D networks: encoder-decoder, U-Net and Res-U-Net.

All three map a (B, 1, 32, 32, 32) occupancy grid to (B, 1, 32, 32, 32) graspable-voxel logits.
They share one layout so that the comparison is about the skip connections and the blocks, not
about size:

* encoder: ``levels`` stages at 32³, 16³, 8³ (then a bottleneck at 4³), each stage a block of
  3×3×3 conv + batch norm + ReLU, followed by 2×2×2 max-pooling; channels double per stage;
* decoder: per stage, 2× up-sampling (transposed conv) and a block;
* head: 1×1×1 conv (+ sigmoid, applied by :meth:`GraspNet.probabilities`);
* optional channel dropout after the bottleneck, "at the end of the contracting path" as in the
  original U-Net (Ronneberger et al. 2015); it has no weights, so checkpoints load either way;
* optional coordinate channels (``coordinate_channels``, off by default): the height and the
  distance from the grid's vertical centre line are appended to the occupancy as two more
  input channels (CoordConv, Liu et al. 2018). The labels depend on where a part sits (a
  chair's top rail, a lamp's lower-middle stem), which a convolution otherwise only learns from
  the zero padding at the borders. Both are unchanged by the top-view symmetries and by any
  yaw, so the augmentation stays valid.

The differences, as in the paper:

* ``EncoderDecoder``: no connection from encoder to decoder;
* ``UNet``: each encoder stage's output is concatenated to the decoder stage of the same size;
* ``ResUNet``: the U-Net with every block made residual (two convs plus an identity / 1×1×1
  projection shortcut, He et al.);
* ``ResUNetPreActivation`` (``resunet-pre``): the same with pre-activation units (batch norm
  and ReLU before each conv, nothing after the sum: He et al.'s "identity mappings", the unit
  of Zhang et al.'s deep residual U-Net). The paper does not say which unit it used.

``forward`` returns logits rather than probabilities: binary cross-entropy on logits is the
numerically stable form, which matters under bf16 autocast.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

from grasp_studio.errors import GraspStudioError
from grasp_studio.voxelize import GRID_RESOLUTION

Architecture = Literal["resunet", "unet", "encdec", "resunet-pre"]
ARCHITECTURES: tuple[Architecture, ...] = ("resunet", "unet", "encdec", "resunet-pre")
DEFAULT_BASE_WIDTH = 16
DEFAULT_LEVELS = 3
# Each level halves the grid: the training grid (32³) admits five, down to 1³.
MAX_LEVELS = GRID_RESOLUTION.bit_length() - 1
PRIOR_LOGIT = -5.8  # logit of 0.003
COORDINATE_CHANNELS = 2  # height, distance from the vertical centre line


def grid_coordinates(occupancy: torch.Tensor) -> torch.Tensor:
    """The two coordinate channels (B, 2, X, Y, Z) for a batch of grids (B, 1, X, Y, Z).

    Channel 0 is the height, from -1 (lowest slice, z index 0) to 1 (top slice); channel 1 the
    distance from the vertical line through the grid's centre, 0 there and 1 at the corners.
    The centre is the grid's geometric centre ((R - 1) / 2), about which the top-view
    symmetries turn the grid, so channel 1 is exactly invariant under them.
    """
    *_, size_x, size_y, size_z = occupancy.shape
    options = {"device": occupancy.device, "dtype": occupancy.dtype}
    x = torch.linspace(-1.0, 1.0, size_x, **options)[:, None, None]
    y = torch.linspace(-1.0, 1.0, size_y, **options)[None, :, None]
    height = torch.linspace(-1.0, 1.0, size_z, **options)[None, None, :]
    radius = torch.sqrt((x**2 + y**2) / 2.0)
    shape = (size_x, size_y, size_z)
    channels = torch.stack([height.expand(shape), radius.expand(shape)])
    return channels.expand(occupancy.shape[0], -1, -1, -1, -1)


def _conv_bn_relu(in_channels: int, out_channels: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv3d(in_channels, out_channels, kernel_size=3, padding=1, bias=False),
        nn.BatchNorm3d(out_channels),
        nn.ReLU(inplace=True),
    )


class PlainBlock(nn.Module):
    """Two 3×3×3 conv + BN + ReLU layers."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.layers = nn.Sequential(
            _conv_bn_relu(in_channels, out_channels), _conv_bn_relu(out_channels, out_channels)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x)


class ResidualBlock(nn.Module):
    """conv-BN-ReLU-conv-BN plus a shortcut (identity or 1×1×1 projection), then ReLU."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            _conv_bn_relu(in_channels, out_channels),
            nn.Conv3d(out_channels, out_channels, kernel_size=3, padding=1, bias=False),
            nn.BatchNorm3d(out_channels),
        )
        self.shortcut: nn.Module = (
            nn.Identity()
            if in_channels == out_channels
            else nn.Sequential(
                nn.Conv3d(in_channels, out_channels, kernel_size=1, bias=False),
                nn.BatchNorm3d(out_channels),
            )
        )
        self.activation = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.activation(self.body(x) + self.shortcut(x))


class PreActivationResidualBlock(nn.Module):
    """BN-ReLU-conv-BN-ReLU-conv plus a shortcut: the residual unit of He et al.'s identity
    mappings, as used by Zhang et al.'s "deep residual U-Net"; nothing follows the sum."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.BatchNorm3d(in_channels),
            nn.ReLU(inplace=False),  # the input is also the shortcut's
            nn.Conv3d(in_channels, out_channels, kernel_size=3, padding=1, bias=False),
            nn.BatchNorm3d(out_channels),
            nn.ReLU(inplace=True),
            nn.Conv3d(out_channels, out_channels, kernel_size=3, padding=1, bias=False),
        )
        self.shortcut: nn.Module = (
            nn.Identity()
            if in_channels == out_channels
            else nn.Conv3d(in_channels, out_channels, kernel_size=1, bias=False)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x) + self.shortcut(x)


class GraspNet(nn.Module):
    """Shared encoder/decoder skeleton; subclasses pick the block and the skip connections."""

    architecture: Architecture
    uses_skips: bool
    block: type[nn.Module]

    def __init__(
        self,
        *,
        base_width: int = DEFAULT_BASE_WIDTH,
        levels: int = DEFAULT_LEVELS,
        dropout: float = 0.0,
        coordinate_channels: bool = False,
    ):
        super().__init__()
        if base_width < 1 or levels < 1:
            raise GraspStudioError("base_width and levels must be positive")
        if not 0.0 <= dropout < 1.0:
            raise GraspStudioError(f"dropout must be in [0, 1), got {dropout}")
        self.base_width = base_width
        self.levels = levels
        self.coordinate_channels = coordinate_channels
        widths = [base_width * 2**i for i in range(levels + 1)]
        self.encoder = nn.ModuleList()
        in_channels = 1 + (COORDINATE_CHANNELS if coordinate_channels else 0)
        for width in widths[:-1]:
            self.encoder.append(self.block(in_channels, width))
            in_channels = width
        self.pool = nn.MaxPool3d(2)
        self.bottleneck = self.block(widths[-2], widths[-1])
        self.dropout = nn.Dropout3d(dropout) if dropout > 0 else nn.Identity()
        self.upsample = nn.ModuleList()
        self.decoder = nn.ModuleList()
        for level in reversed(range(levels)):
            self.upsample.append(
                nn.ConvTranspose3d(widths[level + 1], widths[level], kernel_size=2, stride=2)
            )
            decoder_in = widths[level] * (2 if self.uses_skips else 1)
            self.decoder.append(self.block(decoder_in, widths[level]))
        self.head = nn.Conv3d(widths[0], 1, kernel_size=1)
        # Start from the prior of a rare class (about 0.3 % of voxels are graspable) instead
        # of 0.5 everywhere: otherwise the first epochs only learn to say "no" (Lin et al.,
        # focal-loss paper, sec. 3.3).
        nn.init.constant_(self.head.bias, PRIOR_LOGIT)

    def forward(self, occupancy: torch.Tensor) -> torch.Tensor:
        """Graspable logits (B, 1, R, R, R) for occupancy (B, 1, R, R, R)."""
        skips = []
        x = occupancy
        if self.coordinate_channels:
            x = torch.cat([occupancy, grid_coordinates(occupancy)], dim=1)
        for stage in self.encoder:
            x = stage(x)
            skips.append(x)
            x = self.pool(x)
        x = self.dropout(self.bottleneck(x))
        for up, stage, skip in zip(self.upsample, self.decoder, reversed(skips), strict=True):
            x = up(x)
            if self.uses_skips:
                x = torch.cat([x, skip], dim=1)
            x = stage(x)
        return self.head(x)

    def probabilities(self, occupancy: torch.Tensor) -> torch.Tensor:
        """Sigmoid of :meth:`forward`: per-voxel probability of being graspable."""
        return torch.sigmoid(self.forward(occupancy))


class EncoderDecoder(GraspNet):
    """Baseline 1: encoder-decoder without skip connections."""

    architecture = "encdec"
    uses_skips = False
    block = PlainBlock


class UNet(GraspNet):
    """Baseline 2: U-Net, encoder stages concatenated into the decoder."""

    architecture = "unet"
    uses_skips = True
    block = PlainBlock


class ResUNet(GraspNet):
    """The paper's Res-U-Net: the U-Net with residual blocks."""

    architecture = "resunet"
    uses_skips = True
    block = ResidualBlock


class ResUNetPreActivation(GraspNet):
    """The Res-U-Net with pre-activation residual units."""

    architecture = "resunet-pre"
    uses_skips = True
    block = PreActivationResidualBlock


NETWORKS: dict[Architecture, type[GraspNet]] = {
    "resunet": ResUNet,
    "unet": UNet,
    "encdec": EncoderDecoder,
    "resunet-pre": ResUNetPreActivation,
}

ARCHITECTURE_NAMES: dict[Architecture, str] = {
    "resunet": "Res-U-Net",
    "unet": "U-Net",
    "encdec": "encoder-decoder",
    "resunet-pre": "Res-U-Net (pre-activation)",
}


def build_network(
    architecture: Architecture,
    *,
    base_width: int = DEFAULT_BASE_WIDTH,
    levels: int = DEFAULT_LEVELS,
    dropout: float = 0.0,
    coordinate_channels: bool = False,
) -> GraspNet:
    """Construct one of the networks by name (``dropout``: after the bottleneck;
    ``coordinate_channels``: height and radius as extra inputs, see the module docstring).

    Raises:
        GraspStudioError: for an unknown architecture name, non-positive widths or levels, or a
            dropout outside [0, 1).
    """
    if architecture not in NETWORKS:
        raise GraspStudioError(
            f"unknown architecture {architecture!r}; choose one of {ARCHITECTURES}"
        )
    return NETWORKS[architecture](
        base_width=base_width,
        levels=levels,
        dropout=dropout,
        coordinate_channels=coordinate_channels,
    )


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
