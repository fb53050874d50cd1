"""The one reader of archive members: dataset zips, ``.npz`` label files, ``.npy`` arrays and
safetensors checkpoints, each size checked against a limit before anything is allocated.

A 2 MB zip can declare members that inflate to gigabytes (a decompression bomb); an ``.npy``
header can declare a shape far larger than its file. Every reader here compares the declared
size with its limit first, then counts the bytes actually produced while reading, and refuses
with one line naming the member and the size. The limits are the largest real member of each
kind times a margin (see the constants).
"""

from __future__ import annotations

import io
import json
import os
import re
import struct
import zipfile
import zlib
from pathlib import Path
from typing import BinaryIO

import numpy as np

from grasp_studio.errors import GraspStudioError

# The paper's dataset: its largest member (chair grids, float64) is 36 MB; ~1000 models of
# one category fit.
DATASET_MEMBER_LIMIT = 256 * 2**20
# A label file's largest member: 2 million points (48 MB) or per-face labels of the largest
# mesh loaded (2 million faces, 2 MB).
LABEL_MEMBER_LIMIT = 128 * 2**20
# The shipped networks weigh 5 to 6 MB.
CHECKPOINT_LIMIT = 256 * 2**20
# A checkpoint's header: a few hundred tensor entries and the training record (its label
# file list included) take well under a megabyte.
SAFETENSORS_HEADER_LIMIT = 16 * 2**20
# JSON headers nest a handful of levels; the parser recurses once per level.
MAX_JSON_DEPTH = 64
_READ_CHUNK = 2**20


class ArchiveError(GraspStudioError):
    """An archive member is damaged, or larger than its limit; the message names it."""


def describe_size(size: int) -> str:
    """``size`` bytes as a short human figure (``1.0 GiB``, ``12.3 MiB``, ``512 B``)."""
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if size >= scale:
            return f"{size / scale:.1f} {unit}"
    return f"{size} B"


def _too_large(where: str, what: str, size: int, limit: int) -> ArchiveError:
    return ArchiveError(
        f"{where}: {what} {describe_size(size)}, above the {describe_size(limit)} limit "
        "(a damaged file or a decompression bomb)"
    )


def zip_member_names(path: str | Path) -> list[str]:
    """Names of the members of a zip file.

    Raises:
        ArchiveError: not a readable zip file.
    """
    try:
        with zipfile.ZipFile(path) as archive:
            return archive.namelist()
    except (zipfile.BadZipFile, OSError) as error:
        raise ArchiveError(f"{path}: not a zip file ({error})") from None


def read_zip_member(path: str | Path, member: str, *, limit: int) -> bytes:
    """The decompressed bytes of one zip member, refused if it is or declares more than
    ``limit`` bytes.

    Raises:
        ArchiveError: missing member, damaged data, or a size above ``limit``.
    """
    where = f"{path}: {member}"
    try:
        with zipfile.ZipFile(path) as archive:
            info = archive.getinfo(member)
            if info.file_size > limit:
                raise _too_large(where, "declares", info.file_size, limit)
            chunks, total = [], 0
            with archive.open(info) as stream:
                while chunk := stream.read(_READ_CHUNK):
                    total += len(chunk)
                    if total > limit:  # more than declared: zipfile should stop, but be sure
                        raise _too_large(where, "inflates past", total, limit)
                    chunks.append(chunk)
    except KeyError:
        raise ArchiveError(f"{where}: no such member") from None
    except (zipfile.BadZipFile, zlib.error, OSError, EOFError, NotImplementedError) as error:
        raise ArchiveError(f"{where}: damaged archive member ({error})") from None
    return b"".join(chunks)


def _npy_declared_bytes(stream: BinaryIO, where: str) -> tuple[int, int]:
    """``(declared data bytes, header length)`` of an ``.npy`` stream positioned at its start."""
    from numpy.lib import format as npy_format

    try:
        version = npy_format.read_magic(stream)
        if version == (1, 0):
            shape, _, dtype = npy_format.read_array_header_1_0(stream)
        else:
            shape, _, dtype = npy_format.read_array_header_2_0(stream)
    except Exception as error:  # numpy raises several types (even tokenize's) for a bad header
        raise ArchiveError(f"{where}: cannot be read as a .npy array ({error})") from None
    if dtype.hasobject:
        raise ArchiveError(f"{where}: holds Python objects (pickles are refused)")
    return int(np.prod(shape, dtype=np.float64) * dtype.itemsize), stream.tell()


def load_npy(content: bytes | Path, *, name: str, limit: int) -> np.ndarray:
    """An ``.npy`` array from bytes or a file, its declared size checked against ``limit`` and
    against the data actually there before it is read (no pickles).

    Raises:
        ArchiveError: unreadable, pickled, truncated, or larger than ``limit``.
    """
    if isinstance(content, bytes):
        return _load_npy_stream(io.BytesIO(content), len(content), name, limit)
    try:
        with Path(content).open("rb") as file:
            return _load_npy_stream(file, os.fstat(file.fileno()).st_size, name, limit)
    except OSError as error:
        raise ArchiveError(f"{name}: cannot be read ({error.strerror or error})") from None


