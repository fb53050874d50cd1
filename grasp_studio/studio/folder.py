"""Labelling a whole folder: Next / Previous, each object's status, progress, export in one step.

``grasp-studio app --objects DIR`` lists the object files of DIR. :class:`FolderProgress`
(plain, no viser) says which of them are *unlabelled*, *labelled* (a label file is saved where
the studio saves that object's labels) or *exported* (the label file as it is now went into the
last folder export), and exports every labelled object to the dataset layout, one
``{category}_point_cloud_*.npy`` pair per category, each object at the density the network
sees (:func:`grasp_studio.label_sets.label_set_grids`). :class:`FolderPanel` is the Folder tab
of one tab: Previous / Next (keys P / N; the labels of the object left are saved first when
they changed), the progress line ("12 of 40 labelled") and the status list.
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from grasp_studio.dataset import LABELS_SUFFIX, MODELS_SUFFIX
from grasp_studio.errors import GraspStudioError
from grasp_studio.label_sets import label_set_grids, load_label_set
from grasp_studio.objects import check_name
from grasp_studio.safe_files import atomic_write_bytes, atomic_write_text
from grasp_studio.studio import StudioError
from grasp_studio.studio.panels import Hotkey, guarded

if TYPE_CHECKING:
    from grasp_studio.studio.catalogue import CatalogueEntry
    from grasp_studio.studio.view import ClientView

Status = Literal["unlabelled", "labelled", "exported"]
# What the export remembers: object file → hash of the label file it exported.
MANIFEST = "exported.json"
STATUS_MARKS = {"unlabelled": "○", "labelled": "●", "exported": "✔"}


def _file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@dataclass(frozen=True)
class FolderItem:
    """One object of the folder and where its labels are saved."""

    entry: CatalogueEntry
    label_path: Path


class FolderProgress:
    """The objects of a folder and how far their labelling is.

    Args:
        entries: The catalogue entries of object files, in order.
        label_path: Where the labels of an object file are saved (the session's rule).
        export_dir: Where :meth:`export` writes the dataset layout and its manifest.
    """

    def __init__(
        self,
        entries: list[CatalogueEntry],
        label_path: Callable[[Path], Path],
        export_dir: Path,
    ) -> None:
        self.items = [
            FolderItem(entry, label_path(entry.path)) for entry in entries if entry.path is not None
        ]
        self.export_dir = export_dir

    def __len__(self) -> int:
        return len(self.items)

    def _manifest(self) -> dict[str, str]:
        try:
            data = json.loads((self.export_dir / MANIFEST).read_text())
        except (OSError, ValueError):
            return {}
        return data if isinstance(data, dict) else {}

    def statuses(self) -> list[Status]:
        """The status of every object, in order."""
        exported = self._manifest()
        out: list[Status] = []
        for item in self.items:
            if not item.label_path.is_file():
                out.append("unlabelled")
            elif exported.get(str(item.entry.path)) == _file_hash(item.label_path):
                out.append("exported")
            else:
                out.append("labelled")
        return out

    def summary(self, statuses: list[Status] | None = None) -> str:
        """The progress line: ``12 of 40 labelled`` (and how many of them are exported)."""
        statuses = self.statuses() if statuses is None else statuses
        labelled = sum(s != "unlabelled" for s in statuses)
        exported = statuses.count("exported")
        line = f"{labelled} of {len(statuses)} labelled"
        return line + (f" · {exported} exported" if exported else "")

    def index(self, path: Path | None) -> int | None:
        """Position of the object file ``path`` (None: not a file of the folder)."""
        for position, item in enumerate(self.items):
            if path is not None and item.entry.path == path:
                return position
        return None

    def neighbour(self, path: Path | None, step: int) -> CatalogueEntry | None:
        """The entry ``step`` places from the object file ``path`` (clamped to the ends; the
        first one when ``path`` is not in the folder); None for an empty folder."""
        if not self.items:
            return None
        position = self.index(path)
        if position is None:
            return self.items[0].entry
        return self.items[min(max(position + step, 0), len(self.items) - 1)].entry

    def export(self) -> tuple[list[Path], int]:
        """Export every labelled object to the dataset layout (one pair per category).

        Returns:
            The files written and the number of objects in them.

        Raises:
            StudioError: no labelled object.
            LabelSetError: a label file that does not fit its object (named).
        """
        grids: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        exported: dict[str, str] = {}
        for item, status in zip(self.items, self.statuses(), strict=True):
            if status == "unlabelled":
                continue
            assert item.entry.path is not None
            label_set = load_label_set(item.label_path, item.entry.path)
            category = check_name(label_set.category or "custom", what="category")
            grids.setdefault(category, []).append(label_set_grids(label_set))
            exported[str(item.entry.path)] = _file_hash(item.label_path)
        if not grids:
            raise StudioError("nothing to export: no object of the folder is labelled yet")
        written = []
        for category, pairs in grids.items():
            for suffix, array in (
                (MODELS_SUFFIX, np.stack([p[0] for p in pairs])),
                (LABELS_SUFFIX, np.stack([p[1] for p in pairs])),
            ):
                buffer = io.BytesIO()
                # float64 0/1, as the published dataset.
                np.save(buffer, array.astype(np.float64), allow_pickle=False)
                path = self.export_dir / f"{category}{suffix}"
                written.append(atomic_write_bytes(path, buffer.getvalue()))
        # The manifest last: an object counts as exported only once its grids are on disk.
        atomic_write_text(self.export_dir / MANIFEST, json.dumps(exported, indent=1))
        return written, len(exported)


class FolderPanel:
    """The Folder tab of one tab: Previous / Next, progress, statuses, export.

    Args:
        view: The tab.
    """

    def __init__(self, view: ClientView) -> None:
        self.view = view
        gui = view.client.gui
        with view.gui.tabs.add_tab("Folder"):
            with gui.add_folder("Objects", expand_by_default=True):
                handles: dict[str, Any] = {
                    "folder_previous": gui.add_button("Previous (P)"),
                    "folder_next": gui.add_button("Next (N)", color="orange"),
                }
            handles.update(
                {
                    "folder_progress": gui.add_markdown(""),
                    "folder_export": gui.add_button(
                        "Export all labelled",
                        hint="Every labelled object to the dataset layout, one pair per category",
                    ),
                    "folder_list": gui.add_markdown(""),
                }
            )
        view.gui.handles.update(handles)
        handles["folder_previous"].on_click(guarded(view, lambda: self.step(-1), "Previous"))
        handles["folder_next"].on_click(guarded(view, lambda: self.step(1), "Next"))
        handles["folder_export"].on_click(guarded(view, self.export, "Export failed"))
        steps: tuple[tuple[str, Hotkey, int], ...] = (
            ("Next object", "N", 1),
            ("Previous object", "P", -1),
        )
        for label, key, step in steps:
            command = gui.add_command(label, hotkey=key)
            command.on_trigger(guarded(view, functools.partial(self.step, step), label))

    def progress(self) -> FolderProgress:
        """The folder's objects as the studio lists them now (uploads included)."""
        studio = self.view.studio
        entries = [entry for entry in studio.catalogue.entries() if entry.path is not None]
        folder_name = check_name(
            studio.config.objects_dir.resolve().name or "objects", what="folder name"
        )
        return FolderProgress(
            entries,
            self.view.session.file_label_path,
            studio.labels_dir / "export" / folder_name,
        )

    def step(self, step: int) -> None:
        """Save the current labels if they changed, then open the next (or previous) object."""
        session = self.view.session
        if session.object is not None and session.labels.dirty:
            session.save_labels()
        folder = self.progress()
        entry = folder.neighbour(session.object_path, step)
        if entry is None:
            raise StudioError("the folder has no object files")
        self.view.select_entry(entry)
        # Read the following object while this one is looked at: the next step is quicker.
        following = folder.neighbour(entry.path, step)
        if following is not None and following is not entry:
            catalogue = self.view.studio.catalogue
            self.view.studio.executor.submit(catalogue.object_for, following)

    def update(self) -> None:
        """Write the progress line and the status list (the open object in bold)."""
        folder = self.progress()
        statuses = folder.statuses()
        current = self.view.session.object_path
        g = self.view.gui
        g.folder_progress.content = f"**{folder.summary(statuses)}**"
        rows = []
        for item, status in zip(folder.items, statuses, strict=True):
            name = item.entry.label
            shown = f"**{name}**" if item.entry.path == current else name
            rows.append(f"{STATUS_MARKS[status]} {shown} · {status}")
        g.folder_list.content = "  \n".join(rows) or "No object files in this folder."

    def export(self) -> None:
        """Export every labelled object (after saving the open one's changed labels)."""
        session = self.view.session
        if session.object is not None and session.labels.dirty:
            session.save_labels()
        folder = self.progress()
        try:
            written, count = folder.export()
        except GraspStudioError:
            self.update()
            raise
        self.update()
        self.view.notify(
            "Folder exported",
            f"{count} objects → {folder.export_dir} ({len(written)} files)",
            color="green",
        )
