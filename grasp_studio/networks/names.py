"""The networks' names and layout limits, without torch: what ``--help`` and settings need."""

from __future__ import annotations

from typing import Literal

from grasp_studio.voxelize import GRID_RESOLUTION

Architecture = Literal[
    "sparse-resunet", "sparse-unet", "sparse-encdec", "resunet-pre", "resunet", "unet", "encdec"
]
SPARSE_ARCHITECTURES: tuple[Architecture, ...] = ("sparse-resunet", "sparse-unet", "sparse-encdec")
DENSE_ARCHITECTURES: tuple[Architecture, ...] = ("resunet-pre", "resunet", "unet", "encdec")
ARCHITECTURES: tuple[Architecture, ...] = SPARSE_ARCHITECTURES + DENSE_ARCHITECTURES

ARCHITECTURE_NAMES: dict[Architecture, str] = {
    "sparse-resunet": "Res-U-Net",
    "sparse-unet": "U-Net",
    "sparse-encdec": "encoder-decoder",
    "resunet-pre": "dense Res-U-Net",
    "resunet": "dense Res-U-Net (post-activation units)",
    "unet": "dense U-Net",
    "encdec": "dense encoder-decoder",
}

# Numeric precision of a prediction: bf16 autocast where the CPU has it, or fp32.
Precision = Literal["auto", "fp32", "bf16"]

DEFAULT_BASE_WIDTH = 16
DEFAULT_LEVELS = 3
# Each level halves the grid: the training grid (32³) admits five, down to 1³.
MAX_LEVELS = GRID_RESOLUTION.bit_length() - 1
