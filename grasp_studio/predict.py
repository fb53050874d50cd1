"""Occupancy grid → graspable-voxel probabilities with a trained network.

:class:`Predictor` owns a loaded network and the fastest numerics this machine offers: on a
CPU with native bf16 (AMX / AVX512-BF16) it runs under bf16 autocast with ``channels_last_3d``
memory layout; elsewhere fp32; on a GPU when one is asked for. With test-time augmentation it
averages the network's probabilities over the 8 top-view symmetries it was trained with.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from grasp_studio.checkpoints import CheckpointInfo, load_checkpoint
from grasp_studio.dataset import DIHEDRAL_ELEMENTS, dihedral_transform, inverse_dihedral_transform
from grasp_studio.errors import GraspStudioError
from grasp_studio.networks import GraspNet, Precision
from grasp_studio.voxelize import GRID_RESOLUTION

DEFAULT_THRESHOLD = 0.5
# The networks were trained on the dataset's grids: another size either breaks the skip
# connections or runs the network on input it never saw.
GRID_SHAPE = (GRID_RESOLUTION,) * 3
# Grids per forward pass under test-time augmentation: the training batch size, which bounds
# the memory of an evaluation batch's 8 x 16 views.
TTA_PASS_GRIDS = 16


def _warm_up_grid() -> np.ndarray:
    """A hollow box's shell in the middle of the grid: an object's number of occupied voxels."""
    grid = np.zeros(GRID_SHAPE, dtype=np.float32)
    low, high = GRID_RESOLUTION // 4, 3 * GRID_RESOLUTION // 4
    grid[low:high, low:high, low:high] = 1.0
    grid[low + 1 : high - 1, low + 1 : high - 1, low + 1 : high - 1] = 0.0
    return grid


class NonFiniteOutputError(GraspStudioError):
    """The network's output holds NaN or inf: its weights are broken, not the input."""


def cpu_has_fast_bf16() -> bool:
    """Whether oneDNN reports native bf16 support on this CPU."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def resolve_device(device: str = "auto") -> torch.device:
    """``auto`` picks CUDA when available, else the CPU."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def to_channels_last_3d(model: GraspNet) -> GraspNet:
    """Put ``model``'s 5-D weights in ``channels_last_3d`` layout (in place; returned too).

    ``nn.Module.to`` takes ``memory_format`` (documented), but torch's type stubs leave it out
    of every overload: the call goes through an untyped view of the method, here only.
    """
    move: Callable[..., GraspNet] = model.to
    return move(memory_format=torch.channels_last_3d)


def use_bf16(device: torch.device, precision: Precision) -> bool:
    """Decide whether bf16 autocast is used for ``precision`` on ``device``."""
    if precision == "fp32":
        return False
    if device.type == "cuda":
        return precision == "bf16" or torch.cuda.is_bf16_supported()
    return precision == "bf16" or cpu_has_fast_bf16()


class GridPredictor(Protocol):
    """What the pipeline asks of a network: its name, and probabilities for one grid.

    :class:`Predictor` is one; so is a wrapper in front of it (the studio's cache).
    """

    @property
    def architecture(self) -> str:
        """Architecture name of the network."""
        ...

    def predict(self, occupancy: np.ndarray) -> np.ndarray:
        """Probabilities (R, R, R) for one occupancy grid (R, R, R)."""
        ...


