"""Painted labels with per-stroke undo / redo, and where the studio saves them.

:class:`LabelState` holds one graspable flag per point. Every change happens inside a stroke
(a brush drag from press to release, or one box select / invert / clear); a stroke is one undo
step. Saving goes through :func:`grasp_studio.objects.save_labels` (atomic); before an existing
file is replaced it is kept as ``<file>.<time>.bak`` (the newest :data:`MAX_BACKUPS` of them),
so a save always has a way back, also to the versions before the last.
"""

from __future__ import annotations

import datetime
import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasp_studio.errors import GraspStudioError
from grasp_studio.safe_files import NameTakenError, atomic_write_bytes

# Enough history for a long labelling session; a stroke stores only the points it changed.
MAX_UNDO_STEPS = 500
# Previous versions kept per label file: a day of saves by hand, a few megabytes each at most.
MAX_BACKUPS = 20


@dataclass(frozen=True)
class LabelChange:
    """One undo step: the points a stroke changed and their values before and after."""

    indices: np.ndarray
    before: np.ndarray
    after: np.ndarray


class LabelState:
    """Graspable labels of the points of one object, edited stroke by stroke.

    Args:
        labels: (N,) initial labels (bool); copied.
    """

    def __init__(self, labels: np.ndarray) -> None:
        self.labels = np.asarray(labels, dtype=bool).copy()
        self._undo: list[LabelChange] = []
        self._redo: list[LabelChange] = []
        self._stroke_before: np.ndarray | None = None
        self.revision = 0
        self.saved_revision = 0

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def in_stroke(self) -> bool:
        """True between :meth:`begin_stroke` and :meth:`end_stroke`."""
        return self._stroke_before is not None

    @property
    def can_undo(self) -> bool:
        """Whether there is a stroke to undo."""
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        """Whether there is an undone stroke to redo."""
        return bool(self._redo)

    @property
    def dirty(self) -> bool:
        """Whether the labels changed since the last :meth:`mark_saved`."""
        return self.revision != self.saved_revision

    def mark_saved(self) -> None:
        """Record that the current labels are on disk."""
        self.saved_revision = self.revision

    def begin_stroke(self) -> None:
        """Start a stroke; an unfinished previous stroke is closed first."""
        if self.in_stroke:
            self.end_stroke()
        self._stroke_before = self.labels.copy()

    def paint(self, indices: np.ndarray, value: bool) -> np.ndarray:
        """Set ``indices`` to ``value`` inside the current stroke (opened if needed).

        Returns:
            The indices whose label actually changed.
        """
        if not self.in_stroke:
            self.begin_stroke()
        indices = np.asarray(indices, dtype=np.int64)
        changed = indices[self.labels[indices] != value]
        self.labels[changed] = value
        return changed

    def end_stroke(self) -> LabelChange | None:
        """Close the stroke and push it on the undo stack (nothing if it changed nothing)."""
        before, self._stroke_before = self._stroke_before, None
        if before is None:
            return None
        changed = np.flatnonzero(before != self.labels)
        if len(changed) == 0:
            return None
        change = LabelChange(changed, before[changed], self.labels[changed].copy())
        self._undo.append(change)
        del self._undo[:-MAX_UNDO_STEPS]
        self._redo.clear()
        self.revision += 1
        return change

    def apply(self, indices: np.ndarray, value: bool) -> LabelChange | None:
        """One complete stroke that sets ``indices`` to ``value`` (box select, clear)."""
        self.begin_stroke()
        self.paint(indices, value)
        return self.end_stroke()

    def invert(self) -> LabelChange | None:
        """One stroke that flips every label."""
        self.begin_stroke()
        self.labels = ~self.labels
        return self.end_stroke()

    def replace(self, labels: np.ndarray) -> LabelChange | None:
        """One stroke that sets all labels (loading a file is undoable too)."""
        labels = np.asarray(labels, dtype=bool)
        if labels.shape != self.labels.shape:
            raise GraspStudioError(
                f"labels have shape {labels.shape}, the object has {self.labels.shape} points"
            )
        self.begin_stroke()
        self.labels = labels.copy()
        return self.end_stroke()

    def undo(self) -> LabelChange | None:
        """Revert the last stroke; returns it, or None if there is none."""
        if self.in_stroke:
            self.end_stroke()
        if not self._undo:
            return None
        change = self._undo.pop()
        self.labels[change.indices] = change.before
        self._redo.append(change)
        self.revision += 1
        return change

    def redo(self) -> LabelChange | None:
        """Re-apply the last undone stroke; returns it, or None if there is none."""
        if not self._redo:
            return None
        change = self._redo.pop()
        self.labels[change.indices] = change.after
        self._undo.append(change)
        self.revision += 1
        return change


def writable_folder(folder: Path) -> bool:
    """Whether new files can be created in ``folder`` (exists and is writable)."""
    return folder.is_dir() and os.access(folder, os.W_OK | os.X_OK)


def user_labels_dir() -> Path:
    """The per-user folder for labels of read-only objects (XDG data home)."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "grasp_studio" / "labels"


def file_version(path: Path) -> str | None:
    """SHA-256 of a file's bytes (None if there is no file): what a tab saw when it read it."""
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except FileNotFoundError:
        return None


def backups(path: Path) -> list[Path]:
    """The kept previous versions of ``path``, oldest first."""
    pattern = re.compile(rf"{re.escape(path.name)}\.\d{{8}}T\d{{12}}(-\d+)?\.bak")
    try:
        found = [p for p in path.parent.iterdir() if pattern.fullmatch(p.name)]
    except OSError:
        return []
    return sorted(found, key=lambda p: p.name.split(".")[-2].split("-"))


def keep_backup(path: Path) -> Path | None:
    """Before ``path`` is replaced, copy it to ``<path>.<time>.bak`` (atomically, never over
    another backup); the oldest beyond :data:`MAX_BACKUPS` are removed. Returns the backup."""
    if not path.is_file():
        return None
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%S%f")
    data = path.read_bytes()
    for attempt in range(100):
        suffix = "" if attempt == 0 else f"-{attempt}"
        backup = path.with_name(f"{path.name}.{stamp}{suffix}.bak")
        try:
            atomic_write_bytes(backup, data, exclusive=True)
            break
        except NameTakenError:
            continue
    for old in backups(path)[:-MAX_BACKUPS]:
        old.unlink(missing_ok=True)
    return backup
