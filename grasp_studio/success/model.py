"""The success network (a small 3D CNN over the local grid, joined by the grasp's numbers),
its checkpoint (safetensors with provenance, no pickle) and its predictions."""

from __future__ import annotations

import dataclasses
import functools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from grasp_studio.errors import GraspStudioError
from grasp_studio.grasp import FRANKA_LIKE, GripperSpec
from grasp_studio.safe_files import atomic_write
from grasp_studio.success.features import (
    CHANNELS,
    NUMBER_NAMES,
    FeatureConfig,
    ObjectCloud,
    grasp_features,
)

METADATA_KEY = "grasp_studio_success"
FORMAT_VERSION = 1


class SuccessError(GraspStudioError):
    """A success checkpoint is missing, damaged or does not fit its network."""


class SuccessNet(nn.Module):
    """Grid → three 3D convolutions of 2³ kernels at stride 2 (16³ → 8³ → 4³ → 2³), joined
    by the numbers → one logit.

    A 2³ kernel at stride 2 sees each input cell once, so on Morton-ordered cells (channels
    last, :func:`~grasp_studio.success.features.morton_order`) each convolution is one
    matrix product over rows of 8 consecutive cells, without a copy: far faster on a CPU
    than a generic 3D convolution, so hundreds of candidates are scored in milliseconds.
    """

    number_mean: torch.Tensor
    number_std: torch.Tensor

    def __init__(self, grid: int = 16, width: int = 8, n_numbers: int = len(NUMBER_NAMES)):
        super().__init__()
        if grid not in (8, 16, 32):
            raise SuccessError(f"the grid must have 8, 16 or 32 cells a side, got {grid}")
        widths = (len(CHANNELS), width, 2 * width, 2 * width)
        self.convolutions = nn.ModuleList(nn.Linear(8 * widths[i], widths[i + 1]) for i in range(3))
        flat = widths[-1] * (grid // 8) ** 3
        self.head = nn.Sequential(
            nn.Linear(flat + n_numbers, 64),
            nn.ReLU(),
            nn.Linear(64, 1),
        )
        self.register_buffer("number_mean", torch.zeros(n_numbers))
        self.register_buffer("number_std", torch.ones(n_numbers))

    def forward(self, grids: torch.Tensor, numbers: torch.Tensor) -> torch.Tensor:
        """(K,) logits of success from (K, G³, C) Morton-ordered grids and (K, F) numbers."""
        x = grids
        for layer in self.convolutions:
            # Morton order: each 2³ block is 8 consecutive cells, so a block is one row.
            x = torch.relu(layer(x.reshape(len(x), x.shape[1] // 8, 8 * x.shape[2])))
        scaled = (numbers - self.number_mean) / self.number_std
        return self.head(torch.cat([x.flatten(1), scaled], dim=1)).squeeze(1)


@dataclass(frozen=True)
class SuccessInfo:
    """Provenance of a success checkpoint.

    Attributes:
        grid: Cells per side of the local grid; side, centre_depth: its geometry (m).
        width: Channels of the first convolution.
        channels, numbers: The input channels and numbers, by name, in order.
        data: The collection folders it was trained on, with their outcome counts.
        n_outcomes: Outcomes it was trained on (held-out objects excluded).
        metrics: Held-out figures (by object) of the model and the analytic baseline.
        training: The training settings.
        format_version: Layout version.
    """

    grid: int = 16
    side: float = 0.12
    centre_depth: float = 0.025
    width: int = 8
    channels: tuple[str, ...] = CHANNELS
    numbers: tuple[str, ...] = NUMBER_NAMES
    data: dict[str, Any] = field(default_factory=dict)
    n_outcomes: int = 0
    metrics: dict[str, Any] = field(default_factory=dict)
    training: dict[str, Any] = field(default_factory=dict)
    format_version: int = FORMAT_VERSION

    @property
    def features(self) -> FeatureConfig:
        """The grid the network reads."""
        return FeatureConfig(grid=self.grid, side=self.side, centre_depth=self.centre_depth)


@dataclass
class SuccessModel:
    """A loaded success network with what it needs to score grasps.

    Scoring runs in numpy on the network's weights (:meth:`SuccessNet`'s layers are plain
    matrix products): a planner scoring a hundred grasps must not wait on torch's thread
    pool, which on a busy machine costs more than the products themselves.
    """

    net: SuccessNet
    info: SuccessInfo
    path: str = ""
    _layers: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        self.refresh()

    def refresh(self) -> None:
        """Copy the network's weights for :meth:`predict_features` (after training)."""
        linear = [*self.net.convolutions, self.net.head[0], self.net.head[2]]
        self._layers = [
            (
                layer.weight.detach().cpu().numpy().T.astype(np.float32),
                layer.bias.detach().cpu().numpy().astype(np.float32),
            )
            for layer in linear
        ]
        self._mean = self.net.number_mean.cpu().numpy().astype(np.float32)
        self._std = self.net.number_std.cpu().numpy().astype(np.float32)

    def predict_features(self, grids: np.ndarray, numbers: np.ndarray) -> np.ndarray:
        """(K,) P(success) of precomputed features (:func:`grasp_features`)."""
        if len(grids) == 0:
            return np.zeros(0)
        x = np.asarray(grids, dtype=np.float32)
        for weight, bias in self._layers[:3]:
            x = x.reshape(len(x), x.shape[1] // 8, 8 * x.shape[2]) @ weight
            x += bias
            np.maximum(x, 0.0, out=x)
        scaled = (np.asarray(numbers, dtype=np.float32) - self._mean) / self._std
        hidden = np.concatenate([x.reshape(len(x), -1), scaled], axis=1) @ self._layers[3][0]
        hidden += self._layers[3][1]
        np.maximum(hidden, 0.0, out=hidden)
        logits = (hidden @ self._layers[4][0] + self._layers[4][1]).reshape(-1)
        return 1.0 / (1.0 + np.exp(-logits.astype(np.float64)))

    def predict(
        self,
        cloud: ObjectCloud,
        position: np.ndarray,
        approach: np.ndarray,
        closing: np.ndarray,
        width: np.ndarray,
        gripper: GripperSpec = FRANKA_LIKE,
    ) -> np.ndarray:
        """(K,) P(success) of K grasps of one object."""
        grids, numbers = grasp_features(
            cloud, position, approach, closing, width, gripper=gripper, config=self.info.features
        )
        return self.predict_features(grids, numbers)


def save_success_model(path: str | Path, net: SuccessNet, info: SuccessInfo) -> Path:
    """Weights and provenance, atomically, as safetensors."""
    from safetensors.torch import save_file

    tensors = {name: t.detach().cpu().contiguous() for name, t in net.state_dict().items()}
    metadata = {METADATA_KEY: json.dumps(dataclasses.asdict(info))}
    return atomic_write(path, lambda temporary: save_file(tensors, str(temporary), metadata))


def load_success_model(path: str | Path) -> SuccessModel:
    """Build the network a success checkpoint describes and load its weights (no pickle).

    Raises:
        SuccessError: missing or damaged file, or weights that do not fit.
    """
    from safetensors import SafetensorError, safe_open
    from safetensors.torch import load_file

    path = Path(path)
    if not path.is_file():
        raise SuccessError(f"{path}: no such success-model checkpoint")
    try:
        with safe_open(str(path), framework="pt") as handle:
            metadata = handle.metadata() or {}
        tensors = load_file(str(path), device="cpu")
    except (SafetensorError, OSError, ValueError) as error:
        raise SuccessError(f"{path}: not a readable safetensors file ({error})") from None
    if METADATA_KEY not in metadata:
        raise SuccessError(f"{path}: safetensors file without success-model metadata")
    try:
        raw = json.loads(metadata[METADATA_KEY])
        raw["channels"], raw["numbers"] = tuple(raw["channels"]), tuple(raw["numbers"])
        info = SuccessInfo(**raw)
    except (ValueError, TypeError, KeyError) as error:
        raise SuccessError(f"{path}: damaged success-model metadata ({error})") from None
    if info.channels != CHANNELS or info.numbers != NUMBER_NAMES:
        raise SuccessError(f"{path}: made for other features ({info.channels}, {info.numbers})")
    try:
        net = SuccessNet(grid=info.grid, width=info.width)
        net.load_state_dict(tensors, strict=True)
    except (RuntimeError, ValueError, TypeError) as error:
        raise SuccessError(f"{path}: weights do not fit the network ({error})") from None
    net.eval()
    return SuccessModel(net=net, info=info, path=str(path))


@functools.lru_cache(maxsize=4)
def cached_success_model(path: str, modified_ns: int) -> SuccessModel:
    """:func:`load_success_model`, memoised by path and modification time: the planner asks
    for the model on every plan."""
    del modified_ns  # part of the key only: a rewritten file is read again
    return load_success_model(path)
