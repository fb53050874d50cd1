"""Teach: fine-tune the network on the saved label sets in the background (:class:`TeachJob`),
and the Teach panel of one tab (:class:`Teacher`); see docs/studio.md."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from grasp_studio.checkpoints import CheckpointError, read_checkpoint_info
from grasp_studio.finetune import (
    FinetuneConfig,
    FinetuneProgress,
    FinetuneResult,
    run_finetune,
    user_networks_dir,
)
from grasp_studio.label_sets import find_label_sets
from grasp_studio.resources import checkpoints_dir, default_data_path
from grasp_studio.studio import StudioError
from grasp_studio.studio.label_state import writable_folder
from grasp_studio.studio.panels import guarded

if TYPE_CHECKING:
    from grasp_studio.studio.network_registry import NetworkRegistry
    from grasp_studio.studio.server import Studio
    from grasp_studio.studio.view import ClientView

# The studio's fine-tuning: the defaults (one torch thread, so the other core keeps painting
# and predicting).
STUDIO_FINETUNE = FinetuneConfig()
# Progress-bar updates at most this often (each one is a message to the browser).
PROGRESS_INTERVAL_S = 0.25


class TeachJob:
    """One fine-tuning run on a thread of its own, cancellable between steps.

    Args:
        labels: The label files to learn from.
        checkpoint: The parent network.
        out: Folder for the new checkpoint.
        replay_data: The parent's training data (replayed if it matches), or None.
        config: Fine-tuning settings.
        protected: Folders never written to (the shipped checkpoints).
        on_progress: Called from the job's thread with each report.
        on_done: Called from the job's thread with the result (also when cancelled).
        on_error: Called from the job's thread with what it raised.
    """

    def __init__(
        self,
        labels: list[Path],
        *,
        checkpoint: Path,
        out: Path,
        replay_data: Path | None,
        config: FinetuneConfig = STUDIO_FINETUNE,
        protected: tuple[Path, ...] = (),
        on_progress: Callable[[FinetuneProgress], None] | None = None,
        on_done: Callable[[FinetuneResult], None] | None = None,
        on_error: Callable[[Exception], None] | None = None,
    ) -> None:
        self.labels = labels
        self.checkpoint = checkpoint
        self.out = out
        self.replay_data = replay_data
        self.config = config
        self.protected = protected
        self.on_progress = on_progress
        self.on_done = on_done
        self.on_error = on_error
        self.cancel_event = threading.Event()
        self.progress: FinetuneProgress | None = None
        self.result: FinetuneResult | None = None
        self.error: Exception | None = None
        self.thread = threading.Thread(target=self._run, daemon=True, name="studio-teach")

    @property
    def running(self) -> bool:
        """Whether the job has started and not finished."""
        return self.thread.is_alive()

    def start(self) -> TeachJob:
        """Start the run; returns the job."""
        self.thread.start()
        return self

    def cancel(self) -> None:
        """Stop after the current step; nothing is written."""
        self.cancel_event.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the job ends (for tests); returns whether it did."""
        self.thread.join(timeout)
        return not self.thread.is_alive()

    def _report(self, progress: FinetuneProgress) -> None:
        self.progress = progress
        if self.on_progress is not None:
            self.on_progress(progress)

    def _run(self) -> None:
        try:
            self.result = run_finetune(
                self.labels,
                checkpoint=self.checkpoint,
                out=self.out,
                replay_data=self.replay_data,
                config=self.config,
                protected=self.protected,
                progress=self._report,
                cancel=self.cancel_event,
            )
        except Exception as error:  # reported in the tab; the studio stays up
            self.error = error
            if self.on_error is not None:
                self.on_error(error)
            return
        if self.on_done is not None:
            self.on_done(self.result)


def taught_network_name(path: Path) -> str:
    """The Network-choice name of a taught checkpoint: its stem and IoU before → after."""
    stem = path.name.removesuffix(".safetensors")
    try:
        metrics = read_checkpoint_info(path).metrics
    except CheckpointError:
        return stem
    before, after = metrics.get("finetune_iou_before"), metrics.get("finetune_iou_after")
    if before is None or after is None or math.isnan(before) or math.isnan(after):
        return stem
    return f"{stem} · IoU {before:.2f}→{after:.2f}"


