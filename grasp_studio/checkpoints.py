"""Network checkpoints: safetensors weights plus JSON metadata, loaded without pickle.

A checkpoint is one ``.safetensors`` file. Its header metadata holds, under the key
``grasp_studio``, a JSON object with the architecture, widths, split, training-data hash,
epochs and the IoU reached; so one file is all a user needs, and nothing in it can run code.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from grasp_studio.errors import GraspStudioError
from grasp_studio.networks import ARCHITECTURES, Architecture, GraspNet, build_network

METADATA_KEY = "grasp_studio"
FORMAT_VERSION = 1


class CheckpointError(GraspStudioError):
    """A checkpoint file is missing, corrupt, truncated or does not match its network."""


@dataclass
class CheckpointInfo:
    """What a checkpoint says about itself.

    Attributes:
        architecture: ``resunet``, ``unet`` or ``encdec``.
        base_width: Channels of the first stage.
        levels: Number of down-sampling stages.
        split: The model split (see :class:`grasp_studio.dataset.Split`), or None.
        data_sha256: Hash of the training data.
        data_source: Path the training data was read from.
        epochs: Epochs trained.
        best_epoch: Epoch whose weights these are.
        metrics: Numbers measured (e.g. ``val_iou``, ``test_iou``, ``seconds_per_epoch``).
        training: The training settings (optimizer, learning rate, batch size, seed, ...).
    """

    architecture: Architecture
    base_width: int
    levels: int
    split: dict[str, Any] | None = None
    data_sha256: str = ""
    data_source: str = ""
    epochs: int = 0
    best_epoch: int = 0
    metrics: dict[str, float] = field(default_factory=dict)
    training: dict[str, Any] = field(default_factory=dict)
    format_version: int = FORMAT_VERSION

    def to_json(self) -> str:
        """Serialise to the JSON stored in the file header."""
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> CheckpointInfo:
        """Parse the JSON stored in the file header."""
        data = json.loads(text)
        known = {name for name in cls.__dataclass_fields__}
        info = cls(**{k: v for k, v in data.items() if k in known})
        if info.architecture not in ARCHITECTURES:
            raise ValueError(f"unknown architecture {info.architecture!r}")
        return info


def save_checkpoint(path: str | Path, model: GraspNet, info: CheckpointInfo) -> Path:
    """Write weights and metadata atomically (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {name: t.detach().to("cpu").contiguous() for name, t in model.state_dict().items()}
    temporary = path.with_name(path.name + ".tmp")
    save_file(tensors, str(temporary), metadata={METADATA_KEY: info.to_json()})
    temporary.replace(path)
    return path


def read_checkpoint_info(path: str | Path) -> CheckpointInfo:
    """Read only the metadata of a checkpoint.

    Raises:
        CheckpointError: missing file, not a safetensors file, or no grasp_studio metadata.
    """
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        with safe_open(str(path), framework="pt") as handle:
            metadata = handle.metadata() or {}
    except (SafetensorError, OSError, ValueError) as error:
        raise CheckpointError(f"{path}: not a readable safetensors checkpoint ({error})") from None
    if METADATA_KEY not in metadata:
        raise CheckpointError(f"{path}: safetensors file without grasp_studio metadata")
    try:
        return CheckpointInfo.from_json(metadata[METADATA_KEY])
    except (ValueError, TypeError) as error:
        raise CheckpointError(f"{path}: damaged grasp_studio metadata ({error})") from None


def load_checkpoint(
    path: str | Path, *, device: str | torch.device = "cpu"
) -> tuple[GraspNet, CheckpointInfo]:
    """Build the network a checkpoint describes and load its weights (no pickle involved).

    Raises:
        CheckpointError: corrupt or truncated file, or weights that do not fit the network.
    """
    info = read_checkpoint_info(path)
    try:
        tensors = load_file(str(path), device="cpu")
    except (SafetensorError, OSError, ValueError) as error:
        raise CheckpointError(f"{path}: corrupt or truncated weights ({error})") from None
    model = build_network(info.architecture, base_width=info.base_width, levels=info.levels)
    try:
        model.load_state_dict(tensors, strict=True)
    except RuntimeError as error:
        first_line = str(error).strip().splitlines()[0]
        raise CheckpointError(
            f"{path}: weights do not match a {info.architecture} network of width "
            f"{info.base_width} ({first_line})"
        ) from None
    model.to(device).eval()
    return model, info
