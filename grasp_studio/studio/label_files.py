"""Label files of a tab: save, download, load an upload, restore the autosave, export.

The files themselves are written by :class:`~grasp_studio.studio.session.StudioSession`
(atomically, previous versions kept as ``.bak``); :class:`LabelFiles` connects them to the
Labels panel and runs the autosave timer. A save that finds the file changed since this tab
read it (another tab saved) asks in a modal: reload theirs, keep mine, or save mine as a copy.
An autosave that fails (a full disk) is reported once, retried at every tick, and reported
again when it succeeds.
"""

from __future__ import annotations

import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from grasp_studio.errors import GraspStudioError
from grasp_studio.studio import StudioError
from grasp_studio.studio.catalogue import MAX_UPLOAD_BYTES
from grasp_studio.studio.session import LabelConflictError

if TYPE_CHECKING:
    from grasp_studio.studio.view import ClientView

AUTOSAVE_SECONDS = 20.0
CONFLICT_CHOICES = ("reload", "keep mine", "copy", "cancel")


class LabelFiles:
    """The Labels panel's file actions, and the autosave timer.

    Args:
        view: The tab.
    """

    def __init__(self, view: ClientView) -> None:
        self.view = view
        self.thread = threading.Thread(
            target=self._autosave_loop, daemon=True, name="studio-autosave"
        )
        self.conflict: Any = None  # the open "file changed" modal, if any
        self.autosave_failing = False

    def _label_name(self) -> str | None:
        return self.view.gui.label_name.value.strip() or None

    def save(self) -> None:
        """Save (atomically, previous version kept as .bak); ask if the file changed."""
        try:
            path, backup = self.view.session.save_labels(self._label_name())
        except LabelConflictError as conflict:
            self.ask(conflict)
            return
        self._saved(path, backup)

    def _saved(self, path: Path, backup: Path | None) -> None:
        note = f" (previous version: {backup.name})" if backup else ""
        self.view.notify("Labels saved", f"{path}{note}", color="green")
        self.view.painter.update_agreement()
        self.view.folder.update()

    def ask(self, conflict: LabelConflictError) -> None:
        """Open the modal that asks what to do with a label file changed elsewhere."""
        if self.conflict is not None:
            self.conflict.close()
        gui = self.view.client.gui
        name = self._label_name()
        with gui.add_modal("Labels changed on disk") as modal:
            gui.add_markdown(
                f"**{conflict.path.name}** was saved elsewhere (another tab?) since this tab "
                "loaded it. Nothing is overwritten unless you choose so."
            )
            labels = {
                "reload": "Reload theirs (yours stay in Undo)",
                "keep mine": "Keep mine (theirs kept as .bak)",
                "copy": "Save mine as a copy",
                "cancel": "Cancel",
            }
            for choice in CONFLICT_CHOICES:
                color: Literal["red"] | None = "red" if choice == "keep mine" else None
                button = gui.add_button(labels[choice], color=color)
                button.on_click(self._choice_callback(choice, name))
        self.conflict = modal

    def _choice_callback(self, choice: str, name: str | None) -> Callable[[Any], None]:
        def callback(_: Any) -> None:
            try:
                with self.view.lock:
                    self.resolve(choice, name)
            except Exception as error:  # shown to the user; the studio stays up
                self.view.report(error, "Save failed")

        return callback

    def resolve(self, choice: str, name: str | None) -> Path | None:
        """Do what the person chose in the modal; returns the file written or read."""
        if self.conflict is not None:
            self.conflict.close()
            self.conflict = None
        session = self.view.session
        if choice == "reload":
            path = session.reload_labels(name)
            self.view.painter.label_change(True)
            self.view.notify("Labels reloaded", f"{path} (Undo brings yours back)")
            return path
        if choice == "keep mine":
            path, backup = session.save_labels(name, overwrite=True)
            self._saved(path, backup)
            return path
        if choice == "copy":
            path = session.save_labels_copy(name)
            session.labels.mark_saved()
            self.view.notify("Labels saved as a copy", str(path), color="green")
            self.view.folder.update()
            return path
        return None

    def download(self) -> None:
        """Send the label file to the browser."""
        session = self.view.session
        name = session.label_path(self._label_name()).name
        self.view.client.send_file_download(name, session.labels_file_bytes())

    def load_upload(self, upload: Any) -> None:
        """Load an uploaded label file (one undoable step)."""
        if len(upload.content) > MAX_UPLOAD_BYTES:
            raise StudioError(f"{upload.name}: larger than {MAX_UPLOAD_BYTES // 2**20} MB")
        with tempfile.TemporaryDirectory() as folder, self.view.lock:
            path = Path(folder) / "labels.npz"
            path.write_bytes(upload.content)
            self.view.session.load_labels(path)
            self.view.painter.label_change(True)

    def restore_autosave(self) -> None:
        """Load the autosave (one undoable step)."""
        autosave = self.view.session.newer_autosave()
        if autosave is not None:
            self.view.session.load_labels(autosave)
            self.view.painter.label_change(True)
        self.view.gui.restore.visible = False

    def export_dataset(self) -> None:
        """Write the paper's dataset layout into the labels folder."""
        session = self.view.session
        out = self.view.studio.labels_dir / "export" / session.require_object().name
        models, labels = session.export_dataset(out)
        self.view.notify("Exported", f"{models}\n{labels}", color="green")

    def autosave_once(self) -> None:
        """One autosave tick: a failure is reported once (not at every retry), and the
        recovery when a later tick succeeds."""
        try:
            with self.view.lock:
                self.view.session.autosave()
        except (GraspStudioError, OSError) as error:
            if not self.autosave_failing:
                self.autosave_failing = True
                self.view.notify(
                    "Autosave failed",
                    f"{error}; retried every {AUTOSAVE_SECONDS:g} s",
                    color="red",
                )
            return
        if self.autosave_failing:
            self.autosave_failing = False
            self.view.notify("Autosave works again", "your labels are autosaved", color="green")

    def _autosave_loop(self) -> None:
        while not self.view.closed.wait(AUTOSAVE_SECONDS):
            try:
                self.autosave_once()
            except Exception as error:  # a bug: reported, and the timer keeps running
                self.view.report(error, "Autosave failed")