def register_taught_networks(registry: NetworkRegistry, folder: Path) -> list[str]:
    """Add the taught checkpoints of ``folder`` (those whose metadata names a parent) to the
    registry, each once; returns the names of those added."""
    added: list[str] = []
    if not folder.is_dir():
        return added
    known = {path.resolve() for path in registry.checkpoints.values()}
    for path in sorted(folder.glob("*.safetensors")):
        if path.resolve() in known:
            continue
        try:
            if "parent" not in read_checkpoint_info(path).training:
                continue
        except CheckpointError:
            continue  # a damaged file is not offered
        name = taught_network_name(path)
        registry.checkpoints[name] = path
        added.append(name)
    return added


def networks_dir(studio: Studio) -> Path:
    """Where the studio writes taught networks: the user's networks folder (which
    ``grasp-studio finetune`` writes to by default), or ``networks/`` in an explicit labels
    folder, so that ``--labels-dir X`` keeps every file the studio writes under X."""
    if studio.config.labels_dir is None:
        return user_networks_dir()
    return studio.labels_dir / "networks"


def saved_label_files(studio: Studio) -> list[Path]:
    """The label sets saved so far: those of the labels folder and of uploads, and those
    beside the objects when their folder is one the studio writes to (a read-only folder's
    label files are the objects' own, not the user's)."""
    folders = [studio.labels_dir, studio.uploads_dir]
    objects_dir = studio.config.objects_dir
    read_only = {folder.resolve() for folder in studio.config.read_only_dirs}
    if writable_folder(objects_dir) and objects_dir.resolve() not in read_only:
        folders.append(objects_dir)
    files: list[Path] = []
    for folder in folders:
        if folder.is_dir():
            files += [label for label, _ in find_label_sets(folder) if label not in files]
    return files


def replay_data_path() -> Path | None:
    """The paper's dataset where ``grasp-studio data download`` puts it, if it is there."""
    path = default_data_path()
    return path.resolve() if path.exists() else None


def prediction_labels(session: Any) -> np.ndarray:
    """Per base point of the session: whether it lies in a voxel the latest result predicts
    graspable (what "Accept prediction as labels" paints).

    Raises:
        StudioError: no prediction yet.
    """
    result = session.result
    if result is None or session.object is None:
        raise StudioError("no prediction yet: wait for it, then accept it")
    index = result.grid.transform.world_to_index(session.base_points)
    return result.graspable_voxels[tuple(index.T)]


