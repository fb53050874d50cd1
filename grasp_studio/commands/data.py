"""``grasp-studio data``: download the paper's dataset to where ``train``, ``eval`` and
``finetune`` look for it, or say where that is; see the README, Data."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Annotated

import tyro

from grasp_studio.errors import GraspStudioError
from grasp_studio.resources import (
    DATA_ENVIRONMENT_VARIABLE,
    DATASET_SHA256,
    DATASET_URL,
    DEFAULT_DATA,
    default_data_path,
)

_WHERE = f"${DATA_ENVIRONMENT_VARIABLE}, else ~/.cache/grasp_studio/dataset.zip"


@dataclasses.dataclass(frozen=True)
class Download:
    """Download the paper's dataset.zip, check its SHA-256 and put it in place atomically."""

    out: Annotated[Path, tyro.conf.arg(help_behavior_hint=f"(default: {_WHERE})")] = DEFAULT_DATA
    """Where to write it (the default is where the other commands read it)."""
    url: str = DATASET_URL
    """Where to download it from (the paper's repository at a fixed commit)."""
    sha256: str = DATASET_SHA256
    """Expected SHA-256 of the file (empty: accept whatever the URL serves)."""
    force: bool = False
    """Download even if OUT already holds a file with the expected SHA-256."""
    timeout_s: float = 60.0
    """Seconds to wait for the server at each read."""


@dataclasses.dataclass(frozen=True)
class Where:
    """Print where the dataset is read from and whether it is there."""

    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False
    """Print one JSON object instead of a line."""


def _download(command: Download) -> None:
    from tqdm import tqdm

    from grasp_studio.downloads import download, file_sha256

    if command.out.is_dir():
        raise GraspStudioError(f"--out {command.out}: is a folder; give a file name")
    expected = command.sha256.strip().lower()
    present = command.out.is_file() and not command.force and expected
    if present and file_sha256(command.out) == expected:
        print(f"{command.out}: already there (SHA-256 matches)")
        return
    bar = tqdm(desc="dataset.zip", unit="B", unit_scale=True, unit_divisor=1024, file=sys.stderr)

    def progress(done: int, total: int | None) -> None:
        if total is not None and bar.total != total:
            bar.total = total
        bar.update(done - bar.n)

    try:
        digest = download(
            command.url,
            command.out,
            sha256=command.sha256,
            timeout_s=command.timeout_s,
            progress=progress,
        )
    finally:
        bar.close()
    print(f"{command.out}: downloaded, SHA-256 {digest}")


def _where(command: Where) -> None:
    path = default_data_path()
    if command.json_output:
        print(json.dumps({"path": str(path), "exists": path.is_file()}))
    else:
        print(f"{path} ({'present' if path.is_file() else 'missing: grasp-studio data download'})")


def data(
    command: Annotated[
        Annotated[Download, tyro.conf.subcommand("download")]
        | Annotated[Where, tyro.conf.subcommand("where")],
        tyro.conf.arg(name=""),
    ],
) -> None:
    """The paper's dataset: download it (checked by its SHA-256), or say where it is read from."""
    if isinstance(command, Download):
        _download(command)
    else:
        _where(command)
