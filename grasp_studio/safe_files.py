"""Safe file writes: a reader never sees a half-written file, a crash never leaves one, and a
write never replaces what is not a regular file of ours.

Every stage that writes (labels, plans, replays, trial logs, plots, caches, checkpoints) goes
through these functions: :func:`atomic_write` for writers that need a file name (a library's
``save``), the other two for bytes and text already in memory. A target that exists as a
device, FIFO, socket, folder or symbolic link is refused (:class:`UnsafeTargetError`): the
rename would put a regular file in its place (``--out /dev/null`` run as root). With
``exclusive=True`` the final name is claimed atomically (a hard link, which fails if the name
exists), so two writers that each chose a free name never clobber each other
(:class:`NameTakenError`). An ``OSError`` while writing (a full disk, a read-only folder)
becomes a :class:`FileWriteError` naming the file.
"""

from __future__ import annotations

import errno
import os
import re
import stat
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path

from grasp_studio.errors import GraspStudioError


class UnsafeTargetError(GraspStudioError):
    """The target exists and is not a regular file: writing would replace it."""


class NameTakenError(GraspStudioError):
    """An exclusive write found its name taken (by another writer since it was chosen)."""


class FileWriteError(GraspStudioError):
    """An ``OSError`` while writing a file, with the file's name and the system's reason.

    Attributes:
        path: The file that was being written.
        errno: The ``OSError``'s errno (``errno.ENOSPC`` for a full disk), or None.
    """

    def __init__(self, path: Path, error: OSError) -> None:
        reason = error.strerror or str(error)
        super().__init__(f"{path}: cannot be written ({reason})")
        self.path = path
        self.errno = error.errno


def _kind(mode: int) -> str:
    if stat.S_ISLNK(mode):
        return "a symbolic link"
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_replaceable(path: str | Path) -> None:
    """Refuse a target that exists and is not a regular file (nothing if it does not exist).

    Raises:
        UnsafeTargetError: ``path`` is a device, FIFO, socket, folder or symbolic link.
    """
    path = Path(path)
    try:
        mode = os.lstat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        return  # nothing there (a file parent is reported when the folder is made)
    except OSError as error:
        raise FileWriteError(path, error) from None
    if stat.S_ISDIR(mode):
        raise UnsafeTargetError(f"{path}: is a folder; give a file name")
    if not stat.S_ISREG(mode):
        raise UnsafeTargetError(
            f"{path}: is {_kind(mode)}, not a regular file; it is left as it is"
        )


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process: alive
    return True


def remove_stale_temporaries(path: str | Path) -> list[Path]:
    """Remove the temporary files an interrupted :func:`atomic_write` of ``path`` left behind.

    A write killed before its rename (kill -9, power cut) leaves its hidden ``.tmp`` file. Only
    those of processes no longer running are removed: a live process may be writing its own.

    Returns:
        The files removed.
    """
    path = Path(path)
    pattern = re.compile(rf"\.{re.escape(path.name)}\.(\d+)\.[0-9a-f]{{12}}\.tmp")
    removed: list[Path] = []
    try:
        siblings = list(path.parent.iterdir())
    except OSError:
        return removed
    for sibling in siblings:
        match = pattern.fullmatch(sibling.name)
        if match and not _process_alive(int(match.group(1))):
            sibling.unlink(missing_ok=True)
            removed.append(sibling)
    return removed


def _publish(temporary: Path, path: Path, *, exclusive: bool) -> None:
    """Move the finished temporary file to ``path`` (atomically)."""
    if exclusive:
        try:
            os.link(temporary, path)  # fails if the name exists, whatever it is
        except FileExistsError:
            raise NameTakenError(f"{path}: exists; it is never overwritten") from None
        except OSError as error:
            if error.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK):
                raise
            # No hard links here (FAT, some network file systems): claim the name with an
            # empty file created exclusively, then rename over our own claim.
            try:
                os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
            except FileExistsError:
                raise NameTakenError(f"{path}: exists; it is never overwritten") from None
            os.replace(temporary, path)
            return
        temporary.unlink()
        return
    # Checked again right before the rename: what stands there now is what would be replaced.
    check_replaceable(path)
    os.replace(temporary, path)


