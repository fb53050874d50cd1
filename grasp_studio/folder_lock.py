"""One writer per output folder: an exclusive lock on ``FOLDER/.lock``.

``trials``, ``sweep`` and the other commands that fill an ``--out`` folder run by run take this
lock (their trials log does), so a second run on the same folder is refused with a line naming
the holder (command, process, host, start time) instead of interleaving its records with the
first's; :func:`check_not_held`, called first, refuses it at once. The lock is
``fcntl.flock``: the system drops it when the holder exits, however it exits, so a killed run
never leaves a folder locked. Within one process the lock is re-entrant.
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import json
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path

from grasp_studio.errors import GraspStudioError

LOCK_FILE = ".lock"


class FolderBusyError(GraspStudioError):
    """Another run holds the folder's lock."""


@dataclass
class _Held:
    descriptor: int
    lock_path: Path
    created_folder: bool
    count: int


# Locks this process holds, by the lock file's real path (a flock held through one descriptor
# conflicts with a second descriptor of the same process, so re-entry must reuse it).
_HELD: dict[str, _Held] = {}


@atexit.register
def _release_all() -> None:
    """At exit, remove the lock files (and the empty folders) of the locks still held."""
    for key in list(_HELD):
        _HELD[key].count = 1
        _drop(key)


def _drop(key: str) -> None:
    held = _HELD.pop(key)
    # Unlinked while still locked: a run that opened the old file sees it is gone.
    held.lock_path.unlink(missing_ok=True)
    os.close(held.descriptor)
    if held.created_folder:
        with contextlib.suppress(OSError):
            held.lock_path.parent.rmdir()  # only if nothing was written there


def _describe(holder: str) -> str:
    try:
        info = json.loads(holder)
        started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(float(info["started"])))
        return f"{info['command']}, pid {int(info['pid'])} on {info['host']}, since {started}"
    except (ValueError, TypeError, KeyError, OverflowError):
        return "a run that is starting"


def _open_locked(lock_path: Path, folder: Path, command: str) -> int:
    """Open and lock ``lock_path``; retried if the holder removed the file meanwhile."""
    for _ in range(20):
        try:
            descriptor = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        except OSError as error:
            raise GraspStudioError(
                f"--out {folder}: cannot take its lock {lock_path.name} ({error.strerror or error})"
            ) from None
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(descriptor, 4096, 0).decode("utf-8", errors="replace")
            os.close(descriptor)
            raise FolderBusyError(
                f"--out {folder}: in use by another run ({_describe(holder)}); wait for it to "
                "end or give another --out"
            ) from None
        # A holder that ended unlinks the file: the lock must be on the file still there.
        try:
            same = os.stat(lock_path, follow_symlinks=False).st_ino == os.fstat(descriptor).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return descriptor
        os.close(descriptor)
    raise FolderBusyError(f"--out {folder}: its lock keeps changing hands; try again")


def check_not_held(folder: str | Path) -> None:
    """Refuse at once if another process holds ``folder``'s lock (creates nothing, holds
    nothing): a command calls it first, before the work that precedes taking the lock.

    Raises:
        FolderBusyError: naming the holder.
    """
    lock_path = Path(folder) / LOCK_FILE
    if os.path.realpath(lock_path) in _HELD:
        return
    try:
        descriptor = os.open(lock_path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return  # no lock file (or none readable): nobody to wait for
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(descriptor, 4096, 0).decode("utf-8", errors="replace")
        raise FolderBusyError(
            f"--out {folder}: in use by another run ({_describe(holder)}); wait for it to "
            "end or give another --out"
        ) from None
    finally:
        os.close(descriptor)


class FolderLock:
    """The exclusive lock of one output folder, taken on creation.

    Released by :meth:`release`, by leaving its ``with`` block, or when the object is dropped
    (and by the system when the process ends).

    Args:
        folder: The folder (created with its parents if missing; removed again on release if
            this lock created it and it is still empty).
        command: The holder's command, shown to a run that is refused.

    Raises:
        FolderBusyError: another process holds it.
        GraspStudioError: ``folder`` is a file, or cannot be created.
    """

    def __init__(self, folder: str | Path, command: str) -> None:
        self.folder = Path(folder)
        self._released = False
        self._key = ""
        if self.folder.exists() and not self.folder.is_dir():
            raise GraspStudioError(f"--out {self.folder}: is a file, not a folder")
        created = not self.folder.exists()
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise GraspStudioError(
                f"--out {self.folder}: cannot be created ({error.strerror or error})"
            ) from None
        lock_path = self.folder / LOCK_FILE
        self._key = os.path.realpath(lock_path)
        held = _HELD.get(self._key)
        if held is not None:
            held.count += 1
            return
        descriptor = _open_locked(lock_path, self.folder, command)
        holder = {
            "command": command,
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": time.time(),
        }
        os.ftruncate(descriptor, 0)
        os.pwrite(descriptor, json.dumps(holder).encode("utf-8"), 0)
        _HELD[self._key] = _Held(descriptor, lock_path, created, 1)

    def release(self) -> None:
        """Give the lock up (once; later calls do nothing)."""
        if self._released:
            return
        self._released = True
        held = _HELD.get(self._key)
        if held is None:
            return
        held.count -= 1
        if held.count == 0:
            _drop(self._key)

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.release()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.release()