def _load_npy_stream(stream: BinaryIO, total: int, name: str, limit: int) -> np.ndarray:
    declared, header = _npy_declared_bytes(stream, name)
    if declared > limit:
        raise _too_large(name, "declares", declared, limit)
    if total - header < declared:
        raise ArchiveError(
            f"{name}: truncated .npy array (declares {describe_size(declared)}, "
            f"holds {describe_size(total - header)})"
        )
    stream.seek(0)
    try:
        return np.load(stream, allow_pickle=False)
    except Exception as error:  # numpy raises several types for a damaged file
        raise ArchiveError(f"{name}: cannot be read as a .npy array ({error})") from None


def load_npz(path: str | Path, *, limit: int = LABEL_MEMBER_LIMIT) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` archive (``np.savez`` names), each member read by
    :func:`read_zip_member` and :func:`load_npy`.

    Raises:
        ArchiveError: not a zip, a damaged or pickled member, or one larger than ``limit``.
    """
    arrays = {}
    for member in zip_member_names(path):
        key = member[: -len(".npy")] if member.endswith(".npy") else member
        data = read_zip_member(path, member, limit=limit)
        arrays[key] = load_npy(data, name=f"{path}: {member}", limit=limit)
    return arrays


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


def strict_json(text: str | bytes, *, max_depth: int = MAX_JSON_DEPTH) -> object:
    """``json.loads`` of an untrusted header: nesting deeper than ``max_depth`` (checked
    before parsing: the parser recurses) and ``Infinity`` / ``NaN`` are refused.

    Raises:
        ValueError: damaged JSON, too deep, or a non-finite number.
    """
    if isinstance(text, bytes):
        text = text.decode("utf-8")
    # Brackets inside strings do not nest: strip the strings, then count.
    depth = deepest = 0
    for match in re.finditer(r"[\[\]{}]", re.sub(r'"(?:[^"\\]|\\.)*"', "", text)):
        if match.group() in "[{":
            depth += 1
            deepest = max(deepest, depth)
            if deepest > max_depth:
                raise ValueError(f"nested deeper than {max_depth} levels")
        else:
            depth -= 1
    return json.loads(text, parse_constant=_refuse_constant)


def _whole(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def check_safetensors(path: str | Path, *, limit: int = CHECKPOINT_LIMIT) -> dict[str, object]:
    """Check a safetensors file's header (size, nesting, number types, each tensor's dtype,
    shape and offsets) and its declared tensor bytes against ``limit`` and its file size
    before the library allocates them.

    Returns:
        The header: tensor name → ``{"dtype", "shape", "data_offsets"}``, and
        ``__metadata__``.

    Raises:
        ArchiveError: an unreadable or malformed header, or tensors declared larger than
            ``limit`` or than the file holds.
    """
    path = Path(path)
    try:
        with path.open("rb") as file:
            size = path.stat().st_size
            (header_length,) = struct.unpack("<Q", file.read(8).ljust(8, b"\0"))
            if header_length > min(size - 8, limit, SAFETENSORS_HEADER_LIMIT):
                raise ArchiveError(
                    f"{path}: not a safetensors file (a {describe_size(header_length)} header "
                    f"in a {describe_size(size)} file)"
                )
            header = strict_json(file.read(header_length))
    except (OSError, ValueError, UnicodeDecodeError) as error:
        raise ArchiveError(f"{path}: not a readable safetensors checkpoint ({error})") from None
    if not isinstance(header, dict):
        raise ArchiveError(f"{path}: not a safetensors file (its header is not an object)")
    declared = 0
    for name, entry in header.items():
        if name == "__metadata__":
            if not isinstance(entry, dict) or not all(isinstance(v, str) for v in entry.values()):
                raise ArchiveError(f"{path}: damaged safetensors header (__metadata__)")
            continue
        offsets = entry.get("data_offsets") if isinstance(entry, dict) else None
        shape = entry.get("shape") if isinstance(entry, dict) else None
        if not (
            isinstance(entry, dict)
            and isinstance(entry.get("dtype"), str)
            and isinstance(shape, list)
            and all(_whole(n) for n in shape)
            and isinstance(offsets, list)
            and len(offsets) == 2
            and all(_whole(n) for n in offsets)
            and offsets[0] <= offsets[1]
        ):
            raise ArchiveError(f"{path}: damaged safetensors header (tensor {name[:60]!r})")
        declared = max(declared, offsets[1])
    if declared > limit:
        raise _too_large(str(path), "declares tensors of", declared, limit)
    if declared > size - 8 - header_length:
        raise ArchiveError(
            f"{path}: truncated checkpoint (declares {describe_size(declared)} of tensors, "
            f"holds {describe_size(size - 8 - header_length)})"
        )
    return header