def atomic_write(
    path: str | Path, write: Callable[[Path], object], *, exclusive: bool = False
) -> Path:
    """Let ``write`` fill a temporary file beside ``path``, then move it to ``path``.

    The temporary file is hidden, unique to this call (process id and a random part, so
    concurrent writers never share one) and lies in ``path``'s folder, so the move is atomic.
    Its name ends in ``.tmp``, not in ``path``'s suffix: a writer that picks its format from the
    file name (matplotlib's ``savefig``, numpy's ``savez``) must be told the format or be given
    an open file. On any failure the temporary file is removed and the error re-raised; the
    temporary files of earlier writes of ``path`` that were killed before they could clean up
    are removed first (:func:`remove_stale_temporaries`).

    Args:
        path: The file to create or replace; missing parent folders are created.
        write: Called with the temporary file's path (the file exists, empty); writes the
            whole content there. Its return value is ignored.
        exclusive: Only create ``path``: if it exists when the file is moved there (another
            writer took the name), nothing is replaced and :class:`NameTakenError` is raised.

    Returns:
        ``path``.

    Raises:
        UnsafeTargetError: ``path`` exists and is not a regular file.
        NameTakenError: ``exclusive`` and ``path`` exists.
        FileWriteError: an ``OSError`` (full disk, no permission), naming the file.
        GraspStudioError: a parent of ``path`` is a file.
    """
    path = Path(path)
    check_replaceable(path)
    if exclusive and os.path.lexists(path):
        raise NameTakenError(f"{path}: exists; it is never overwritten")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise GraspStudioError(f"{path}: a parent of it is a file, not a folder") from None
    except OSError as error:
        raise FileWriteError(path.parent, error) from None
    remove_stale_temporaries(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        # open(..., "xb") (unlike mkstemp's 0600) gives the usual umask permissions; they are
        # restored after ``write`` in case it replaced the file with one of its own.
        with open(temporary, "xb") as file:
            mode = os.fstat(file.fileno()).st_mode & 0o777
        write(temporary)
        os.chmod(temporary, mode)
        # Flushed to disk before the move: otherwise a power cut can persist the rename but
        # not the content, leaving an empty file where the old labels were.
        with open(temporary, "rb") as file:
            os.fsync(file.fileno())
        _publish(temporary, path, exclusive=exclusive)
    except OSError as error:
        temporary.unlink(missing_ok=True)
        raise FileWriteError(path, error) from None
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path: str | Path, data: bytes, *, exclusive: bool = False) -> Path:
    """:func:`atomic_write` of ``data``."""
    return atomic_write(path, lambda temporary: temporary.write_bytes(data), exclusive=exclusive)


def atomic_write_text(path: str | Path, text: str, *, exclusive: bool = False) -> Path:
    """:func:`atomic_write_bytes` of ``text`` encoded as UTF-8."""
    return atomic_write_bytes(path, text.encode("utf-8"), exclusive=exclusive)


def atomic_write_all(files: Sequence[tuple[str | Path, bytes]]) -> list[Path]:
    """Write several files all or none: every temporary file is written and flushed first
    (a full disk stops it there, with nothing in place), then each is renamed to its name.

    Raises:
        UnsafeTargetError, FileWriteError, GraspStudioError: as :func:`atomic_write`.
    """
    staged: list[tuple[Path, Path]] = []
    try:
        for name, data in files:
            path = Path(name)
            check_replaceable(path)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except (FileExistsError, NotADirectoryError):
                raise GraspStudioError(f"{path}: a parent of it is a file, not a folder") from None
            temporary = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}.tmp")
            staged.append((temporary, path))
            try:
                with open(temporary, "xb") as file:
                    file.write(data)
                    file.flush()
                    os.fsync(file.fileno())
            except OSError as error:
                raise FileWriteError(path, error) from None
        for temporary, path in staged:
            try:
                _publish(temporary, path, exclusive=False)
            except OSError as error:
                raise FileWriteError(path, error) from None
    finally:
        for temporary, _ in staged:
            temporary.unlink(missing_ok=True)
    return [path for _, path in staged]


def is_disk_full(error: BaseException) -> bool:
    """Whether ``error`` is (or wraps) a full disk or an exceeded quota."""
    code = getattr(error, "errno", None)
    return code in (errno.ENOSPC, errno.EDQUOT)