@dataclass
class Predictor:
    """A trained network ready for inference.

    Attributes:
        model: The network, in eval mode.
        info: Its checkpoint metadata.
        device: Where it runs.
        bf16: Whether inference uses bf16 autocast.
        test_time_augmentation: Average the probabilities over the 8 top-view symmetries
            (4 yaws, each also mirrored), each mapped back before averaging: 8 forward passes.
    """

    model: GraspNet
    info: CheckpointInfo
    device: torch.device
    bf16: bool
    test_time_augmentation: bool = False

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        *,
        device: str = "auto",
        precision: Precision = "auto",
        test_time_augmentation: bool = False,
    ) -> Predictor:
        """Load a checkpoint (see :func:`grasp_studio.checkpoints.load_checkpoint`)."""
        torch_device = resolve_device(device)
        model, info = load_checkpoint(path, device=torch_device)
        model = to_channels_last_3d(model)
        predictor = cls(
            model=model,
            info=info,
            device=torch_device,
            # The sparse kernels run in fp32: their gathers gain nothing from bf16.
            bf16=not model.sparse and use_bf16(torch_device, precision),
            test_time_augmentation=test_time_augmentation,
        )
        predictor.warm_up()
        return predictor

    def warm_up(self) -> None:
        """One forward pass on a made-up object, so that the first real prediction is as fast
        as any later one: torch's thread pool and kernels start, and the sparse networks fold
        their batch norms into the weights (kept until the weights change)."""
        self._network_probabilities(_warm_up_grid()[None])

    @property
    def architecture(self) -> str:
        """Architecture name of the loaded network."""
        return self.info.architecture

    def predict_batch(self, occupancy: np.ndarray) -> np.ndarray:
        """Probabilities (B, R, R, R) float32 for occupancy grids (B, R, R, R), R = 32.

        Raises:
            GraspStudioError: if ``occupancy`` is not a batch of grids of the training
                resolution (:data:`grasp_studio.voxelize.GRID_RESOLUTION`).
            NonFiniteOutputError: the network's output is not finite (broken weights).
        """
        grids = np.asarray(occupancy)
        if grids.ndim != 4 or grids.shape[1:] != GRID_SHAPE:
            raise GraspStudioError(
                f"occupancy batch must have shape (B, {', '.join(map(str, GRID_SHAPE))}), "
                f"the resolution the network was trained at; got {grids.shape}"
            )
        if not self.test_time_augmentation:
            return self._finite(self._network_probabilities(grids))
        # All 8 views in few passes: one batch of views costs less than a pass per view.
        turned = np.concatenate([dihedral_transform(grids, e) for e in range(DIHEDRAL_ELEMENTS)])
        probabilities = np.concatenate(
            [
                self._network_probabilities(turned[start : start + TTA_PASS_GRIDS])
                for start in range(0, len(turned), TTA_PASS_GRIDS)
            ]
        ).reshape(DIHEDRAL_ELEMENTS, *grids.shape)
        return self._finite(
            np.mean([inverse_dihedral_transform(p, e) for e, p in enumerate(probabilities)], axis=0)
        )

    def _finite(self, probabilities: np.ndarray) -> np.ndarray:
        # A NaN compares false with every threshold: unchecked, broken weights would read as
        # "nothing graspable" instead of as a broken network.
        if not np.isfinite(probabilities).all():
            bad = int((~np.isfinite(probabilities)).sum())
            raise NonFiniteOutputError(
                f"the {self.architecture} network's output is not finite ({bad:,} NaN or inf "
                "values): its weights are broken"
            )
        return probabilities

    @torch.inference_mode()
    def _network_probabilities(self, grids: np.ndarray) -> np.ndarray:
        """One forward pass over a checked batch (B, R, R, R)."""
        x = torch.from_numpy(grids.astype(np.float32, copy=False)).to(self.device)[:, None]
        x = x.contiguous(memory_format=torch.channels_last_3d)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            probabilities = self.model.probabilities(x)
        return probabilities[:, 0].float().cpu().numpy()

    def predict(self, occupancy: np.ndarray) -> np.ndarray:
        """Probabilities (R, R, R) float32 that each voxel is graspable, R = 32.

        Raises:
            GraspStudioError: if ``occupancy`` is not a grid of the training resolution
                (:data:`grasp_studio.voxelize.GRID_RESOLUTION`).
        """
        grid = np.asarray(occupancy)
        if grid.shape != GRID_SHAPE:
            raise GraspStudioError(
                f"occupancy must have shape {GRID_SHAPE}, the resolution the network was "
                f"trained at; got {grid.shape}"
            )
        return self.predict_batch(grid[None])[0]
