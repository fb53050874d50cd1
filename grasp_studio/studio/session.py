"""What one browser tab works on, in a plain class that tests drive without a browser.

:class:`StudioSession` holds the object, its points as the network sees them (density / noise
knobs), the painted labels and their files, the latest pipeline result and the replay.
:class:`PipelineRequest` is the snapshot of the knobs that a worker computes a result for.
"""

from __future__ import annotations

import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from grasp_studio.evaluation import iou
from grasp_studio.objects import (
    GraspObject,
    check_labels_fit,
    check_name,
    default_label_path,
    export_dataset_layout,
    geometry_fingerprint,
    load_labels,
    save_labels,
)
from grasp_studio.studio import StudioError
from grasp_studio.studio.label_state import (
    LabelState,
    file_version,
    keep_backup,
    user_labels_dir,
    writable_folder,
)
from grasp_studio.studio.network_registry import NETWORKS
from grasp_studio.studio.replay_cursor import ReplayCursor
from grasp_studio.voxelize import GRID_RESOLUTION

# Points the studio keeps per object for painting (the network sees a subset of them).
DEFAULT_POINT_COUNT = 20_000


def perturb_points(
    points: np.ndarray,
    *,
    density: float,
    noise_voxels: float,
    seed: int = 0,
    resolution: int = GRID_RESOLUTION,
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's robustness knobs: keep a fraction of the points, add Gaussian noise.

    Args:
        points: (N, 3) points.
        density: Fraction of the points kept (0, 1].
        noise_voxels: Standard deviation of the noise added to x, y and z, in voxels of the 32³
            grid fitted to the object (so it means the same for a mug and a guitar).
        seed: Random seed.
        resolution: Grid resolution the noise unit refers to.

    Returns:
        ``(points (M, 3), source_index (M,))``: the perturbed points and, for each, the row of
        ``points`` it came from (painted labels follow their point).
    """
    if not 0.0 < density <= 1.0:
        raise StudioError(f"density must be in (0, 1], got {density}")
    if not noise_voxels >= 0.0:
        raise StudioError(f"noise must be ≥ 0 voxels, got {noise_voxels}")
    from grasp_studio.simulation import degrade_points_indexed

    return degrade_points_indexed(
        np.asarray(points, dtype=np.float64),
        density=density,
        noise=noise_voxels,
        rng=np.random.default_rng(seed),
        resolution=resolution,
    )


def transfer_labels(
    source_points: np.ndarray, source_labels: np.ndarray, target_points: np.ndarray
) -> np.ndarray:
    """Labels for ``target_points`` from the nearest labelled point (for a resampled object)."""
    from scipy.spatial import cKDTree

    _, nearest = cKDTree(np.asarray(source_points)).query(np.asarray(target_points), k=1)
    return np.asarray(source_labels, dtype=bool)[nearest]


@dataclass(frozen=True)
class PipelineRequest:
    """A snapshot of what the worker needs, so that later knob changes cannot race it."""

    generation: int
    points: np.ndarray
    network: str
    threshold: float
    clusters: int
    seed: int
    plan_labels: np.ndarray | None = None
    planner: str = "improved"


class LabelConflictError(StudioError):
    """The label file changed on disk since this tab read or wrote it (another tab saved).

    Attributes:
        path: The label file.
    """

    def __init__(self, path: Path) -> None:
        super().__init__(
            f"{path.name} was saved elsewhere (another tab?) since this tab loaded it; "
            "reload it, keep yours, or save yours as a copy"
        )
        self.path = path


# The tabs of one server share the label files: a version check and the write it guards are
# one step for all of them.
_SAVE_LOCK = threading.Lock()


class StudioSession:
    """What one browser tab works on.

    Args:
        labels_dir: Where labels of objects in read-only folders (and autosaves) go.
        point_count: Points sampled per mesh object for painting.
        read_only_dirs: Object folders treated as read-only even if writable (the committed
            samples).
    """

    def __init__(
        self,
        *,
        labels_dir: Path | None = None,
        point_count: int = DEFAULT_POINT_COUNT,
        read_only_dirs: tuple[Path, ...] = (),
    ) -> None:
        self.labels_dir = labels_dir if labels_dir is not None else user_labels_dir()
        self.read_only_dirs = {folder.resolve() for folder in read_only_dirs}
        self.point_count = point_count
        self.object: GraspObject | None = None
        self.object_path: Path | None = None
        self.base_points = np.zeros((0, 3))
        self.labels = LabelState(np.zeros(0, dtype=bool))
        self.density = 1.0
        self.noise_voxels = 0.0
        self.seed = 0
        self.input_points = np.zeros((0, 3))
        self.source_index = np.zeros(0, dtype=np.int64)
        self.network = next(iter(NETWORKS))
        self.threshold = 0.5
        self.clusters = 0
        self.planner = "improved"
        self.plan_from_labels = False
        self.result: Any = None
        self.result_generation = -1
        self.generation = 0
        self.trial: Any = None
        self.replay: ReplayCursor | None = None
        self.trial_outcomes: list[bool] = []
        self.trial_generation = 0
        self._autosaved_revision = 0
        # Label file → the version (hash) this tab last read or wrote there.
        self._seen: dict[Path, str | None] = {}

    # --- object and sampling -------------------------------------------------------------

    def set_object(self, obj: GraspObject, path: Path | None = None) -> None:
        """Make ``obj`` current: sample its points and take its labels (file, object, or none)."""
        count = None if obj.mesh is None else self.point_count
        points, labels = obj.sample_points(count, seed=self.seed)
        self.object, self.object_path = obj, path
        self.base_points = np.asarray(points, dtype=np.float64)
        initial = np.zeros(len(points), dtype=bool) if labels is None else labels
        self.labels = LabelState(initial)
        self._autosaved_revision = 0
        saved = self.label_path()
        self._seen = {saved: file_version(saved)}
        if saved.is_file():
            self.load_labels(saved)
            self.labels = LabelState(self.labels.labels)  # the loaded file is the starting point
        self.result, self.trial, self.replay = None, None, None
        self.trial_outcomes = []
        self.trial_generation += 1  # a trial still running is of the previous object
        self.resample()

    def begin_trials(self) -> int:
        """Start a run of trials: forget the outcomes so far.

        Returns:
            The run's tag; its results belong to the session while :meth:`trials_current`
            says so (a newer run or another object makes them stale).
        """
        self.trial_generation += 1
        self.trial_outcomes = []
        return self.trial_generation

    def trials_current(self, tag: int) -> bool:
        """Whether the run of trials tagged ``tag`` (see :meth:`begin_trials`) is still current."""
        return tag == self.trial_generation

    def require_object(self) -> GraspObject:
        """The current object.

        Raises:
            StudioError: if no object is loaded.
        """
        if self.object is None:
            raise StudioError("no object loaded")
        return self.object

    def set_sampling(
        self, *, density: float | None = None, noise_voxels: float | None = None
    ) -> None:
        """Change the density / noise knobs and re-sample the network's input points."""
        if density is not None:
            self.density = float(density)
        if noise_voxels is not None:
            self.noise_voxels = float(noise_voxels)
        self.resample()

    def resample(self) -> None:
        """Recompute the perturbed input points from the base points."""
        if len(self.base_points) == 0:
            self.input_points, self.source_index = self.base_points, np.zeros(0, dtype=np.int64)
            return
        self.input_points, self.source_index = perturb_points(
            self.base_points, density=self.density, noise_voxels=self.noise_voxels, seed=self.seed
        )

    @property
    def input_labels(self) -> np.ndarray:
        """Painted labels of the input points (each follows the point it was sampled from)."""
        return self.labels.labels[self.source_index]

    # --- prediction and planning ---------------------------------------------------------

    def request(self) -> PipelineRequest:
        """A new pipeline request for the current knobs (newer requests make older ones stale)."""
        self.require_object()
        self.generation += 1
        return PipelineRequest(
            generation=self.generation,
            points=self.input_points.copy(),
            network=self.network,
            threshold=self.threshold,
            clusters=self.clusters,
            seed=self.seed,
            plan_labels=self.input_labels.copy() if self.plan_from_labels else None,
            planner=self.planner,
        )

    def accept(self, request: PipelineRequest, result: Any) -> bool:
        """Store ``result`` unless a newer request was made meanwhile; returns whether stored."""
        if request.generation != self.generation:
            return False
        self.result, self.result_generation = result, request.generation
        return True

    def painted_voxels(self) -> np.ndarray | None:
        """32³ grid of voxels holding a painted graspable input point (None without a result)."""
        grid = None if self.result is None else self.result.grid
        if grid is None or len(grid.point_index) != len(self.source_index):
            return None
        painted = np.zeros(grid.occupancy.size, dtype=bool)
        painted[grid.point_index[self.input_labels]] = True
        return painted.reshape(grid.occupancy.shape)

    def agreement(self) -> float | None:
        """IoU of painted vs predicted graspable voxels (None if not computable or both empty)."""
        painted = self.painted_voxels()
        if painted is None:
            return None
        predicted = self.result.graspable_voxels
        if not painted.any() and not predicted.any():
            return None  # nothing painted, nothing predicted: no agreement to speak of
        return iou(painted, predicted)

    # --- labels on disk ------------------------------------------------------------------

    def label_path(self, name: str | None = None) -> Path:
        """Where the labels are saved: beside the object file if that folder is writable.

        Args:
            name: Optional label-set name (``mug.labels.npz`` becomes ``mug-NAME.labels.npz``);
                refused if it could escape the folder.
        """
        obj = self.require_object()
        if self.object_path is not None:
            return self.file_label_path(self.object_path, name)
        suffix = "" if not name else "-" + check_name(name, what="label name")
        return self.labels_dir / f"{check_name(obj.name, what='object name')}{suffix}.labels.npz"

    def file_label_path(self, object_path: Path, name: str | None = None) -> Path:
        """Where the labels of the object file ``object_path`` are saved (opened or not): see
        :meth:`label_path`."""
        suffix = "" if not name else "-" + check_name(name, what="label name")
        default = default_label_path(object_path)
        path = default.with_name(default.name.replace(".labels.npz", f"{suffix}.labels.npz"))
        folder = path.parent
        if writable_folder(folder) and folder.resolve() not in self.read_only_dirs:
            return path
        return self.labels_dir / path.name

    def autosave_path(self) -> Path:
        """The autosave file; never the user's own label file."""
        return self.labels_dir / "autosave" / self.label_path().name

    def _write_labels(self, path: Path, *, exclusive: bool = False) -> Path:
        obj = self.require_object()
        metadata = {
            "object": obj.name,
            "category": obj.category,
            "source": obj.source,
            "size": obj.size,
            "saved_at": time.time(),
            "geometry": geometry_fingerprint(obj),  # what the labels belong to
        }
        return save_labels(
            path, self.base_points, self.labels.labels, metadata=metadata, exclusive=exclusive
        )

    def save_labels(
        self, name: str | None = None, *, overwrite: bool = False
    ) -> tuple[Path, Path | None]:
        """Save the labels (atomically); an existing file is kept as a ``.bak`` first.

        Args:
            name: Optional label-set name (see :meth:`label_path`).
            overwrite: Replace the file even if it changed since this tab read it.

        Returns:
            ``(path written, backup path or None)``.

        Raises:
            LabelConflictError: the file changed since this tab read or wrote it (or, never
                read here, exists), and ``overwrite`` is off.
        """
        path = self.label_path(name)
        with _SAVE_LOCK:
            current = file_version(path)
            if not overwrite and current is not None and current != self._seen.get(path):
                raise LabelConflictError(path)
            backup = keep_backup(path)
            self._write_labels(path)
            self._seen[path] = file_version(path)
        self.labels.mark_saved()
        return path, backup

    def save_labels_copy(self, name: str | None = None) -> Path:
        """Save the labels under the first free ``<name>-copy-<k>`` label-set name (claimed
        atomically: never over another file)."""
        from grasp_studio.safe_files import NameTakenError

        for k in range(1, 1000):
            copy = f"{name}-copy-{k}" if name else f"copy-{k}"
            path = self.label_path(copy)
            if path.exists():
                continue
            try:
                self._write_labels(path, exclusive=True)
            except NameTakenError:
                continue
            self._seen[path] = file_version(path)
            return path
        raise StudioError(f"{self.label_path(name).name}: no free name for a copy")

    def reload_labels(self, name: str | None = None) -> Path:
        """Load the label file as it is on disk now (one undoable step: this tab's labels
        stay in the undo history), and take that version as the one seen."""
        path = self.label_path(name)
        version = file_version(path)
        self.load_labels(path)
        self._seen[path] = version
        self.labels.mark_saved()
        return path

    def autosave(self) -> Path | None:
        """Write the autosave file if the labels changed since the last autosave."""
        if self.object is None or self.labels.revision == self._autosaved_revision:
            return None
        path = self._write_labels(self.autosave_path())
        self._autosaved_revision = self.labels.revision
        return path

    def newer_autosave(self) -> Path | None:
        """The autosave file if it is newer than the saved labels (unsaved work to restore)."""
        autosave = self.autosave_path()
        if not autosave.is_file():
            return None
        saved = self.label_path()
        if saved.is_file() and saved.stat().st_mtime >= autosave.stat().st_mtime:
            return None
        return autosave

    def load_labels(self, path: Path) -> None:
        """Load a label file as one undoable stroke, carried to our points if they differ."""
        label_file = load_labels(path)
        check_labels_fit(label_file, self.require_object(), path)
        if label_file.points.shape == self.base_points.shape and np.allclose(
            label_file.points, self.base_points
        ):
            labels = label_file.labels
        else:
            labels = transfer_labels(label_file.points, label_file.labels, self.base_points)
        self.labels.replace(labels)

    def labels_file_bytes(self) -> bytes:
        """The label file as bytes, for a browser download."""
        with tempfile.TemporaryDirectory() as folder:
            return self._write_labels(Path(folder) / "labels.npz").read_bytes()

    def export_dataset(self, out_dir: Path) -> tuple[Path, Path]:
        """Write the labelled object in the paper's dataset layout (one model)."""
        obj = self.require_object()
        category = obj.category or "custom"
        return export_dataset_layout(
            [(self.base_points, self.labels.labels)], out_dir, category=category
        )
