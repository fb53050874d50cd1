"""The paper's three 3D networks as dense convolutions: encoder-decoder, U-Net and Res-U-Net.

All three map a (B, 1, 32, 32, 32) occupancy grid to (B, 1, 32, 32, 32) graspable-voxel logits.
They share one layout so that the comparison is about the skip connections and the blocks, not
about size:

* encoder: ``levels`` stages at 32³, 16³, 8³ (then a bottleneck at 4³), each stage a block of
  3×3×3 conv + batch norm + ReLU, followed by 2×2×2 max-pooling; channels double per stage;
* decoder: per stage, 2× up-sampling (transposed conv) and a block;
* head: 1×1×1 conv (+ sigmoid, applied by :meth:`GraspNet.probabilities`);
* optional channel dropout after the bottleneck, "at the end of the contracting path" as in the
  original U-Net (Ronneberger et al. 2015); it has no weights, so checkpoints load either way;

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

import torch
from torch import nn

from grasp_studio.networks.base import DEFAULT_BASE_WIDTH, DEFAULT_LEVELS, PRIOR_LOGIT, GraspNet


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


class DenseGraspNet(GraspNet):
    """Shared dense encoder/decoder skeleton; subclasses pick the block and the skips."""

    uses_skips: bool
    block: type[nn.Module]

    def __init__(
        self,
        *,
        base_width: int = DEFAULT_BASE_WIDTH,
        levels: int = DEFAULT_LEVELS,
        dropout: float = 0.0,
    ):
        super().__init__(base_width=base_width, levels=levels, dropout=dropout)
        widths = self.widths
        self.encoder = nn.ModuleList()
        in_channels = 1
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
        assert self.head.bias is not None  # Conv3d has a bias unless told bias=False
        nn.init.constant_(self.head.bias, PRIOR_LOGIT)

    def forward(self, occupancy: torch.Tensor) -> torch.Tensor:
        """Graspable logits (B, 1, R, R, R) for occupancy (B, 1, R, R, R)."""
        skips = []
        x = occupancy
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


class EncoderDecoder(DenseGraspNet):
    """Baseline 1: encoder-decoder without skip connections."""

    architecture = "encdec"
    uses_skips = False
    block = PlainBlock


class UNet(DenseGraspNet):
    """Baseline 2: U-Net, encoder stages concatenated into the decoder."""

    architecture = "unet"
    uses_skips = True
    block = PlainBlock


class ResUNet(DenseGraspNet):
    """The paper's Res-U-Net: the U-Net with residual blocks."""

    architecture = "resunet"
    uses_skips = True
    block = ResidualBlock


class ResUNetPreActivation(DenseGraspNet):
    """The Res-U-Net with pre-activation residual units."""

    architecture = "resunet-pre"
    uses_skips = True
    block = PreActivationResidualBlock
