"""Atomic file writes: a reader never sees a half-written file, a crash never leaves one.

Every stage that writes (labels, plans, replays, trial logs, plots, caches) goes through these
functions: :func:`atomic_write` for writers that need a file name (a library's ``save``), the
other two for bytes and text already in memory.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable
from pathlib import Path


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Let ``write`` fill a temporary file beside ``path``, then rename it over ``path``.

    The temporary file is hidden, unique to this call (process id and a random part, so
    concurrent writers never share one) and lies in ``path``'s folder, so the rename is atomic.
    Its name ends in ``.tmp``, not in ``path``'s suffix: a writer that picks its format from the
    file name (matplotlib's ``savefig``, numpy's ``savez``) must be told the format or be given
    an open file. On any failure the temporary file is removed and the error re-raised.

    Args:
        path: The file to create or replace; missing parent folders are created.
        write: Called with the temporary file's path (the file exists, empty); writes the
            whole content there. Its return value is ignored.

    Returns:
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        # open(..., "xb") (unlike mkstemp's 0600) gives the usual umask permissions; they are
        # restored after ``write`` in case it replaced the file with one of its own.
        with open(temporary, "xb") as file:
            mode = os.fstat(file.fileno()).st_mode & 0o777
        write(temporary)
        os.chmod(temporary, mode)
        # Flushed to disk before the rename: otherwise a power cut can persist the rename but
        # not the content, leaving an empty file where the old labels were.
        with open(temporary, "rb") as file:
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """:func:`atomic_write` of ``data``."""
    return atomic_write(path, lambda temporary: temporary.write_bytes(data))


def atomic_write_text(path: str | Path, text: str) -> Path:
    """:func:`atomic_write_bytes` of ``text`` encoded as UTF-8."""
    return atomic_write_bytes(path, text.encode("utf-8"))
