"""One browser tab: :class:`ClientView` holds its session, GUI and scene, and its parts.

Callbacks translate events into session calls and session state into scene updates;
everything heavy (prediction, planning, PyBullet) runs on the studio's worker pool and is drawn
when it finishes, unless a newer request made it stale. The parts of a tab:

* :attr:`ClientView.painter` (:mod:`~grasp_studio.studio.painting`): brush and label edits;
* :attr:`ClientView.label_files` (:mod:`~grasp_studio.studio.label_files`): label files;
* :attr:`ClientView.plan_view` (:mod:`~grasp_studio.studio.plan_view`): the drawn result;
* :attr:`ClientView.playback` (:mod:`~grasp_studio.studio.playback`): trials and replays;
* :attr:`ClientView.teacher` (:mod:`~grasp_studio.studio.teach`): the Teach tab;
* :attr:`ClientView.folder` (:mod:`~grasp_studio.studio.folder`): the Folder tab;

the GUI is assembled by :mod:`~grasp_studio.studio.panels`. This module opens objects and runs
the prediction life cycle (request → worker → draw).
"""

from __future__ import annotations

import threading
import traceback
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import viser

from grasp_studio.errors import GraspStudioError
from grasp_studio.objects import GraspObject, load_object
from grasp_studio.safe_files import NameTakenError, atomic_write_bytes
from grasp_studio.studio.catalogue import CatalogueEntry, check_upload, upload_path
from grasp_studio.studio.drawing import camera_pose, draw_object, draw_voxels
from grasp_studio.studio.folder import FolderPanel
from grasp_studio.studio.jobs import compute_pipeline
from grasp_studio.studio.label_files import LabelFiles
from grasp_studio.studio.painting import Painter
from grasp_studio.studio.panels import bind_commands, bind_panels, build_panels
from grasp_studio.studio.plan_view import PlanView
from grasp_studio.studio.playback import Playback
from grasp_studio.studio.runner import LatestOnlyRunner
from grasp_studio.studio.scene_tab import ScenePanel
from grasp_studio.studio.session import PipelineRequest
from grasp_studio.studio.teach import Teacher

if TYPE_CHECKING:
    from grasp_studio.studio.server import Studio


