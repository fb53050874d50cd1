"""Defaults that several layers share: shipped networks and sample objects, the dataset's home.

The folders ``checkpoints/`` and ``sample_objects/`` sit at the top of the repository; a wheel
ships them inside the package as ``grasp_studio/shipped/<name>`` (see ``pyproject.toml``). The
dataset is never shipped: ``grasp-studio data download`` puts it at :func:`default_data_path`.
Light on purpose (standard library only): ``--help`` imports it.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

# The paper's published dataset (Li, Schomaker, Kasaei, RO-MAN 2020).
DATASET_SOURCE = "https://github.com/yikun-li/pc-3d-grasp-ds"
# Its dataset.zip at the repository's last commit, pinned so that the checksum holds.
DATASET_URL = (
    "https://raw.githubusercontent.com/yikun-li/pc-3d-grasp-ds/"
    "5aaed0e8d9fca34b02b4ec29f8824373eb4e95d2/dataset.zip"
)
DATASET_SHA256 = "a4dce84af5568097f19bddf8b853146bb2c463c571e0c9d3dcb3e00b85b32385"
# Overrides where the dataset is read from and downloaded to.
DATA_ENVIRONMENT_VARIABLE = "GRASP_STUDIO_DATA"

# The shipped networks, by checkpoint stem; the Res-U-Net is every command's default.
SHIPPED_NETWORKS = ("resunet", "unet", "encdec")


def _shipped(name: str) -> Path:
    package = Path(str(resources.files("grasp_studio")))
    installed = package / "shipped" / name
    if installed.is_dir():
        return installed
    # A clone (editable install, or run from its root): the folder at the top of it.
    return package.parent / name


def checkpoints_dir() -> Path:
    """Folder of the shipped networks (``resunet``, ``unet``, ``encdec`` .safetensors)."""
    return _shipped("checkpoints")


def sample_objects_dir() -> Path:
    """Folder of the shipped sample objects (meshes with their ``.labels.npz``)."""
    return _shipped("sample_objects")


def default_data_path() -> Path:
    """Where the dataset is read from unless ``--data`` says otherwise.

    ``$GRASP_STUDIO_DATA`` if set, else ``dataset.zip`` in the user's cache folder
    (``$XDG_CACHE_HOME/grasp_studio``, by default ``~/.cache/grasp_studio``).
    """
    override = os.environ.get(DATA_ENVIRONMENT_VARIABLE)
    if override:
        return Path(override).expanduser()
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path("~/.cache").expanduser())
    return Path(cache) / "grasp_studio" / "dataset.zip"


CHECKPOINT_DIR = checkpoints_dir()
DEFAULT_CHECKPOINT = CHECKPOINT_DIR / "resunet.safetensors"
SAMPLE_OBJECTS = sample_objects_dir()
DEFAULT_DATA = default_data_path()


def missing_dataset_hint() -> str:
    """What to tell someone whose dataset file is not there: where to get it, what takes it."""
    return (
        f"run grasp-studio data download (the paper's dataset.zip from {DATASET_SOURCE}, "
        f"into {default_data_path()}) or pass a dataset.zip with --data (train, eval, "
        "finetune) or --objects (trials)"
    )
