"""The trials log of a batch's output folder: one JSON line per finished trial, written as each
trial ends, so that an interrupted batch loses nothing and can be resumed.

``OUT/run.json`` holds the settings that shape the results; ``--resume`` continues a log only
with the same settings, so a resumed batch gives the results of an uninterrupted one. Every
record carries the digest of those settings (``run``) and is type-checked when read back, so a
record of another run (another checkpoint, planner, objects) or a hand-edited one is refused,
not counted. Objects enter the settings by content (:func:`objects_digest`), not by path. The
log holds the folder's lock (:class:`~grasp_studio.folder_lock.FolderLock`) while open.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from grasp_studio.errors import GraspStudioError
from grasp_studio.folder_lock import FolderLock
from grasp_studio.safe_files import FileWriteError, atomic_write_text, check_replaceable

if TYPE_CHECKING:
    from grasp_studio.objects import GraspObject

TRIALS_FILE = "trials.jsonl"
SETTINGS_FILE = "run.json"
RUN_KEY = "run"

_NUMBER = (int, float)
# Field → allowed JSON types (bool is checked apart: it is an int to Python).
_RECORD_FIELDS: dict[str, tuple[type, ...]] = {
    "object_name": (str,),
    "category": (str, type(None)),
    "seed": (int,),
    "success": (bool,),
    "failure_mode": (str, type(None)),
    "grasp": (dict, type(None)),
    "placement": (dict,),
    "n_points": (int,),
    "timings": (dict,),
}
_OPTIONAL_FIELDS: dict[str, tuple[type, ...]] = {
    "message": (str,),
    "plan": (dict, type(None)),
    "best_guess": (bool,),
    "graspable_source": (str, type(None)),
    "knob": (str,),
    "value": _NUMBER,
}


def objects_digest(objects: Sequence[GraspObject]) -> str:
    """SHA-256 of the objects' names, categories, geometry and labels, in order: what a
    resumed batch must run on, wherever the files now lie."""
    digest = hashlib.sha256()
    for obj in objects:
        digest.update(json.dumps([obj.name, obj.category, obj.size]).encode("utf-8"))
        arrays = (
            (obj.mesh.vertices, obj.mesh.faces) if obj.mesh is not None else (obj.points,)
        ) + (obj.face_labels, obj.point_labels)
        for array in arrays:
            if array is None:
                digest.update(b"none")
            else:
                data = np.ascontiguousarray(array)
                digest.update(f"{data.dtype.str}{data.shape}".encode())
                digest.update(data.tobytes())
    return digest.hexdigest()


def settings_digest(settings: Mapping[str, Any]) -> str:
    """The stamp of a run's records: a digest of its settings."""
    canonical = json.dumps(settings, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()[:16]


def check_stamp(record: Mapping[str, Any], stamp: str) -> None:
    """Check that this run (``stamp``) wrote ``record``.

    Raises:
        ValueError: the problem, in a few words.
    """
    if record.get(RUN_KEY) != stamp:
        raise ValueError(
            "written by another run (other settings, checkpoint, planner or objects)"
            if RUN_KEY in record
            else "not stamped with its run (written by an older version or by hand)"
        )


def check_trial_fields(record: Mapping[str, Any]) -> None:
    """Check a trial record's fields and types.

    Raises:
        ValueError: the problem, in a few words.
    """
    for fields, required in ((_RECORD_FIELDS, True), (_OPTIONAL_FIELDS, False)):
        for name, types in fields.items():
            if name not in record:
                if required:
                    raise ValueError(f"no {name!r}")
                continue
            value = record[name]
            is_bool = isinstance(value, bool)
            if not isinstance(value, types) or (is_bool and bool not in types):
                raise ValueError(f"{name!r} is {value!r}, not of type {types[0].__name__}")
    for name in ("placement", "timings"):
        if not all(
            isinstance(v, _NUMBER) and not isinstance(v, bool) for v in record[name].values()
        ):
            raise ValueError(f"{name!r} holds a value that is not a number")
    if record["n_points"] < 0:
        raise ValueError("'n_points' is negative")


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


def _short(value: object) -> str:
    """A setting as shown in a message: digests cut to their first 12 characters."""
    text = repr(value)
    return text[:13] + "…'" if isinstance(value, str) and len(value) > 40 else text


RecordCheck = Callable[[Mapping[str, Any]], None]


def _read_records(path: Path, stamp: str, check: RecordCheck) -> list[dict[str, Any]]:
    """The records of a trials log; a last line torn by a kill is dropped from the file.

    Raises:
        GraspStudioError: a damaged line other than the last, or a record that fails
            :func:`check_stamp` or ``check``.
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
        try:
            check_stamp(record, stamp)
            check(record)
        except ValueError as error:
            raise GraspStudioError(
                f"--resume: {path} line {number} is not a trial of this run ({error}); "
                "use another --out"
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

    def __init__(
        self,
        folder: Path,
        settings: Mapping[str, Any],
        *,
        resume: bool,
        lock: FolderLock | None = None,
        check: RecordCheck = check_trial_fields,
    ) -> None:
        """Open the log of ``folder`` for a batch run with ``settings``.

        ``check``: what a record read back must hold (default: a trial's fields and types).

        ``lock``: the folder's lock if the command took it already (the log releases it on
        :meth:`close`); else the log takes it.

        Raises:
            FolderBusyError: another run holds the folder.
            GraspStudioError: ``folder`` is a file; it holds trials of a run and ``resume`` is
                off; ``resume`` is on and its settings differ (or it has none).
        """
        self.folder = prepare_output_folder(folder)
        self._lock = lock or FolderLock(folder, str(settings.get("command", "a batch")))
        try:
            self.path = folder / TRIALS_FILE
            settings_path = folder / SETTINGS_FILE
            wanted = json.loads(json.dumps(dict(settings)))
            self.stamp = settings_digest(wanted)
            self.records: list[dict[str, Any]] = []
            if resume and self.path.is_file():
                try:
                    recorded = json.loads(settings_path.read_text(encoding="utf-8"))
                except (OSError, ValueError):
                    raise GraspStudioError(
                        f"--resume: {settings_path} is missing or damaged, so the settings of "
                        f"{self.path} are unknown"
                    ) from None
                changed = sorted(
                    k for k in {*recorded, *wanted} if recorded.get(k) != wanted.get(k)
                )
                if changed:
                    shown = ", ".join(
                        f"{k} {_short(recorded.get(k))} → {_short(wanted.get(k))}"
                        for k in changed[:3]
                    )
                    raise GraspStudioError(
                        f"--resume: {self.path} was run with other settings ({shown}); resume with "
                        "the same ones or use another --out"
                    )
                self.records = _read_records(self.path, self.stamp, check)
            elif self.path.is_file() and self.path.stat().st_size > 0:
                raise GraspStudioError(
                    f"{self.path} holds the trials of an earlier run: --resume to complete it, or "
                    "another --out"
                )
            atomic_write_text(settings_path, json.dumps(wanted, indent=1))
            check_replaceable(self.path)  # appended to in place: never a FIFO or a link
            self._file: TextIO = self.path.open("a" if self.records else "w", encoding="utf-8")
        except BaseException:
            self._lock.release()
            raise

    def write(self, record: Mapping[str, Any]) -> None:
        """Append one record (stamped with this run) as a line, on disk before this returns."""
        stamped = {**record, RUN_KEY: self.stamp}
        try:
            self._file.write(json.dumps(stamped, separators=(",", ":")) + "\n")
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as error:
            raise FileWriteError(self.path, error) from None

    def close(self) -> None:
        """Close the log and give the folder's lock up."""
        self._file.close()
        self._lock.release()

    def __enter__(self) -> TrialLog:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
