"""The studio's server: :class:`Studio` owns viser, the catalogue, the networks and the workers.

Each browser tab that connects gets a :class:`~grasp_studio.studio.view.ClientView` with its
own session, GUI and scene; what all tabs share (objects, loaded networks, the worker pool, the
table grid) lives here.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import viser

from grasp_studio.errors import GraspStudioError
from grasp_studio.objects import generate_object
from grasp_studio.resources import sample_objects_dir
from grasp_studio.studio.catalogue import Catalogue, build_catalogue
from grasp_studio.studio.drawing import camera_pose, draw_object
from grasp_studio.studio.label_state import user_labels_dir
from grasp_studio.studio.network_registry import NetworkRegistry
from grasp_studio.studio.panels import DEFAULT_POINT_SIZE_MM
from grasp_studio.studio.session import StudioSession
from grasp_studio.studio.view import ClientView

# The committed sample objects: labels a user paints on them go to the labels folder.
SAMPLE_OBJECTS_DIR = sample_objects_dir()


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
        self.catalogue = Catalogue(build_catalogue(config.objects_dir))
        self.executor = ThreadPoolExecutor(max_workers=2, thread_name_prefix="studio-worker")
        self.views: dict[int, ClientView] = {}
        # Before the page is served: its first prediction must not pay the one-off costs.
        self._warm_up()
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

    @property
    def url(self) -> str:
        """The local address of the page."""
        return f"http://{self.config.host}:{self.server.get_port()}"

    def new_session(self) -> StudioSession:
        """A session with the studio's label folders and point count."""
        return StudioSession(
            labels_dir=self.labels_dir,
            point_count=self.config.point_count,
            read_only_dirs=self.config.read_only_dirs,
        )

    def _show_first_object(self) -> None:
        """Put the first object into the shared scene, which a page receives as soon as it
        connects; the tab's own view (built after the browser's first camera message) draws
        the same nodes under the same names and so takes over seamlessly."""
        if not len(self.catalogue):
            return
        entry = self.catalogue[0]
        session = self.new_session()
        try:
            session.set_object(self.catalogue.object_for(entry), entry.path)
        except GraspStudioError:
            return  # the tab will report it when it opens the object
        draw_object(self.server.scene, session, point_size=DEFAULT_POINT_SIZE_MM / 1e3)
        eye, target = camera_pose(session.base_points)
        self.server.initial_camera.position = tuple(eye)
        self.server.initial_camera.look_at = tuple(target)

    def _warm_up(self) -> None:
        """Pay the one-off costs (loading the first network, the first pass of every stage of
        the chain) before the first person waits for them."""
        from grasp_studio.pipeline import run_pipeline
        from grasp_studio.planner import plan_grasp

        points, labels = generate_object("mug", 0).sample_points(self.config.point_count)
        plan_grasp(points, points[labels], table_z=0.0)
        names = self.registry.available()
        if not names:
            return
        try:
            predictor = self.registry.get(names[0])
            run_pipeline(points, predictor.predictor, table_z=0.0)  # past the answer cache
        except GraspStudioError:
            pass  # a broken checkpoint is reported when a tab asks for it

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
