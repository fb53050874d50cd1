"""Network checkpoints: safetensors weights plus JSON metadata, loaded without pickle.

A checkpoint is one ``.safetensors`` file. Its header metadata holds, under the key
``grasp_studio``, a JSON object with the architecture, widths, split, training-data hash,
epochs and the IoU reached; so one file is all a user needs, and nothing in it can run code.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save

from grasp_studio.archives import ArchiveError, check_safetensors, strict_json
from grasp_studio.dataset import GraspDataset, Split
from grasp_studio.errors import GraspStudioError
from grasp_studio.networks import (
    ARCHITECTURES,
    MAX_LEVELS,
    SPARSE_ARCHITECTURES,
    Architecture,
    GraspNet,
    build_network,
)
from grasp_studio.safe_files import atomic_write_bytes

METADATA_KEY = "grasp_studio"
FORMAT_VERSION = 1


class CheckpointError(GraspStudioError):
    """A checkpoint file is missing, corrupt, truncated or does not match its network."""


def first_line(error: BaseException) -> str:
    """The first line of an error's message (its type name if it has none), for a one-line
    :class:`CheckpointError` built from a library's multi-line one."""
    return (str(error).strip().splitlines() or [type(error).__name__])[0]


@dataclass
class CheckpointInfo:
    """What a checkpoint says about itself.

    Attributes:
        architecture: The network's name (see :data:`grasp_studio.networks.ARCHITECTURES`):
            ``sparse-resunet``, ``sparse-unet`` and ``sparse-encdec`` are the shipped sparse
            networks, ``resunet-pre``, ``resunet``, ``unet`` and ``encdec`` dense ones.
        base_width: Channels of the first stage.
        levels: Number of down-sampling stages.
        dense_levels: A sparse network's coarsest levels computed on every cell of their grid
            (0 in checkpoints written before the option; the weights' shapes do not show it).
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
    dense_levels: int = 0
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
        """Parse the JSON stored in the file header.

        Raises:
            ValueError: not a JSON object, a field of the wrong type, or values no network
                of this package has (unknown architecture, widths or levels out of range).
            TypeError: a required field is missing.
        """
        data = strict_json(text)
        if not isinstance(data, dict):
            raise ValueError(f"expected a JSON object, got {type(data).__name__}")
        known = {name for name in cls.__dataclass_fields__}
        fields = {k: v for k, v in data.items() if k in known}
        for name, value in fields.items():
            # bool is an int to Python, but `"levels": true` is damage, not a depth.
            expected = _FIELD_TYPES[name]
            if (isinstance(value, bool) and bool not in expected) or not isinstance(
                value, expected
            ):
                raise ValueError(f"{name} is {type(value).__name__} {value!r}")
        info = cls(**fields)
        if info.architecture not in ARCHITECTURES:
            raise ValueError(f"unknown architecture {info.architecture!r}")
        if info.base_width < 1 or not 1 <= info.levels <= MAX_LEVELS:
            raise ValueError(
                f"base_width {info.base_width} and levels {info.levels} must be >= 1 "
                f"and levels <= {MAX_LEVELS}"
            )
        sparse = info.architecture in SPARSE_ARCHITECTURES
        if not 0 <= info.dense_levels <= (info.levels if sparse else 0):
            raise ValueError(
                f"dense_levels {info.dense_levels} is not possible for a {info.architecture} "
                f"network of {info.levels} levels"
            )
        if info.split is not None:
            try:
                Split.from_dict(info.split)
            except (KeyError, TypeError, ValueError) as error:
                raise ValueError(f"damaged split ({error!r})") from None
        return info


# JSON types of the fields, checked on reading: a hand-edited or damaged header must fail
# here with the file's name, not later inside build_network or an evaluation.
_FIELD_TYPES: dict[str, tuple[type, ...]] = {
    "architecture": (str,),
    "base_width": (int,),
    "levels": (int,),
    "dense_levels": (int,),
    "split": (dict, type(None)),
    "data_sha256": (str,),
    "data_source": (str,),
    "epochs": (int,),
    "best_epoch": (int,),
    "metrics": (dict,),
    "training": (dict,),
    "format_version": (int,),
}


def check_finite_weights(path: str | Path, model: torch.nn.Module) -> None:
    """Refuse weights holding NaN or infinity: a diverged run must not look like a result.

    Raises:
        CheckpointError: naming the file not written, the count and the first tensor.
    """
    bad, total, first = 0, 0, ""
    for name, tensor in model.state_dict().items():
        if not tensor.is_floating_point():
            continue
        count = int((~torch.isfinite(tensor)).sum())
        total += tensor.numel()
        if count and not first:
            first = name
        bad += count
    if bad:
        raise CheckpointError(
            f"{path}: not written: {bad} of {total} weights are not finite (first in {first}); "
            "the training diverged (lower the learning rate)"
        )


def save_checkpoint(
    path: str | Path, model: GraspNet, info: CheckpointInfo, *, exclusive: bool = False
) -> Path:
    """Write weights and metadata atomically (see :func:`grasp_studio.safe_files.atomic_write`;
    ``exclusive``: never replace a file at ``path``).

    Raises:
        CheckpointError: non-finite weights (nothing is written).
        grasp_studio.safe_files.NameTakenError: ``exclusive`` and ``path`` exists.
        grasp_studio.safe_files.FileWriteError: a full disk or another I/O error.
    """
    check_finite_weights(path, model)
    tensors = {name: t.detach().to("cpu").contiguous() for name, t in model.state_dict().items()}
    metadata = {METADATA_KEY: info.to_json()}
    # Serialised in memory: a full disk then fails in our write (an OSError, named), not
    # inside the library (a message without the file's name).
    return atomic_write_bytes(path, save(tensors, metadata), exclusive=exclusive)


def _read_header(path: Path) -> tuple[dict[str, Any], CheckpointInfo]:
    """The checked safetensors header and the metadata it carries."""
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        header = check_safetensors(path)  # sizes, depth, numbers checked before allocating
    except ArchiveError as error:
        raise CheckpointError(str(error)) from None
    metadata = header.get("__metadata__") or {}
    assert isinstance(metadata, dict)  # checked by check_safetensors
    if METADATA_KEY not in metadata:
        raise CheckpointError(f"{path}: safetensors file without grasp_studio metadata")
    try:
        return header, CheckpointInfo.from_json(metadata[METADATA_KEY])
    except (ValueError, TypeError) as error:
        raise CheckpointError(f"{path}: damaged grasp_studio metadata ({error})") from None


def read_checkpoint_info(path: str | Path) -> CheckpointInfo:
    """Read only the metadata of a checkpoint.

    Raises:
        CheckpointError: missing file, not a safetensors file, or no grasp_studio metadata.
    """
    return _read_header(Path(path))[1]


def _check_declared_shapes(path: Path, header: dict[str, Any], info: CheckpointInfo) -> None:
    """Compare the tensors the header declares with those of the network it names, built
    without memory (torch's meta device): a lying width is refused before it is allocated."""
    try:
        with torch.device("meta"):
            skeleton = build_network(
                info.architecture,
                base_width=info.base_width,
                levels=info.levels,
                dense_levels=info.dense_levels,
            )
    except (RuntimeError, ValueError, TypeError, OverflowError) as error:
        raise CheckpointError(f"{path}: cannot build its network ({first_line(error)})") from None
    expected = {name: list(t.shape) for name, t in skeleton.state_dict().items()}
    declared = {name: e["shape"] for name, e in header.items() if name != "__metadata__"}
    if expected == declared:
        return
    missing = sorted(set(expected) - set(declared))
    unexpected = sorted(set(declared) - set(expected))
    wrong = [n for n in expected if n in declared and expected[n] != declared[n]]
    detail = (
        f"{wrong[0]} is {declared[wrong[0]]}, expected {expected[wrong[0]]}"
        if wrong
        else f"missing {missing[:2]}, unexpected {unexpected[:2]}"
    )
    raise CheckpointError(
        f"{path}: weights do not match a {info.architecture} network of width "
        f"{info.base_width} and {info.levels} levels ({detail})"
    )


def load_checkpoint(
    path: str | Path, *, device: str | torch.device = "cpu"
) -> tuple[GraspNet, CheckpointInfo]:
    """Build the network a checkpoint describes and load its weights (no pickle involved).

    Raises:
        CheckpointError: corrupt or truncated file, or weights that do not fit the network.
    """
    path = Path(path)
    header, info = _read_header(path)
    _check_declared_shapes(path, header, info)
    try:
        tensors = load_file(str(path), device="cpu")
    except (SafetensorError, OSError, ValueError) as error:
        raise CheckpointError(f"{path}: corrupt or truncated weights ({error})") from None
    try:
        model = build_network(
            info.architecture,
            base_width=info.base_width,
            levels=info.levels,
            dense_levels=info.dense_levels,
        )
        model.load_state_dict(tensors, strict=True)
    except (RuntimeError, ValueError, TypeError) as error:
        raise CheckpointError(
            f"{path}: weights do not match a {info.architecture} network of width "
            f"{info.base_width} and {info.levels} levels ({first_line(error)})"
        ) from None
    model.to(device).eval()
    return model, info


def recorded_split(path: str | Path, info: CheckpointInfo, data: GraspDataset) -> Split:
    """The train/val/test split a checkpoint records, provided ``data`` is what it was trained on.

    Its indices pick models of the training data; on any other data they would pick other
    models, and a "test" IoU could include models the network was trained on.

    Args:
        path: The checkpoint (named in the messages).
        info: Its metadata.
        data: The data to take the split of.

    Raises:
        CheckpointError: no split recorded, or ``data`` has another hash.
    """
    if info.split is None:
        raise CheckpointError(f"{path}: no split recorded")
    if info.data_sha256 != data.sha256:
        raise CheckpointError(
            f"{data.source} is not the data {path} was trained on (hash differs); "
            "its train/val/test split does not apply"
        )
    return Split.from_dict(info.split)


def shared_recorded_split(paths: Sequence[str | Path], data: GraspDataset) -> Split:
    """The one split that every checkpoint in ``paths`` records, checked against ``data``.

    For scoring several networks on the same models (a comparison, an ensemble): no member
    may have been trained on a model of the split evaluated.

    Raises:
        CheckpointError: an unreadable checkpoint, one without a split, splits that differ,
            or ``data`` that is not what one of them was trained on.
    """
    if not paths:
        raise ValueError("no checkpoints given")
    infos = [read_checkpoint_info(path) for path in paths]
    if any(info.split != infos[0].split for info in infos):
        raise CheckpointError("the checkpoints were not all trained on the same split")
    # Each one: the same split indices could have been recorded on two different data sets.
    splits = [recorded_split(path, info, data) for path, info in zip(paths, infos, strict=True)]
    return splits[0]