class Teacher:
    """The Teach panel of one tab.

    Args:
        view: The tab.
    """

    def __init__(self, view: ClientView) -> None:
        self.view = view
        self.job: TeachJob | None = None
        self.config = STUDIO_FINETUNE
        self._last_progress = 0.0
        gui = view.client.gui
        with view.gui.tabs.add_tab("Teach"):
            handles: dict[str, Any] = {
                "teach": gui.add_button(
                    "Teach from saved labels",
                    color="orange",
                    hint="Fine-tune the chosen network on every label set saved so far",
                ),
                "teach_cancel": gui.add_button("Cancel teaching", disabled=True),
                "teach_progress": gui.add_progress_bar(0, visible=False),
                "teach_info": gui.add_markdown(""),
                "accept_prediction": gui.add_button(
                    "Accept prediction as labels",
                    hint="The predicted graspable points become the labels (one undo step)",
                ),
            }
        view.gui.handles.update(handles)
        handles["teach"].on_click(guarded(view, self.teach, "Teach"))
        handles["teach_cancel"].on_click(guarded(view, self.cancel, "Teach"))
        handles["accept_prediction"].on_click(
            guarded(view, self.accept_prediction, "Accept prediction")
        )
        registry = view.studio.registry
        if register_taught_networks(registry, networks_dir(view.studio)):
            self.list_networks()

    # --- teaching ------------------------------------------------------------------------

    @property
    def running(self) -> bool:
        """Whether this tab's teaching runs."""
        return self.job is not None and self.job.running

    def teach(self) -> TeachJob:
        """Save this tab's unsaved labels, then fine-tune on every saved label set.

        Raises:
            StudioError: teaching runs already, no label set is saved, or the chosen network
                has no checkpoint.
        """
        view, studio = self.view, self.view.studio
        for other in list(studio.views.values()):
            teacher = getattr(other, "teacher", None)
            if teacher is not None and teacher.running:
                raise StudioError("teaching runs already (one at a time: they share the CPU)")
        session = view.session
        if session.object is not None and session.labels.dirty and session.labels.labels.any():
            session.save_labels()
        labels = saved_label_files(studio)
        if not labels:
            raise StudioError("no saved labels yet: paint an object and save its labels first")
        parent = studio.registry.checkpoints.get(session.network)
        if parent is None or not parent.is_file():
            raise StudioError(f"{session.network}: no checkpoint to teach")
        job = TeachJob(
            labels,
            checkpoint=parent,
            out=networks_dir(studio),
            replay_data=replay_data_path(),
            config=self.config,
            protected=(checkpoints_dir(),),
            on_progress=self._progress,
            on_done=self._done,
            on_error=self._failed,
        )
        g = view.gui
        g.teach.disabled, g.teach_cancel.disabled = True, False
        g.teach_progress.value, g.teach_progress.visible = 0, True
        g.teach_info.content = f"Teaching **{session.network}** from {len(labels)} label sets…"
        # Published once started, so that whoever sees the job can wait on it.
        self.job = job.start()
        return self.job

    def cancel(self) -> None:
        """Cancel the running teaching (nothing is written)."""
        if self.job is not None:
            self.job.cancel()
            self.view.gui.teach_info.content = "Cancelling after the current step…"

    def _progress(self, progress: FinetuneProgress) -> None:
        now = time.monotonic()
        if progress.fraction < 1.0 and now - self._last_progress < PROGRESS_INTERVAL_S:
            return
        self._last_progress = now
        g = self.view.gui
        g.teach_progress.value = round(100 * progress.fraction, 1)
        loss = "" if math.isnan(progress.loss) else f" · loss {progress.loss:.3f}"
        g.teach_info.content = (
            f"{progress.phase.capitalize()} · step {progress.step}/{progress.steps}{loss} · "
            f"{progress.seconds:.0f} s"
        )

    def _finish_gui(self) -> None:
        g = self.view.gui
        g.teach.disabled, g.teach_cancel.disabled = False, True
        g.teach_progress.visible = False

    def _done(self, result: FinetuneResult) -> None:
        self._finish_gui()
        if result.cancelled or result.checkpoint is None:
            self.view.gui.teach_info.content = f"Cancelled after {result.steps} steps; "
            self.view.gui.teach_info.content += "nothing written."
            return
        name = taught_network_name(result.checkpoint)
        self.view.studio.registry.checkpoints[name] = result.checkpoint
        self.list_networks()
        self.view.gui.teach_info.content = (
            f"**{name}**: learnt from {result.n_objects} label sets in {result.steps} steps "
            f"({result.seconds:.0f} s). IoU on {result.n_eval_objects} {result.evaluated_on} "
            f"objects: {result.iou_before:.2f} → {result.iou_after:.2f}. "
            f"Replay: {result.replay_note}."
        )
        self.view.notify("Network taught", f"{name}\n{result.checkpoint}", color="green")
        # The tab that taught it switches to it (its callback re-predicts).
        self.view.gui.network.value = name

    def _failed(self, error: Exception) -> None:
        self._finish_gui()
        self.view.gui.teach_info.content = f"**Teaching failed:** {error}"
        self.view.report(error, "Teaching failed")

    def list_networks(self) -> None:
        """Every tab's Network choice lists the registry's networks (the choice is kept)."""
        available = self.view.studio.registry.available()
        for view in [*self.view.studio.views.values(), self.view]:
            dropdown = view.gui.network
            if tuple(dropdown.options) != tuple(available):
                dropdown.options = available

    # --- accept prediction ---------------------------------------------------------------

    def accept_prediction(self) -> None:
        """The predicted graspable points become the labels (one undoable stroke)."""
        session = self.view.session
        labels = prediction_labels(session)
        if not labels.any():
            raise StudioError("the network predicts no graspable part here: nothing to accept")
        self.view.painter.label_change(session.labels.replace(labels))
