"""The objects a tab can open: files of the objects folder, generated objects and uploads.

:class:`Catalogue` lists them (the paper's categories first) and loads each once for all tabs;
an upload is checked, kept under the uploads folder and added to the list.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

from grasp_studio.objects import (
    GENERATED_CATEGORIES,
    KNOWN_CATEGORIES,
    LABEL_SUFFIX,
    MESH_SUFFIXES,
    POINT_CLOUD_SUFFIXES,
    GraspObject,
    generate_object,
    guess_category,
    list_object_files,
    load_object,
)
from grasp_studio.studio import StudioError

# Uploads arrive whole in memory (viser buffers them): refuse anything bigger than this.
MAX_UPLOAD_BYTES = 50 * 1024 * 1024
UPLOAD_SUFFIXES = tuple(sorted(set(MESH_SUFFIXES + POINT_CLOUD_SUFFIXES)))


@dataclass(frozen=True)
class CatalogueEntry:
    """One object on offer: a file, or a generated (category, seed) pair."""

    label: str
    path: Path | None = None
    category: str | None = None
    seed: int = 0


class Catalogue:
    """The objects on offer, in dropdown order, each loaded once and shared by all tabs.

    Args:
        entries: The initial entries (see :func:`build_catalogue`).
    """

    def __init__(self, entries: list[CatalogueEntry]) -> None:
        self._entries = list(entries)
        self._objects: dict[str, GraspObject] = {}
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._entries)

    def __getitem__(self, index: int) -> CatalogueEntry:
        return self._entries[index]

    def entries(self) -> list[CatalogueEntry]:
        """The entries, in order (a copy)."""
        with self._lock:
            return list(self._entries)

    def labels(self) -> list[str]:
        """Dropdown labels, in order."""
        with self._lock:
            return [entry.label for entry in self._entries]

    def entry(self, label: str) -> CatalogueEntry:
        """The entry named ``label``.

        Raises:
            StudioError: no such entry.
        """
        with self._lock:
            for entry in self._entries:
                if entry.label == label:
                    return entry
        raise StudioError(f"no object named {label!r}")

    def add_file(self, path: Path) -> CatalogueEntry:
        """The entry of an object file, appended unless the file is listed already."""
        with self._lock:
            for entry in self._entries:
                if entry.path == path:
                    return entry
            labels = {entry.label for entry in self._entries}
            label = path.name if path.name not in labels else f"{path.name} ({path.parent.name})"
            entry = CatalogueEntry(label=label, path=path)
            self._entries.append(entry)
            return entry

    def object_for(self, entry: CatalogueEntry) -> GraspObject:
        """Load (once) the object of an entry."""
        with self._lock:
            cached = self._objects.get(entry.label)
        if cached is not None:
            return cached
        if entry.path is not None:
            obj = load_object(entry.path)
        else:
            obj = generate_object(entry.category or "mug", entry.seed)
        with self._lock:
            self._objects[entry.label] = obj
        return obj

    def remember(self, entry: CatalogueEntry, obj: GraspObject) -> None:
        """Keep an object loaded elsewhere (an upload parsed by its tab)."""
        with self._lock:
            self._objects[entry.label] = obj


def build_catalogue(folder: Path) -> list[CatalogueEntry]:
    """The object files of ``folder`` (label files skipped), the paper's categories first;
    without any, one generated object per known category so that there is always something."""
    files = []
    if folder.is_dir():
        files = [p for p in list_object_files(folder) if not p.name.endswith(LABEL_SUFFIX)]
    order = {category: rank for rank, category in enumerate(KNOWN_CATEGORIES)}

    def rank(path: Path) -> tuple[int, str]:
        return order.get(guess_category(path) or "", len(order)), path.name

    entries = [CatalogueEntry(label=path.name, path=path) for path in sorted(files, key=rank)]
    if not entries:
        for category in KNOWN_CATEGORIES:
            if category in GENERATED_CATEGORIES:
                entries.append(CatalogueEntry(label=f"generated {category}", category=category))
    return entries


def check_upload(name: str, content: bytes) -> tuple[str, str]:
    """Refuse an upload that is too large or of an unknown format.

    Returns:
        ``(stem safe as a file name, lower-case suffix)``.
    """
    name = Path(name).name
    if len(content) > MAX_UPLOAD_BYTES:
        raise StudioError(
            f"{name}: {len(content) / 2**20:.1f} MB, more than {MAX_UPLOAD_BYTES // 2**20} MB"
        )
    suffix = Path(name).suffix.lower()
    if suffix not in UPLOAD_SUFFIXES:
        raise StudioError(f"{name}: unsupported format; use {' '.join(UPLOAD_SUFFIXES)}")
    stem = "".join(c if c.isalnum() or c in "-_" else "_" for c in Path(name).stem)[:60]
    return stem or "upload", suffix


def upload_path(folder: Path, stem: str, suffix: str, content: bytes) -> tuple[Path, bool]:
    """Where an upload is kept: the same file uploaded again reuses its copy (and its labels);
    a different file never replaces an earlier upload of the same name.

    Returns:
        ``(path, whether it still has to be written)``.
    """
    folder.mkdir(parents=True, exist_ok=True)
    for index in range(1000):
        path = folder / (f"{stem}{suffix}" if index == 0 else f"{stem}-{index}{suffix}")
        if not path.exists():
            return path, True
        if path.read_bytes() == content:
            return path, False
    raise StudioError(f"{folder}: too many uploads named {stem}{suffix}")
