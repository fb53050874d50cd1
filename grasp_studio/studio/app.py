"""The browser studio: viser wiring only.

:class:`Studio` owns the server, the object catalogue, the networks and a worker pool;
each browser tab gets a :class:`ClientView` with its own :class:`StudioSession`, its own GUI
(``client.gui``) and its own scene (``client.scene``). Callbacks translate events into session
calls and session state into scene updates; everything heavy (prediction, planning, PyBullet)
runs on the worker pool and is drawn when it finishes.
"""

from __future__ import annotations

import tempfile
import threading
import time
import traceback
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
import viser

from grasp_studio.errors import GraspStudioError
from grasp_studio.files import atomic_write_bytes
from grasp_studio.objects import (
    GENERATED_CATEGORIES,
    KNOWN_CATEGORIES,
    GraspObject,
    generate_object,
    list_object_files,
    load_object,
)
from grasp_studio.objects.loading import MESH_SUFFIXES, POINT_CLOUD_SUFFIXES, guess_category
from grasp_studio.objects.records import LABEL_SUFFIX
from grasp_studio.planner import GRIPPER_HITS_TABLE, START_BELOW_TABLE
from grasp_studio.studio import scene as draw
from grasp_studio.studio.labels import user_labels_dir
from grasp_studio.studio.selection import CameraView, StrokeSelector
from grasp_studio.studio.state import (
    NETWORKS,
    LatestOnlyRunner,
    NetworkRegistry,
    PipelineRequest,
    ReplayCursor,
    StudioError,
    StudioSession,
    compute_pipeline,
    run_grasp_trial,
    trial_config,
)

# Uploads arrive whole in memory (viser buffers them): refuse anything bigger than this.
MAX_UPLOAD_BYTES = 50 * 1024 * 1024
UPLOAD_SUFFIXES = tuple(sorted(set(MESH_SUFFIXES + POINT_CLOUD_SUFFIXES)))
AUTOSAVE_SECONDS = 20.0
PLAYBACK_HZ = 30.0
DEFAULT_POINT_SIZE_MM = 2.0
SHORTCUTS = """**Mouse** — drag: orbit · Shift+drag on the object: paint ·
Ctrl+Shift+drag: erase · Ctrl+drag: box select · with *Paint mode* on, a plain drag paints.

**Keys** — Ctrl+Z undo · Ctrl+Shift+Z redo · B paint mode · E graspable ↔ not graspable ·
I invert · G run grasp · Ctrl+K all commands."""
PROBABILITY_COLORMAP = "YlGn"
PROBABILITY_OPACITY = 0.7
# The committed sample objects: labels a user paints on them go to the labels folder.
SAMPLE_OBJECTS_DIR = Path(__file__).resolve().parents[2] / "sample_objects"
SCORE_COLORMAP = "viridis"  # low score = most free space = best, drawn dark


@dataclass(frozen=True)
class StudioConfig:
    """How the studio is served.

    Attributes:
        objects_dir: Folder of sample objects (meshes, point clouds, label files).
        checkpoint_dir: Folder with ``resunet/unet/encdec.safetensors``.
        checkpoint: Checkpoint used as the Res-U-Net (None: the one in ``checkpoint_dir``).
        labels_dir: Labels of read-only objects, autosaves, exports and uploads (None: the
            user data folder, ``~/.local/share/grasp_studio/labels``).
        host: Interface to bind (127.0.0.1 keeps the studio local).
        port: TCP port (0: any free port).
        point_count: Points sampled per mesh for painting.
        table_z: Height of the table the objects stand on.
        trial_batch: Trials in a "run N trials" batch.
        read_only_dirs: Object folders never written to (labels go to ``labels_dir``).
    """

    objects_dir: Path
    checkpoint_dir: Path
    checkpoint: Path | None = None
    labels_dir: Path | None = None
    host: str = "127.0.0.1"
    port: int = 8080
    point_count: int = 20_000
    table_z: float = 0.0
    trial_batch: int = 10
    read_only_dirs: tuple[Path, ...] = (SAMPLE_OBJECTS_DIR,)


@dataclass(frozen=True)
class CatalogueEntry:
    """One object on offer: a file, or a generated (category, seed) pair."""

    label: str
    path: Path | None = None
    category: str | None = None
    seed: int = 0


