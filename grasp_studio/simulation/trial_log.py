"""The trials log of a batch's output folder: one JSON line per finished trial, written as each
trial ends, so that an interrupted batch loses nothing and can be resumed.

``OUT/run.json`` holds the settings that shape the results; ``--resume`` continues a log only
with the same settings, so a resumed batch gives the results of an uninterrupted one.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TextIO

from grasp_studio.errors import GraspStudioError
from grasp_studio.safe_files import atomic_write_text

TRIALS_FILE = "trials.jsonl"
SETTINGS_FILE = "run.json"


def prepare_output_folder(folder: Path) -> Path:
    """Create ``folder`` (and its parents) unless it exists as a folder.

    Raises:
        GraspStudioError: ``folder`` is a file, or cannot be created.
    """
    if folder.exists() and not folder.is_dir():
        raise GraspStudioError(f"--out {folder}: is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise GraspStudioError(
            f"--out {folder}: cannot be created ({error.strerror or error})"
        ) from None
    return folder


def _read_records(path: Path) -> list[dict[str, Any]]:
    """The records of a trials log; a last line torn by a kill is dropped from the file.

    Raises:
        GraspStudioError: a damaged line other than the last.
    """
    text = path.read_text(encoding="utf-8", errors="replace")
    lines = text.split("\n")
    records: list[dict[str, Any]] = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            if not isinstance(record, dict):
                raise ValueError("not a JSON object")
        except ValueError as error:
            if number == len(lines):  # no newline after it: the write was cut short
                break
            raise GraspStudioError(
                f"{path}: line {number} is not a trial record ({error})"
            ) from None
        records.append(record)
    if text and not text.endswith("\n"):
        # A torn last line (or a whole one without its newline): rewrite the log so that the
        # next line appended starts on a line of its own.
        atomic_write_text(
            path, "".join(json.dumps(r, separators=(",", ":")) + "\n" for r in records)
        )
    return records


class TrialLog:
    """``OUT/trials.jsonl``, opened for appending one flushed line per finished trial.

    Attributes:
        folder: The output folder.
        records: The records already in the log (from an earlier, interrupted run).
    """

    def __init__(self, folder: Path, settings: Mapping[str, Any], *, resume: bool) -> None:
        """Open the log of ``folder`` for a batch run with ``settings``.

        Raises:
            GraspStudioError: ``folder`` is a file; it holds trials of a run and ``resume`` is
                off; ``resume`` is on and its settings differ (or it has none).
        """
        self.folder = prepare_output_folder(folder)
        self.path = folder / TRIALS_FILE
        settings_path = folder / SETTINGS_FILE
        wanted = json.loads(json.dumps(dict(settings)))
        self.records: list[dict[str, Any]] = []
        if resume and self.path.is_file():
            try:
                recorded = json.loads(settings_path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                raise GraspStudioError(
                    f"--resume: {settings_path} is missing or damaged, so the settings of "
                    f"{self.path} are unknown"
                ) from None
            changed = sorted(k for k in {*recorded, *wanted} if recorded.get(k) != wanted.get(k))
            if changed:
                shown = ", ".join(
                    f"{k} {recorded.get(k)!r} → {wanted.get(k)!r}" for k in changed[:3]
                )
                raise GraspStudioError(
                    f"--resume: {self.path} was run with other settings ({shown}); resume with "
                    "the same ones or use another --out"
                )
            self.records = _read_records(self.path)
        elif self.path.is_file() and self.path.stat().st_size > 0:
            raise GraspStudioError(
                f"{self.path} holds the trials of an earlier run: --resume to complete it, or "
                "another --out"
            )
        atomic_write_text(settings_path, json.dumps(wanted, indent=1))
        self._file: TextIO = self.path.open("a" if self.records else "w", encoding="utf-8")

    def write(self, record: Mapping[str, Any]) -> None:
        """Append one record as a line, on disk before this returns."""
        self._file.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        """Close the log."""
        self._file.close()

    def __enter__(self) -> TrialLog:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
