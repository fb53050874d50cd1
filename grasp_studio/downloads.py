"""Fetch a file over HTTP(S) into place: streamed, checked against its SHA-256, written
atomically (a failed or mismatching download leaves nothing behind). Used by
``grasp-studio data download``; see the README, Data."""

from __future__ import annotations

import hashlib
import urllib.error
import urllib.request
from collections.abc import Callable
from pathlib import Path

from grasp_studio.errors import GraspStudioError
from grasp_studio.safe_files import atomic_write

CHUNK_BYTES = 1 << 16


class DownloadError(GraspStudioError):
    """A download that failed or whose bytes are not the expected ones."""


def file_sha256(path: Path) -> str:
    """SHA-256 (hex) of a file, read in chunks."""
    digest = hashlib.sha256()
    with path.open("rb") as stream:
        for chunk in iter(lambda: stream.read(CHUNK_BYTES), b""):
            digest.update(chunk)
    return digest.hexdigest()


def download(
    url: str,
    path: Path,
    *,
    sha256: str,
    timeout_s: float = 60.0,
    progress: Callable[[int, int | None], None] | None = None,
) -> str:
    """Download ``url`` to ``path`` and return the SHA-256 of what was written.

    Args:
        url: An http(s) or file URL.
        path: Where the file goes; replaced only by a complete, matching download.
        sha256: Expected SHA-256 (hex, any case); empty: accept any content.
        timeout_s: Seconds to wait for the server at each read.
        progress: Called with (bytes so far, total bytes or None when the server gives no
            length) after every chunk.

    Raises:
        DownloadError: the server cannot be reached or fails, the download is cut short, or
            its SHA-256 is not ``sha256``.
    """
    expected = sha256.strip().lower()
    report = progress or (lambda _done, _total: None)

    def fetch(temporary: Path) -> None:
        digest = hashlib.sha256()
        try:
            with urllib.request.urlopen(url, timeout=timeout_s) as response:
                length = response.headers.get("Content-Length")
                total = int(length) if length and length.isdigit() else None
                done = 0
                with temporary.open("wb") as stream:
                    for chunk in iter(lambda: response.read(CHUNK_BYTES), b""):
                        stream.write(chunk)
                        digest.update(chunk)
                        done += len(chunk)
                        report(done, total)
        except urllib.error.HTTPError as error:
            raise DownloadError(f"{url}: the server answered {error.code} {error.reason}") from None
        except (urllib.error.URLError, OSError, ValueError) as error:
            reason = getattr(error, "reason", None) or error
            raise DownloadError(f"{url}: cannot be downloaded ({reason})") from None
        if total is not None and done != total:
            raise DownloadError(f"{url}: cut short ({done} of {total} bytes)")
        actual = digest.hexdigest()
        if expected and actual != expected:
            raise DownloadError(
                f"{url}: SHA-256 {actual} is not the expected {expected}; nothing was written"
            )
        found[0] = actual

    found = [""]
    atomic_write(path, fetch)
    return found[0]