class Studio:
    """The server, shared resources and one :class:`ClientView` per connected tab.

    Args:
        config: Serving options.
        registry: Networks (default: from ``config.checkpoint_dir``).
    """

    def __init__(self, config: StudioConfig, *, registry: NetworkRegistry | None = None) -> None:
        self.config = config
        self.registry = registry or NetworkRegistry.from_folder(
            config.checkpoint_dir, primary=config.checkpoint
        )
        self.labels_dir = config.labels_dir or user_labels_dir()
        # Inside the labels folder, as its autosave/ and export/: --labels-dir X keeps every
        # file the studio writes under X.
        self.uploads_dir = self.labels_dir / "uploads"
        self.catalogue = build_catalogue(config.objects_dir)
        self.executor = ThreadPoolExecutor(max_workers=2, thread_name_prefix="studio-worker")
        self._objects: dict[str, GraspObject] = {}
        self._objects_lock = threading.Lock()
        self.views: dict[int, ClientView] = {}
        self.server = viser.ViserServer(host=config.host, port=config.port, verbose=False)
        self.server.gui.configure_theme(
            show_share_button=False, control_width="medium", brand_color=(232, 112, 42)
        )
        self.server.gui.set_panel_label("grasp studio")
        self.server.scene.add_grid(
            "/table",
            width=0.6,
            height=0.6,
            cell_size=0.02,
            section_size=0.1,
            position=(0.0, 0.0, config.table_z),
            plane_color=(245, 243, 238),
            plane_opacity=0.6,
        )
        self._show_first_object()
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self.executor.submit(self._warm_up)

    @property
    def url(self) -> str:
        """The local address of the page."""
        return f"http://{self.config.host}:{self.server.get_port()}"

    def object_for(self, entry: CatalogueEntry) -> GraspObject:
        """Load (once, shared by all tabs) the object of a catalogue entry."""
        with self._objects_lock:
            cached = self._objects.get(entry.label)
        if cached is not None:
            return cached
        if entry.path is not None:
            obj = load_object(entry.path)
        else:
            obj = generate_object(entry.category or "mug", entry.seed)
        with self._objects_lock:
            self._objects[entry.label] = obj
        return obj

    def _show_first_object(self) -> None:
        """Put the first object into the shared scene, which a page receives as soon as it
        connects; the tab's own view (built after the browser's first camera message) draws
        the same nodes under the same names and so takes over seamlessly."""
        if not self.catalogue:
            return
        entry = self.catalogue[0]
        session = StudioSession(
            labels_dir=self.labels_dir,
            point_count=self.config.point_count,
            read_only_dirs=self.config.read_only_dirs,
        )
        try:
            session.set_object(self.object_for(entry), entry.path)
        except GraspStudioError:
            return  # the tab will report it when it opens the object
        draw_object(self.server.scene, session, point_size=DEFAULT_POINT_SIZE_MM / 1e3)
        eye, target = camera_pose(session.base_points)
        self.server.initial_camera.position = tuple(eye)
        self.server.initial_camera.look_at = tuple(target)

    def _warm_up(self) -> None:
        """Pay the one-off costs (loading the network, the first K-means call: about 1 s)
        before the first person waits for them."""
        from grasp_studio.planner import plan_grasp

        names = self.registry.available()
        try:
            if names:
                self.registry.get(names[0])
        except GraspStudioError:
            pass  # a broken checkpoint is reported when a tab asks for it
        points, labels = generate_object("mug", 0).sample_points(2000)
        plan_grasp(points, points[labels], table_z=self.config.table_z)

    def _connect(self, client: viser.ClientHandle) -> None:
        view = ClientView(self, client)
        self.views[client.client_id] = view
        view.start()

    def _disconnect(self, client: viser.ClientHandle) -> None:
        view = self.views.pop(client.client_id, None)
        if view is not None:
            view.close()

    def stop(self) -> None:
        """Close every view, stop the server and the workers."""
        for view in list(self.views.values()):
            view.close()
        self.views.clear()
        self.server.stop()
        self.executor.shutdown(wait=False, cancel_futures=True)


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