class ClientView:
    """One browser tab: its session, its GUI and its scene.

    Args:
        studio: The studio (shared resources).
        client: The viser client of this tab.
    """

    def __init__(self, studio: Studio, client: viser.ClientHandle) -> None:
        self.studio = studio
        self.client = client
        self.session = studio.new_session()
        self.pipeline_runner = LatestOnlyRunner(studio.executor)
        # Callbacks arrive from viser's thread pool, the event loop and our workers.
        self.lock = threading.RLock()
        self.nodes: dict[str, Any] = {}
        self.closed = threading.Event()
        self.applied = threading.Condition()
        self.applied_generation = -1
        self.painter = Painter(self)
        self.label_files = LabelFiles(self)
        self.plan_view = PlanView(self)
        self.playback = Playback(self)
        self.gui = build_panels(self)
        bind_panels(self)
        bind_commands(self)
        self.teacher = Teacher(self)
        self.folder = FolderPanel(self)
        self.scene_panel = ScenePanel(self)
        self.painter.bind_scene_events()

    # --- life cycle ----------------------------------------------------------------------

    def start(self) -> None:
        """Show the first object and start the playback / autosave timers."""
        self.playback.thread.start()
        self.label_files.thread.start()
        if len(self.studio.catalogue):
            self.select_entry(self.studio.catalogue[0])

    def close(self) -> None:
        """Stop the timers; autosave unsaved labels."""
        self.closed.set()
        try:
            with self.lock:
                self.session.autosave()
        except GraspStudioError:
            pass

    def notify(self, title: str, body: str, *, color: Literal["green", "red"] | None = None) -> Any:
        """A notification in this tab only."""
        return self.client.add_notification(
            title, body, color=color, auto_close_seconds=8.0 if color != "red" else None
        )

    def report(self, error: Exception, what: str) -> None:
        """Tell the user what went wrong (bad input: its message; a bug: also the console)."""
        if isinstance(error, GraspStudioError):
            self.notify(what, str(error), color="red")
            return
        # Anything else is a bug: keep the traceback on the console, tell the user briefly.
        traceback.print_exception(error)
        self.notify(what, f"internal error: {error!r}", color="red")

    def guard_upload(self, action: Any, event: Any, what: str) -> None:
        """Run an upload handler; it takes the lock itself once the file is parsed."""
        try:
            action(event.target.value)
        except Exception as error:  # shown to the user; the studio stays up
            self.report(error, what)

    # --- object --------------------------------------------------------------------------

    def select_chosen(self) -> None:
        """Open the object the dropdown names (unless it is open already)."""
        entry = self.studio.catalogue.entry(self.gui.object.value)
        if self.studio.catalogue.object_for(entry) is not self.session.object:
            self.select_entry(entry)

    def select_entry(self, entry: CatalogueEntry) -> None:
        """Open a catalogue object (the dropdown names it)."""
        self.show_object(self.studio.catalogue.object_for(entry), entry.path)
        self.follow_catalogue(entry.label)

    def upload_object(self, upload: Any) -> None:
        """Open an uploaded mesh / point cloud (checked, saved under the uploads folder)."""
        content, name = upload.content, Path(upload.name).name
        stem, suffix = check_upload(name, content)
        path, is_new = upload_path(self.studio.uploads_dir, stem, suffix, content)
        if is_new:
            try:
                atomic_write_bytes(path, content, exclusive=True)
            except NameTakenError:  # another tab's upload took the name meanwhile
                path, is_new = upload_path(self.studio.uploads_dir, stem, suffix, content)
                if is_new:
                    atomic_write_bytes(path, content, exclusive=True)
        try:
            obj = load_object(path)  # parsing may take a while: not under the lock
        except Exception:  # refused or a reader's bug: a file that does not load is not kept
            if is_new:
                path.unlink(missing_ok=True)
            raise
        catalogue = self.studio.catalogue
        entry = catalogue.add_file(path)
        catalogue.remember(entry, obj)
        with self.lock:
            self.show_object(obj, path)
            self.follow_catalogue(entry.label)
        # Other tabs list the upload too (appending keeps their choice valid: no callback).
        for other in list(self.studio.views.values()):
            if other is not self:
                other.gui.object.options = catalogue.labels()
        self.notify("Object loaded", f"{name}: {obj.size * 100:.1f} cm, category {obj.category}")

    def follow_catalogue(self, label: str) -> None:
        """The Object dropdown lists the catalogue and names ``label`` (the open object)."""
        dropdown = self.gui.object
        labels = self.studio.catalogue.labels()
        if tuple(dropdown.options) != tuple(labels):
            dropdown.options = labels
        if dropdown.value != label:
            dropdown.value = label  # select_chosen sees the open object: nothing reloads

    def show_object(self, obj: GraspObject, path: Path | None) -> None:
        """Make ``obj`` current, draw it and request a prediction."""
        self.session.set_object(obj, path)
        self.session.set_sampling(density=self.gui.density.value, noise_voxels=self.gui.noise.value)
        scene = self.client.scene
        for name in ("/plan", "/pred", "/replay", "/voxels", "/grasp"):
            scene.remove_by_name(name)
        self.plan_view.forget()
        self.playback.nodes = {}
        self.nodes = draw_object(scene, self.session, point_size=self.gui.point_size.value / 1e3)
        self.painter.bind_brush()
        self._frame_camera()
        self.draw_object_visibility()
        self.draw_voxel_grid()
        self._update_object_info()
        self.painter.update_agreement()
        self.playback.reset_gui()
        self.gui.restore.visible = self.session.newer_autosave() is not None
        self.folder.update()
        self.refresh()

    def _frame_camera(self) -> None:
        eye, target = camera_pose(self.session.base_points)
        self.client.camera.position = tuple(eye)
        self.client.camera.look_at = tuple(target)

    def set_sampling(self, *, density: float | None = None, noise: float | None = None) -> None:
        """Density / noise knob: re-sample the points, redraw, re-predict."""
        if self.session.object is None:
            return
        self.session.set_sampling(density=density, noise_voxels=noise)
        self.nodes["points"].points = self.session.input_points
        self.painter.recolor_points()
        self._update_object_info()
        self.refresh()

    def draw_object_visibility(self) -> None:
        """Apply the mesh / points checkboxes and the point size."""
        if not self.nodes:
            return
        obj = self.session.object
        self.nodes["mesh"].visible = bool(self.gui.show_mesh.value and obj and obj.mesh is not None)
        self.nodes["points"].visible = bool(self.gui.show_points.value)
        self.nodes["points"].point_size = float(self.gui.point_size.value) / 1000.0

    def draw_voxel_grid(self) -> None:
        """Show / hide the 32³ occupancy grid of the network's input."""
        scene = self.client.scene
        scene.remove_by_name("/voxels")
        if not self.gui.show_voxels.value or self.session.object is None:
            return
        from grasp_studio.voxelize import occupied_centres, voxelize_points

        grid = voxelize_points(self.session.input_points)
        centres = occupied_centres(grid.occupancy, grid.transform)
        draw_voxels(
            scene,
            "/voxels/occupied",
            centres,
            grid.transform.voxel_size,
            (150, 150, 160),
            opacity=0.25,
        )

    def _update_object_info(self) -> None:
        obj = self.session.object
        if obj is None:
            return
        self.gui.object_info.content = (
            f"**{obj.name}** · {obj.category or 'unknown category'} · "
            f"{obj.size * 100:.1f} cm · {len(self.session.input_points):,} points"
        )

    # --- prediction and planning ---------------------------------------------------------

    def set_network(self, name: str) -> None:
        """Switch the network and re-predict."""
        if name not in self.studio.registry.checkpoints:
            return
        self.session.network = name
        self.refresh()

    def set_knob(
        self,
        *,
        threshold: float | None = None,
        clusters: int | None = None,
        plan_from_labels: bool | None = None,
        planner: str | None = None,
    ) -> None:
        """Threshold / clusters / plan source / planner: re-plan (the prediction is cached)."""
        if planner is not None:
            self.session.planner = planner
        if threshold is not None:
            self.session.threshold = float(threshold)
        if clusters is not None:
            self.session.clusters = int(clusters)
        if plan_from_labels is not None:
            self.session.plan_from_labels = plan_from_labels
        self.refresh()

    def refresh(self) -> None:
        """Request a new prediction and plan for the current knobs (computed off the loop)."""
        if self.session.object is None:
            return
        available = self.studio.registry.available()
        if self.session.network not in available:
            self.gui.plan_info.content = (
                f"No checkpoint for **{self.session.network}**: "
                f"{self.studio.registry.checkpoints[self.session.network]} is missing."
            )
            if available and self.gui.network.options != tuple(available):
                self.gui.network.options = available
            return
        request = self.session.request()
        self.gui.busy.visible = True
        self.pipeline_runner.submit(
            lambda: compute_pipeline(request, self.studio.registry, self.studio.config.table_z),
            lambda result: self._apply_result(request, result),
            lambda error: self._pipeline_failed(request, error),
        )

    def _apply_result(self, request: PipelineRequest, result: Any) -> None:
        with self.lock:
            if self.closed.is_set():  # the tab went away while we computed
                return
            if self.session.accept(request, result):
                # One atomic update: the page never draws half a plan, and the end of the
                # block sends it at once (no wait for viser's next message window).
                with self.client.atomic():
                    self.plan_view.draw()
                    self.painter.update_agreement()
            self.gui.busy.visible = self.pipeline_runner.pending
        self._signal_applied(request.generation)

    def _pipeline_failed(self, request: PipelineRequest, error: Exception) -> None:
        with self.lock:
            if self.closed.is_set():
                return
            self.gui.busy.visible = self.pipeline_runner.pending
            if request.generation == self.session.generation:
                self.gui.plan_info.content = f"**Prediction failed:** {error}"
                self.report(error, "Prediction failed")
        self._signal_applied(request.generation)

    def _signal_applied(self, generation: int) -> None:
        with self.applied:
            self.applied_generation = max(self.applied_generation, generation)
            self.applied.notify_all()

    def wait_applied(self, generation: int, timeout: float = 30.0) -> bool:
        """Block until the result of ``generation`` (or a newer one) is drawn (for tests)."""
        with self.applied:
            return self.applied.wait_for(lambda: self.applied_generation >= generation, timeout)