def camera_pose(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and look-at point that frame ``points`` (a view from the front right)."""
    low, high = points.min(axis=0), points.max(axis=0)
    target = (low + high) / 2.0
    distance = 2.4 * float((high - low).max()) + 0.05
    direction = np.array([0.72, -0.62, 0.52])
    return target + distance * direction / np.linalg.norm(direction), target


def draw_object(scene: Any, session: StudioSession, *, point_size: float) -> dict[str, Any]:
    """The session's object: mesh, points coloured by label, and the invisible brush proxy.

    Returns:
        Handles by name: ``mesh``, ``proxy``, ``points``.
    """
    obj = session.require_object()
    if obj.mesh is not None:
        vertices, faces = obj.mesh.vertices, obj.mesh.faces
    else:
        hull = trimesh.convex.convex_hull(session.base_points)
        vertices, faces = hull.vertices, hull.faces
    return {
        "mesh": scene.add_mesh_simple(
            "/object/mesh",
            vertices,
            faces,
            color=(205, 208, 214),
            opacity=0.55,
            visible=obj.mesh is not None,
        ),
        # Receives the brush drags: point clouds are not pickable, a transparent mesh is.
        "proxy": scene.add_mesh_simple(
            "/object/proxy", vertices, faces, opacity=0.0, cast_shadow=False, receive_shadow=False
        ),
        "points": scene.add_point_cloud(
            "/object/points",
            session.input_points,
            draw.label_colors(session.input_labels),
            point_size=point_size,
            point_shape="circle",
            precision="float32",
        ),
    }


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


@dataclass
class _Gui:
    """The GUI handles of one tab (filled by :meth:`ClientView._build_gui`)."""

    handles: dict[str, Any] = field(default_factory=dict)

    def __getattr__(self, name: str) -> Any:
        try:
            return self.handles[name]
        except KeyError:
            raise AttributeError(name) from None


class ClientView:
    """One browser tab: its session, its GUI and its scene.

    Args:
        studio: The studio (shared resources).
        client: The viser client of this tab.
    """

    def __init__(self, studio: Studio, client: viser.ClientHandle) -> None:
        self.studio = studio
        self.client = client
        self.session = StudioSession(
            labels_dir=studio.labels_dir,
            point_count=studio.config.point_count,
            read_only_dirs=studio.config.read_only_dirs,
        )
        self.pipeline_runner = LatestOnlyRunner(studio.executor)
        self.trial_runner = LatestOnlyRunner(studio.executor)
        # Callbacks arrive from viser's thread pool, the event loop and our workers.
        self.lock = threading.RLock()
        self.gui = _Gui()
        self.nodes: dict[str, Any] = {}
        self.gripper: dict[str, Any] = {}
        self.replay_nodes: dict[str, Any] = {}
        self._stroke: StrokeSelector | None = None
        self._stroke_value = True
        self._last_screen_pos: tuple[float, float] = (0.0, 0.0)
        self._closed = threading.Event()
        self.applied = threading.Condition()
        self.applied_generation = -1
        self._build_gui()
        self._bind_commands()
        self._bind_scene_events()
        self._threads = [
            threading.Thread(target=self._playback_loop, daemon=True, name="studio-playback"),
            threading.Thread(target=self._autosave_loop, daemon=True, name="studio-autosave"),
        ]

    # --- life cycle ----------------------------------------------------------------------

    def start(self) -> None:
        """Show the first object and start the playback / autosave timers."""
        for thread in self._threads:
            thread.start()
        if self.studio.catalogue:
            self.select_entry(self.studio.catalogue[0])

    def close(self) -> None:
        """Stop the timers; autosave unsaved labels."""
        self._closed.set()
        try:
            with self.lock:
                self.session.autosave()
        except GraspStudioError:
            pass

    def notify(self, title: str, body: str, *, color: str | None = None) -> Any:
        """A notification in this tab only."""
        return self.client.add_notification(
            title, body, color=color, auto_close_seconds=8.0 if color != "red" else None
        )

    def _report(self, error: Exception, what: str) -> None:
        if isinstance(error, GraspStudioError):
            self.notify(what, str(error), color="red")
            return
        # Anything else is a bug: keep the traceback on the console, tell the user briefly.
        traceback.print_exception(error)
        self.notify(what, f"internal error: {error!r}", color="red")

    # --- GUI -----------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui, h = self.client.gui, self.gui.handles
        networks = self.studio.registry.available()
        tabs = gui.add_tab_group()
        with tabs.add_tab("Object"):
            h["object"] = gui.add_dropdown(
                "Object", [e.label for e in self.studio.catalogue] or ["(none)"]
            )
            h["upload"] = gui.add_upload_button(
                "Upload mesh / point cloud",
                mime_type=",".join(UPLOAD_SUFFIXES),
                hint=f"{' '.join(UPLOAD_SUFFIXES)}; at most {MAX_UPLOAD_BYTES // 2**20} MB",
            )
            h["density"] = gui.add_slider("Point density", 0.3, 1.0, 0.05, 1.0)
            h["noise"] = gui.add_slider(
                "Noise σ (voxels)", 0.0, 1.5, 0.1, 0.0, hint="Gaussian noise on x, y, z"
            )
            h["show_mesh"] = gui.add_checkbox("Show mesh", True)
            h["show_points"] = gui.add_checkbox("Show points", True)
            h["show_voxels"] = gui.add_checkbox("Show 32³ voxel grid", False)
            h["point_size"] = gui.add_slider(
                "Point size (mm)", 0.5, 5.0, 0.25, DEFAULT_POINT_SIZE_MM
            )
            h["object_info"] = gui.add_markdown("")
        with tabs.add_tab("Labels"):
            h["paint_mode"] = gui.add_checkbox("Paint mode (drag paints)", False)
            h["brush_class"] = gui.add_button_group("Brush", ("Graspable", "Not graspable"))
            h["brush_size"] = gui.add_slider("Brush radius (px)", 2, 80, 1, 18)
            h["occlusion"] = gui.add_checkbox("Visible surface only", True)
            h["undo"] = gui.add_button("Undo")
            h["redo"] = gui.add_button("Redo")
            h["invert"] = gui.add_button("Invert")
            h["clear"] = gui.add_button("Clear")
            h["label_name"] = gui.add_text("Label set name", "", hint="optional; letters, digits")
            h["save"] = gui.add_button("Save labels")
            h["download"] = gui.add_button("Download labels")
            h["load_labels"] = gui.add_upload_button("Load labels", mime_type=".npz")
            h["restore"] = gui.add_button("Restore autosaved labels", visible=False)
            h["export"] = gui.add_button("Export to dataset layout")
            h["agreement"] = gui.add_markdown("")
            gui.add_markdown(SHORTCUTS)
        with tabs.add_tab("Predict"):
            h["network"] = gui.add_dropdown("Network", networks or ["(no checkpoint)"])
            h["threshold"] = gui.add_slider("Threshold", 0.05, 0.95, 0.05, 0.5)
            h["show_prediction"] = gui.add_checkbox("Show predicted voxels", True)
            h["plan_from"] = gui.add_dropdown(
                "Plan on",
                ("Predicted voxels", "Painted labels"),
                hint="Painted labels: what the planner does with perfect labels",
            )
            h["clusters"] = gui.add_slider("Clusters m (0: size rule)", 0, 8, 1, 0)
            h["show_clusters"] = gui.add_checkbox("Show clusters", True)
            h["show_fan"] = gui.add_checkbox("Show path fans", True)
            h["show_removed"] = gui.add_checkbox("Show paths removed by the table", False)
            h["candidate"] = gui.add_dropdown("Grasp candidate", ["chosen"])
            h["busy"] = gui.add_progress_bar(100, animated=True, visible=False)
            h["plan_info"] = gui.add_markdown("")
            gui.add_markdown("**Path score** (low = more free space = better)")
            h["colorbar"] = gui.add_image(draw.colorbar_image(SCORE_COLORMAP), format="png")
            h["score_range"] = gui.add_markdown("")
            h["histogram"] = gui.add_image(
                draw.histogram_image(np.zeros(0), value_range=(0, 1)), format="png"
            )
            h["timings"] = gui.add_markdown("")
        with tabs.add_tab("Replay"):
            h["run"] = gui.add_button("Run grasp", color="orange")
            h["run_batch"] = gui.add_button(f"Run {self.studio.config.trial_batch} trials")
            h["trial_progress"] = gui.add_progress_bar(0, visible=False)
            h["outcome"] = gui.add_markdown("")
            h["play"] = gui.add_button("Play", disabled=True)
            h["timeline"] = gui.add_slider("Frame", 0, 1, 1, 0, disabled=True)
            h["speed"] = gui.add_dropdown(
                "Speed", ("0.25×", "0.5×", "1×", "2×"), initial_value="1×"
            )
            h["show_replay"] = gui.add_checkbox("Show replay", True)
            h["batch"] = gui.add_markdown("")
        self._bind_gui()

    def _bind_gui(self) -> None:
        g = self.gui

        def on(handle: Any, action: Any, what: str) -> None:
            def callback(_: Any) -> None:
                try:
                    with self.lock:
                        action()
                except Exception as error:  # shown to the user; the studio stays up
                    self._report(error, what)

            (handle.on_click if hasattr(handle, "on_click") else handle.on_update)(callback)

        on(g.object, lambda: self.select_entry(self._entry(g.object.value)), "Cannot open object")
        g.upload.on_upload(lambda e: self._guard(self.upload_object, e, "Upload refused"))
        on(g.density, lambda: self.set_sampling(density=g.density.value), "Density")
        on(g.noise, lambda: self.set_sampling(noise=g.noise.value), "Noise")
        for name in ("show_mesh", "show_points", "point_size"):
            on(g.handles[name], self.draw_object_visibility, "Display")
        on(g.show_voxels, self.draw_voxel_grid, "Voxel grid")
        on(g.paint_mode, self._bind_paint_mode, "Paint mode")
        on(g.undo, self.undo, "Undo")
        on(g.redo, self.redo, "Redo")
        on(g.invert, lambda: self._label_change(self.session.labels.invert()), "Invert")
        on(g.clear, self.clear_labels, "Clear")
        on(g.save, self.save_labels, "Save failed")
        on(g.download, self.download_labels, "Download failed")
        g.load_labels.on_upload(lambda e: self._guard(self.upload_labels, e, "Labels refused"))
        on(g.export, self.export_dataset, "Export failed")
        on(g.restore, self.restore_autosave, "Restore failed")
        on(g.network, lambda: self.set_network(g.network.value), "Network")
        on(g.threshold, lambda: self.set_knob(threshold=g.threshold.value), "Threshold")
        on(g.clusters, lambda: self.set_knob(clusters=g.clusters.value), "Clusters")
        on(
            g.plan_from,
            lambda: self.set_knob(plan_from_labels=g.plan_from.value == "Painted labels"),
            "Plan on",
        )
        for name in ("show_prediction", "show_clusters", "show_fan", "show_removed", "candidate"):
            on(g.handles[name], self.draw_result, "Display")
        on(g.run, lambda: self.run_trials(1), "Run grasp")
        on(g.run_batch, lambda: self.run_trials(self.studio.config.trial_batch), "Trials")
        on(g.play, self.toggle_play, "Replay")
        on(g.timeline, lambda: self.scrub(int(g.timeline.value)), "Replay")
        on(g.speed, self._set_speed, "Replay")
        on(g.show_replay, self.draw_replay_visibility, "Replay")

    def _guard(self, action: Any, event: Any, what: str) -> None:
        """Run an upload handler; it takes the lock itself once the file is parsed."""
        try:
            action(event.target.value)
        except Exception as error:  # shown to the user; the studio stays up
            self._report(error, what)

    def _bind_commands(self) -> None:
        gui = self.client.gui
        commands = [
            ("Undo stroke", "Z", "cmd/ctrl", self.undo),
            ("Redo stroke", "Z", "cmd/ctrl+shift", self.redo),
            ("Toggle paint mode", "B", None, self._toggle_paint_mode),
            ("Toggle graspable / not graspable brush", "E", None, self._toggle_brush_class),
            ("Invert labels", "I", None, lambda: self._label_change(self.session.labels.invert())),
            ("Run grasp", "G", None, lambda: self.run_trials(1)),
        ]
        for label, key, modifier, action in commands:
            command = gui.add_command(label, hotkey=key, modifier=modifier)

            def callback(_: Any, action: Any = action, label: str = label) -> None:
                try:
                    with self.lock:
                        action()
                except Exception as error:  # shown to the user; the studio stays up
                    self._report(error, label)

            command.on_trigger(callback)

    def _bind_scene_events(self) -> None:
        @self.client.scene.on_rect_select(modifier="cmd/ctrl")
        def _(event: viser.SceneRectSelectEvent) -> None:
            with self.lock:
                view = CameraView.from_viser(event.client.camera)
                self.box_select(view, event.screen_min, event.screen_max)

    def _entry(self, label: str) -> CatalogueEntry:
        for entry in self.studio.catalogue:
            if entry.label == label:
                return entry
        raise StudioError(f"no object named {label!r}")

    # --- object --------------------------------------------------------------------------

    def select_entry(self, entry: CatalogueEntry) -> None:
        """Open a catalogue object."""
        self.show_object(self.studio.object_for(entry), entry.path)

    def upload_object(self, upload: Any) -> None:
        """Open an uploaded mesh / point cloud (checked, saved under the uploads folder)."""
        content, name = upload.content, Path(upload.name).name
        if len(content) > MAX_UPLOAD_BYTES:
            raise StudioError(
                f"{name}: {len(content) / 2**20:.1f} MB, more than {MAX_UPLOAD_BYTES // 2**20} MB"
            )
        suffix = Path(name).suffix.lower()
        if suffix not in UPLOAD_SUFFIXES:
            raise StudioError(f"{name}: unsupported format; use {' '.join(UPLOAD_SUFFIXES)}")
        stem = "".join(c if c.isalnum() or c in "-_" else "_" for c in Path(name).stem)[:60]
        path, is_new = upload_path(self.studio.uploads_dir, stem or "upload", suffix, content)
        if is_new:
            atomic_write_bytes(path, content)
        try:
            obj = load_object(path)  # parsing may take a while: not under the lock
        except GraspStudioError:
            if is_new:
                path.unlink(missing_ok=True)
            raise
        with self.lock:
            self.show_object(obj, path)
        self.notify("Object loaded", f"{name}: {obj.size * 100:.1f} cm, category {obj.category}")

    def show_object(self, obj: GraspObject, path: Path | None) -> None:
        """Make ``obj`` current, draw it and request a prediction."""
        self.session.set_object(obj, path)
        self.session.set_sampling(density=self.gui.density.value, noise_voxels=self.gui.noise.value)
        scene = self.client.scene
        for name in ("/plan", "/pred", "/replay", "/voxels", "/grasp"):
            scene.remove_by_name(name)
        self.gripper, self.replay_nodes = {}, {}
        self.nodes = draw_object(scene, self.session, point_size=self.gui.point_size.value / 1e3)
        self._bind_brush()
        self._frame_camera()
        self.draw_object_visibility()
        self.draw_voxel_grid()
        self._update_object_info()
        self._update_agreement()
        self._reset_replay_gui()
        self.gui.restore.visible = self.session.newer_autosave() is not None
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
        self._recolor_points()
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
        draw.draw_voxels(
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

    # --- painting ------------------------------------------------------------------------

    def _bind_brush(self) -> None:
        proxy = self.nodes["proxy"]
        proxy.remove_drag_callback("all")
        proxy.on_drag("left", modifier="shift")(self._brush_drag_with(None))
        proxy.on_drag("left", modifier="cmd/ctrl+shift")(self._brush_drag_with(False))
        if self.gui.paint_mode.value:
            proxy.on_drag("left", modifier=None)(self._brush_drag_with(None))

    def _bind_paint_mode(self) -> None:
        if "proxy" in self.nodes:
            self._bind_brush()

    def _toggle_paint_mode(self) -> None:
        self.gui.paint_mode.value = not self.gui.paint_mode.value

    def _toggle_brush_class(self) -> None:
        options = ("Graspable", "Not graspable")
        self.gui.brush_class.value = options[1 - options.index(self.gui.brush_class.value)]

    def _brush_drag_with(self, value: bool | None) -> Any:
        # async: viser runs async callbacks in order on its event loop, so the phases of a
        # stroke never interleave; the work per update is a few milliseconds.
        async def callback(event: viser.SceneNodeDragEvent) -> None:
            try:
                view = (
                    CameraView.from_viser(event.client.camera) if event.phase == "start" else None
                )
                with self.lock:
                    self.brush_event(
                        event.phase,
                        event.start_screen_pos,
                        event.end_screen_pos,
                        view=view,
                        value=value,
                    )
            except Exception as error:  # shown to the user; the studio stays up
                self._report(error, "Brush")

        return callback

    def brush_event(
        self,
        phase: str,
        start_screen_pos: tuple[float, float],
        end_screen_pos: tuple[float, float],
        *,
        view: CameraView | None = None,
        value: bool | None = None,
    ) -> np.ndarray:
        """One drag event of a brush stroke (start: project once; update: paint; end: commit).

        Args:
            phase: ``"start"``, ``"update"`` or ``"end"``.
            start_screen_pos: Where the drag began (normalised screen coordinates).
            end_screen_pos: Where the pointer is now.
            view: The camera (needed at ``"start"``).
            value: Label to paint; None uses the brush class.

        Returns:
            Indices of the base points whose label changed.
        """
        changed = np.zeros(0, dtype=np.int64)
        if phase == "start":
            if view is None:
                raise StudioError("a stroke needs the camera at its start")
            self._stroke = StrokeSelector.from_view(
                self.session.input_points, view, occlusion_aware=bool(self.gui.occlusion.value)
            )
            self._stroke_value = (
                self.gui.brush_class.value == "Graspable" if value is None else value
            )
            self._last_screen_pos = tuple(start_screen_pos)
            self.session.labels.begin_stroke()
        if self._stroke is None:
            return changed
        if phase in ("start", "update"):
            radius = float(self.gui.brush_size.value)
            hit = self._stroke.segment(self._last_screen_pos, tuple(end_screen_pos), radius)
            self._last_screen_pos = tuple(end_screen_pos)
            changed = self.session.labels.paint(self.session.source_index[hit], self._stroke_value)
            if len(changed):
                self._recolor_points()
        if phase == "end":
            self._stroke = None
            self._label_change(self.session.labels.end_stroke())
        return changed

    def box_select(
        self, view: CameraView, screen_min: tuple[float, float], screen_max: tuple[float, float]
    ) -> None:
        """Give the points inside a screen rectangle the brush class (one undo step)."""
        if self.session.object is None:
            return
        selector = StrokeSelector.from_view(
            self.session.input_points, view, occlusion_aware=bool(self.gui.occlusion.value)
        )
        indices = self.session.source_index[selector.box(screen_min, screen_max)]
        value = self.gui.brush_class.value == "Graspable"
        self._label_change(self.session.labels.apply(indices, value))

    def _recolor_points(self) -> None:
        self.nodes["points"].colors = draw.label_colors(self.session.input_labels)

    def _label_change(self, change: Any) -> None:
        if change is None:
            return
        self._recolor_points()
        self._update_agreement()
        if self.session.plan_from_labels:
            self.refresh()

    def undo(self) -> None:
        """Undo the last stroke."""
        self._label_change(self.session.labels.undo())

    def redo(self) -> None:
        """Redo the last undone stroke."""
        self._label_change(self.session.labels.redo())

    def clear_labels(self) -> None:
        """Mark every point not graspable (one undo step)."""
        labels = self.session.labels
        self._label_change(labels.apply(np.arange(len(labels)), False))

    def _update_agreement(self) -> None:
        labels = self.session.labels
        painted = int(labels.labels.sum())
        iou = self.session.agreement()
        agreement = "–" if iou is None else f"{iou * 100:.1f} %"
        saved = "unsaved changes" if labels.dirty else "saved"
        self.gui.agreement.content = (
            f"**Agreement (IoU painted vs predicted voxels): {agreement}**  \n"
            f"{painted:,} of {len(labels):,} points graspable · {saved}"
        )

    # --- labels on disk ------------------------------------------------------------------

    def _label_name(self) -> str | None:
        return self.gui.label_name.value.strip() or None

    def save_labels(self) -> None:
        """Save (atomically, previous version kept as .bak)."""
        path, backup = self.session.save_labels(self._label_name())
        note = f" (previous version: {backup.name})" if backup else ""
        self.notify("Labels saved", f"{path}{note}", color="green")
        self._update_agreement()

    def download_labels(self) -> None:
        """Send the label file to the browser."""
        name = self.session.label_path(self._label_name()).name
        self.client.send_file_download(name, self.session.labels_file_bytes())

    def upload_labels(self, upload: Any) -> None:
        """Load an uploaded label file (one undoable step)."""
        if len(upload.content) > MAX_UPLOAD_BYTES:
            raise StudioError(f"{upload.name}: larger than {MAX_UPLOAD_BYTES // 2**20} MB")
        with tempfile.TemporaryDirectory() as folder, self.lock:
            path = Path(folder) / "labels.npz"
            path.write_bytes(upload.content)
            self.session.load_labels(path)
            self._label_change(True)

    def restore_autosave(self) -> None:
        """Load the autosave (one undoable step)."""
        autosave = self.session.newer_autosave()
        if autosave is not None:
            self.session.load_labels(autosave)
            self._label_change(True)
        self.gui.restore.visible = False

    def export_dataset(self) -> None:
        """Write the paper's dataset layout into the labels folder."""
        out = self.studio.labels_dir / "export" / (self.session.require_object().name)
        models, labels = self.session.export_dataset(out)
        self.notify("Exported", f"{models}\n{labels}", color="green")

    def _autosave_loop(self) -> None:
        while not self._closed.wait(AUTOSAVE_SECONDS):
            try:
                with self.lock:
                    self.session.autosave()
            except GraspStudioError as error:
                self._report(error, "Autosave failed")

    # --- prediction and planning ---------------------------------------------------------

    def set_network(self, name: str) -> None:
        """Switch the network and re-predict."""
        if name not in NETWORKS:
            return
        self.session.network = name
        self.refresh()

    def set_knob(
        self,
        *,
        threshold: float | None = None,
        clusters: int | None = None,
        plan_from_labels: bool | None = None,
    ) -> None:
        """Threshold / clusters / plan source: re-plan (the prediction comes from the cache)."""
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
            if self._closed.is_set():  # the tab went away while we computed
                return
            if self.session.accept(request, result):
                self.draw_result()
                self._update_agreement()
            self.gui.busy.visible = self.pipeline_runner.pending
        self._signal_applied(request.generation)

    def _pipeline_failed(self, request: PipelineRequest, error: Exception) -> None:
        with self.lock:
            if self._closed.is_set():
                return
            self.gui.busy.visible = self.pipeline_runner.pending
            if request.generation == self.session.generation:
                self.gui.plan_info.content = f"**Prediction failed:** {error}"
                self._report(error, "Prediction failed")
        self._signal_applied(request.generation)

    def _signal_applied(self, generation: int) -> None:
        with self.applied:
            self.applied_generation = max(self.applied_generation, generation)
            self.applied.notify_all()

    def wait_applied(self, generation: int, timeout: float = 30.0) -> bool:
        """Block until the result of ``generation`` (or a newer one) is drawn (for tests)."""
        with self.applied:
            return self.applied.wait_for(lambda: self.applied_generation >= generation, timeout)

    def draw_result(self) -> None:
        """Draw the prediction overlay, clusters, fans, axis, gripper and the plan panel."""
        result = self.session.result
        scene = self.client.scene
        if result is None:
            return
        g = self.gui
        scene.remove_by_name("/pred")
        probabilities = np.asarray(result.probabilities)
        transform = result.grid.transform
        mask = result.graspable_voxels
        if g.show_prediction.value and mask.any():
            index = np.argwhere(mask)
            draw.draw_voxels(
                scene,
                "/pred/voxels",
                transform.index_to_world(index),
                transform.voxel_size,
                draw.map_colors(probabilities[mask], PROBABILITY_COLORMAP, 0.0, 1.0),
                opacity=PROBABILITY_OPACITY,
            )
        timings = result.timings
        cached = " (cached)" if result.prediction_cached else ""
        g.timings.content = (
            f"**Timing** · voxelize {timings['voxelize_ms']:.0f} ms · "
            f"predict {timings['predict_ms']:.0f} ms{cached} · plan {timings['plan_ms']:.0f} ms"
        )
        plan = result.plan
        scene.remove_by_name("/plan")
        scene.remove_by_name("/grasp")
        self.gripper = {}
        if plan is None:
            g.plan_info.content = f"**No grasp:** {result.error}"
            g.histogram.image = draw.histogram_image(np.zeros(0), value_range=(0, 1))
        else:
            self._draw_plan(plan)
        if result.best_guess:
            g.plan_info.content += (
                f"  \n**Best guess:** no voxel reached {result.threshold:.2f}; planned on "
                f"probability ≥ {result.cut:.2f}"
            )
        self.draw_replay_visibility()

    def _draw_plan(self, plan: Any) -> None:
        g, scene = self.gui, self.client.scene
        m = plan.n_candidates
        options = ["chosen", *[f"candidate {c}" for c in range(m)]]
        if tuple(g.candidate.options) != tuple(options):
            g.candidate.options = options
        picked = self.picked_candidate()
        # The fan shows the table filter; the object checks only decide the best path.
        table_ok = ~np.isin(plan.reasons, (START_BELOW_TABLE, GRIPPER_HITS_TABLE))
        scores_range = draw.score_range(plan.scores[table_ok])
        if g.show_clusters.value:
            scene.add_point_cloud(
                "/plan/clusters",
                plan.graspable_points,
                draw.CLUSTER_COLORS[plan.cluster_labels % len(draw.CLUSTER_COLORS)],
                point_size=float(g.point_size.value) / 1000.0 * 1.6,
                point_shape="circle",
                precision="float32",
            )
            for c, centroid in enumerate(plan.centroids):
                scene.add_icosphere(
                    f"/plan/centroids/{c}",
                    radius=0.004,
                    position=tuple(centroid),
                    color=tuple(int(v) for v in draw.CLUSTER_COLORS[c % 10]),
                )
        if g.show_fan.value:
            fans = [
                draw.fan_segments(
                    plan.start_points[c],
                    plan.centroids[c],
                    plan.scores[c],
                    table_ok[c],
                    score_range=scores_range,
                    colormap=SCORE_COLORMAP,
                )
                for c in range(m)
            ]
            kept = np.concatenate([fan[0] for fan in fans])
            if len(kept):
                scene.add_line_segments(
                    "/plan/fan",
                    kept,
                    np.concatenate([fan[1] for fan in fans]),
                    thickness=1.6,
                    thickness_units="screen",
                )
            removed = np.concatenate([fan[2] for fan in fans])
            if g.show_removed.value and len(removed):
                scene.add_line_segments(
                    "/plan/fan_removed",
                    removed,
                    draw.REMOVED_PATH_COLOR,
                    thickness=0.8,
                    thickness_units="screen",
                )
            best = [c for c in range(m) if plan.best_paths[c] >= 0]
            if best:
                starts = np.stack([plan.start_points[c, plan.best_paths[c]] for c in best])
                best_segments = np.stack([starts, plan.centroids[best]], axis=1)
                scene.add_line_segments(
                    "/plan/best",
                    best_segments,
                    draw.BEST_PATH_COLOR,
                    thickness=4.0,
                    thickness_units="screen",
                )
        # The part's PCA axis, and the axis each candidate was scored against (its cluster's
        # own where that was elongated enough).
        half = plan.gripper.approach_distance * 0.6
        centres = np.vstack([plan.part_centre, plan.centroids])
        axes = np.vstack([plan.part_axis, plan.candidate_axes])
        lengths = np.r_[half, np.full(m, 0.3 * half)][:, None]
        scene.add_line_segments(
            "/plan/axis",
            np.stack([centres - lengths * axes, centres + lengths * axes], axis=1),
            draw.AXIS_COLOR,
            thickness=2.5,
            thickness_units="screen",
        )
        grasp = self.picked_grasp()
        if grasp is not None:
            self.gripper = draw.draw_gripper(
                scene,
                "/grasp/gripper",
                grasp.width,
                pose=grasp.pose(),
                spec=plan.gripper,
                opacity=0.7,
            )
        scores = plan.scores[picked][table_ok[picked]]
        g.histogram.image = draw.histogram_image(
            scores, value_range=scores_range, colormap=SCORE_COLORMAP
        )
        g.score_range.content = f"{scores_range[0]:.1f} ← score → {scores_range[1]:.1f}"
        removed = int((~table_ok).sum())
        best_score = plan.best_scores[picked]
        g.plan_info.content = (
            f"**m = {m} cluster(s)** · {len(plan.graspable_points):,} graspable points  \n"
            f"candidate {picked}: best path {plan.best_paths[picked]} "
            f"(score {best_score:.2f}) · table removed {removed:,} of {plan.scores.size:,} paths"
        )

    def picked_candidate(self) -> int:
        """The candidate chosen in the dropdown (the planner's choice by default)."""
        plan = self.session.result.plan
        value = self.gui.candidate.value
        if value.startswith("candidate "):
            candidate = int(value.split()[1])
            if candidate < plan.n_candidates and plan.best_paths[candidate] >= 0:
                return candidate
        return int(plan.chosen_candidate)

    def picked_grasp(self) -> Any:
        """The grasp of the picked candidate's best path (the planner's grasp by default)."""
        result = self.session.result
        if result is None or result.plan is None:
            return None
        plan = result.plan
        candidate = self.picked_candidate()
        if candidate == plan.chosen_candidate:
            return plan.grasp
        return plan.path_grasp(candidate, int(plan.best_paths[candidate]))

    # --- trials and replay ---------------------------------------------------------------

    def run_trials(self, count: int) -> None:
        """Run ``count`` PyBullet trials off the loop; the first is replayed."""
        obj = self.session.require_object()
        if self.session.network not in self.studio.registry.available():
            raise StudioError(f"no checkpoint for {self.session.network}")
        # One trial runs the grasp on screen; a batch lets the simulator perceive and plan each
        # trial itself, unless the plan comes from painted labels (the simulator has none).
        grasp = self.picked_grasp() if count == 1 or self.session.plan_from_labels else None
        network = self.session.network
        config = trial_config(self.session, self.studio.config.table_z)
        g = self.gui
        g.run.disabled = g.run_batch.disabled = True
        g.trial_progress.value, g.trial_progress.visible = 0.0, True
        notification = self.client.add_notification(
            "Running grasp" if count == 1 else f"Running {count} trials",
            "PyBullet…",
            loading=True,
            with_close_button=False,
        )
        # Switching objects (or a newer run) makes this run stale, as a newer request makes a
        # pipeline result stale: its trials must not be replayed on, or counted for, another.
        tag = self.session.begin_trials()
        seed = self.session.seed

        def job() -> list[Any]:
            results = []
            for k in range(count):

                def progress(fraction: float, k: int = k) -> None:
                    if self.session.trials_current(tag):  # the bar belongs to the newest run
                        g.trial_progress.value = 100.0 * (k + float(fraction)) / count

                trial = run_grasp_trial(
                    obj,
                    self.studio.registry.get(network),
                    seed=seed + k,
                    config=config,
                    grasp=grasp,
                    progress=progress,
                )
                results.append(trial)
                if self._closed.is_set():
                    break
                with self.lock:
                    if not self.session.trials_current(tag):
                        break  # drop it, and spare the CPU the rest of a stale batch
                    self.session.trial_outcomes.append(bool(trial.success))
                    if k == 0:
                        self.show_trial(trial)
                    self._update_batch(count)
            return results

        def done(_: list[Any]) -> None:
            if self._closed.is_set():
                return
            notification.remove()
            if not self.trial_runner.pending:  # a queued newer run keeps the buttons disabled
                g.run.disabled = g.run_batch.disabled = False
                g.trial_progress.visible = False

        def failed(error: Exception) -> None:
            done([])
            if self.session.trials_current(tag):
                self._report(error, "Trial failed")
            elif not isinstance(error, GraspStudioError):
                traceback.print_exception(error)  # a bug, even in a stale run: keep it visible

        self.trial_runner.submit(job, done, failed)

    def _update_batch(self, count: int) -> None:
        outcomes = self.session.trial_outcomes
        if count == 1:
            self.gui.batch.content = ""
            return
        rate = 100.0 * sum(outcomes) / len(outcomes)
        self.gui.batch.content = (
            f"**Success rate: {sum(outcomes)}/{len(outcomes)} = {rate:.0f} %** "
            f"({len(outcomes)} of {count} trials done)"
        )

    def show_trial(self, trial: Any) -> None:
        """Draw the replay of a finished trial and start playing it."""
        self.session.trial = trial
        replay = trial.replay
        self.session.replay = ReplayCursor(replay, speed=self._speed())
        mode = "" if trial.success else f" — {trial.failure_mode}"
        self.gui.outcome.content = (
            f"**{'Success' if trial.success else 'Failure'}**{mode} · {len(replay)} frames, "
            f"{replay.times[-1]:.1f} s simulated"
        )
        scene = self.client.scene
        scene.remove_by_name("/replay")
        obj = self.session.require_object()
        frame = scene.add_frame("/replay/object", show_axes=False)
        if obj.mesh is not None:
            scene.add_mesh_simple(
                "/replay/object/mesh", obj.mesh.vertices, obj.mesh.faces, color=(120, 150, 200)
            )
        else:
            scene.add_point_cloud(
                "/replay/object/points", self.session.base_points, (120, 150, 200), point_size=0.002
            )
        self.replay_nodes = {"object": frame}
        self.replay_nodes["gripper"] = draw.draw_gripper(scene, "/replay/gripper", 0.08)
        g = self.gui
        g.timeline.max = max(len(replay) - 1, 1)
        g.timeline.disabled = g.play.disabled = False
        g.show_replay.value = True
        self.draw_replay_visibility()
        self.seek(0)
        self.session.replay.play()
        g.play.label = "Pause"

    def _reset_replay_gui(self) -> None:
        g = self.gui
        g.timeline.disabled = g.play.disabled = True
        g.outcome.content = g.batch.content = ""
        g.play.label = "Play"

    def draw_replay_visibility(self) -> None:
        """While the replay is shown, the static object and plan step aside."""
        showing = bool(self.gui.show_replay.value and self.replay_nodes)
        scene = self.client.scene
        for name in ("/object", "/plan", "/pred", "/grasp"):
            handle = scene.get_handle_by_name(name)
            if handle is not None:
                handle.visible = not showing
        for name in ("/replay/object", "/replay/gripper"):
            handle = scene.get_handle_by_name(name)
            if handle is not None:
                handle.visible = showing

    def scrub(self, frame: int) -> None:
        """Timeline moved: show ``frame`` unless the cursor is already there (playback)."""
        cursor = self.session.replay
        if cursor is not None and cursor.frame != frame:
            self.seek(frame)

    def seek(self, frame: int) -> None:
        """Show replay frame ``frame``."""
        cursor = self.session.replay
        if cursor is None:
            return
        cursor.seek_frame(frame)
        self.draw_replay_frame()

    def draw_replay_frame(self) -> None:
        """Pose the replay object and gripper at the cursor's frame."""
        cursor = self.session.replay
        if cursor is None or not self.replay_nodes:
            return
        with self.client.atomic():
            draw.set_pose(self.replay_nodes["object"], cursor.object_pose())
            gripper = self.replay_nodes["gripper"]
            pose = cursor.gripper_pose()
            gripper["frame"].visible = pose is not None and bool(self.gui.show_replay.value)
            if pose is not None:
                draw.set_pose(gripper["frame"], pose)
                draw.set_finger_opening(gripper, cursor.finger_opening())
        if int(self.gui.timeline.value) != cursor.frame:
            self.gui.timeline.value = cursor.frame
        self.gui.outcome.content = self.gui.outcome.content.split("  \n")[0] + (
            f"  \nt = {cursor.time:.2f} s · {cursor.phase()}"
        )

    def toggle_play(self) -> None:
        """Play / pause the replay."""
        cursor = self.session.replay
        if cursor is None:
            return
        if cursor.playing:
            cursor.playing = False
        else:
            cursor.play()
        self.gui.play.label = "Pause" if cursor.playing else "Play"

    def _speed(self) -> float:
        return float(self.gui.speed.value.rstrip("×"))

    def _set_speed(self) -> None:
        if self.session.replay is not None:
            self.session.replay.speed = self._speed()

    def _playback_loop(self) -> None:
        last = time.perf_counter()
        while not self._closed.wait(1.0 / PLAYBACK_HZ):
            now = time.perf_counter()
            with self.lock:
                cursor = self.session.replay
                if cursor is not None and cursor.playing:
                    if cursor.advance(now - last):
                        self.draw_replay_frame()
                    if not cursor.playing:
                        self.gui.play.label = "Play"
            last = now
