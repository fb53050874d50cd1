"""The studio's state, in plain classes that tests drive without a browser.

* :class:`NetworkRegistry`: the checkpoints a user can pick, loaded lazily and reloaded when
  the file changes (training rewrites it), each behind a :class:`CachingPredictor`;
* :class:`StudioSession`: what one browser tab works on: the object, its points as the network
  sees them (density / noise knobs), the painted labels, the latest pipeline result, the replay;
* :class:`ReplayCursor`: the position in a simulator replay (play / pause / scrub / speed);
* :class:`LatestOnlyRunner`: heavy work off the event loop, where only the newest request of a
  burst (a slider being dragged) is computed.

No viser here: :mod:`grasp_studio.studio.app` translates browser events into these calls.
"""

from __future__ import annotations

import dataclasses
import hashlib
import tempfile
import threading
import time
import traceback
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from grasp_studio.errors import GraspStudioError
from grasp_studio.grasp import Grasp
from grasp_studio.objects.labels import export_dataset_layout, load_labels, save_labels
from grasp_studio.objects.records import GraspObject, check_name, default_label_path
from grasp_studio.predict import Predictor
from grasp_studio.studio.labels import LabelState, keep_backup, user_labels_dir, writable_folder
from grasp_studio.voxelize import GRID_RESOLUTION

# Display names of the networks, in dropdown order, and their checkpoint file stems.
NETWORKS: dict[str, str] = {"Res-U-Net": "resunet", "U-Net": "unet", "Encoder-decoder": "encdec"}
# Points the studio keeps per object for painting (the network sees a subset of them).
DEFAULT_POINT_COUNT = 20_000


class StudioError(GraspStudioError):
    """A studio action that cannot be done (no object, unknown network, bad label name)."""


class CachingPredictor:
    """A :class:`~grasp_studio.predict.Predictor` that remembers its last few answers.

    A threshold or cluster-count change re-plans the same occupancy grid: the network is not
    run again. Anything else is delegated to the wrapped predictor.
    """

    def __init__(self, predictor: Predictor, *, capacity: int = 8) -> None:
        self.predictor = predictor
        self.capacity = capacity
        self._cache: OrderedDict[bytes, np.ndarray] = OrderedDict()
        self._lock = threading.Lock()
        # Per thread: each client's pipeline runs on its own worker, and one client's cache hit
        # must not be reported to another.
        self._last = threading.local()
        self.hits = 0
        self.misses = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.predictor, name)

    def predict(self, occupancy: np.ndarray) -> np.ndarray:
        """Probabilities for ``occupancy``, from the cache when the same grid was seen."""
        grid = np.ascontiguousarray(occupancy)
        key = hashlib.blake2b(grid.tobytes(), digest_size=16).digest() + str(grid.shape).encode()
        with self._lock:
            if key in self._cache:
                self._cache.move_to_end(key)
                self.hits += 1
                self._last.cached = True
                return self._cache[key]
        probabilities = self.predictor.predict(grid)
        self._last.cached = False
        with self._lock:
            self.misses += 1
            self._cache[key] = probabilities
            while len(self._cache) > self.capacity:
                self._cache.popitem(last=False)
        return probabilities

    def last_answer_cached(self) -> bool:
        """Whether this thread's latest :meth:`predict` came from the cache."""
        return getattr(self._last, "cached", False)

    def clear(self) -> None:
        """Forget the cached answers (benchmarks measure the network, not the cache)."""
        with self._lock:
            self._cache.clear()

    def predict_batch(self, occupancy: np.ndarray) -> np.ndarray:
        """Batch prediction, each grid through :meth:`predict`'s cache."""
        return np.stack([self.predict(grid) for grid in np.asarray(occupancy)])


class NetworkRegistry:
    """The networks on offer: checkpoint paths by display name, loaded on first use.

    Args:
        checkpoints: Display name → checkpoint path; a missing file is listed as unavailable.
        device: Torch device for inference.
    """

    def __init__(self, checkpoints: dict[str, Path], *, device: str = "auto") -> None:
        self.checkpoints = dict(checkpoints)
        self.device = device
        self._loaded: dict[str, tuple[float, CachingPredictor]] = {}
        self._lock = threading.Lock()

    @classmethod
    def from_folder(cls, folder: Path, *, primary: Path | None = None) -> NetworkRegistry:
        """The three networks from ``folder/{resunet,unet,encdec}.safetensors``.

        Args:
            folder: Where the checkpoints live.
            primary: A checkpoint that replaces the Res-U-Net entry (``--checkpoint``).
        """
        checkpoints = {name: folder / f"{stem}.safetensors" for name, stem in NETWORKS.items()}
        if primary is not None:
            checkpoints["Res-U-Net"] = primary
        return cls(checkpoints)

    def available(self) -> list[str]:
        """Display names whose checkpoint file exists, in dropdown order."""
        return [name for name, path in self.checkpoints.items() if path.is_file()]

    def get(self, name: str) -> CachingPredictor:
        """The predictor for ``name``, (re)loaded if its file is new or was rewritten.

        Raises:
            StudioError: unknown name or missing file.
            grasp_studio.checkpoints.CheckpointError: a corrupt checkpoint.
        """
        path = self.checkpoints.get(name)
        if path is None:
            raise StudioError(f"unknown network {name!r}; choose one of {list(self.checkpoints)}")
        if not path.is_file():
            raise StudioError(f"{name}: checkpoint {path} does not exist (not trained yet?)")
        with self._lock:
            mtime = path.stat().st_mtime
            cached = self._loaded.get(name)
            if cached is None or cached[0] != mtime:
                predictor = Predictor.from_checkpoint(path, device=self.device)
                cached = (mtime, CachingPredictor(predictor))
                self._loaded[name] = cached
            return cached[1]


# A queued job with its callbacks: (job, on_done, on_error).
_QueuedJob = tuple[Callable[[], Any], Callable[[Any], None], Callable[[Exception], None]]


class LatestOnlyRunner:
    """Runs jobs one at a time on an executor; of the jobs queued meanwhile only the newest runs.

    A job or callback that raises never stops the runner: the next submission still runs.

    Args:
        executor: Where jobs run (a thread pool shared by the whole studio).
    """

    def __init__(self, executor: Executor) -> None:
        self._executor = executor
        self._lock = threading.Lock()
        self._pending: _QueuedJob
        self._has_pending = False
        self._running = False
        self._idle = threading.Event()
        self._idle.set()

    @property
    def busy(self) -> bool:
        """Whether a job is running or waiting."""
        return not self._idle.is_set()

    @property
    def pending(self) -> bool:
        """Whether a job waits behind the running one (a newer request is on its way)."""
        with self._lock:
            return self._has_pending

    def submit(
        self,
        job: Callable[[], Any],
        on_done: Callable[[Any], None],
        on_error: Callable[[Exception], None],
    ) -> None:
        """Queue ``job``; ``on_done(result)`` or ``on_error(exception)`` runs on the worker.

        An exception raised by ``on_done`` is handed to ``on_error`` too; one raised by
        ``on_error`` is printed to the console.
        """
        with self._lock:
            self._pending = (job, on_done, on_error)
            self._has_pending = True
            self._idle.clear()
            if self._running:
                return
            self._running = True
        self._executor.submit(self._drain)

    def _take(self) -> _QueuedJob | None:
        """The queued job, or None after marking the runner idle (one step, under the lock)."""
        with self._lock:
            if not self._has_pending:
                self._running = False
                self._idle.set()
                return None
            self._has_pending = False
            return self._pending

    def _drain(self) -> None:
        try:
            while (queued := self._take()) is not None:
                _run_job(*queued)
        except BaseException:
            # Only what _run_job lets through (KeyboardInterrupt, SystemExit): leave the runner
            # startable, or every later submit would only queue. The queued job is dropped.
            # (Not a ``finally``: after _take returned None a new drain may already own it.)
            with self._lock:
                self._running = self._has_pending = False
                self._idle.set()
            raise

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until no job runs or waits; returns False on timeout."""
        return self._idle.wait(timeout)


def _run_job(
    job: Callable[[], Any], on_done: Callable[[Any], None], on_error: Callable[[Exception], None]
) -> None:
    """Run ``job`` and its callback; nothing an ``Exception`` raises gets past this."""
    try:
        result = job()
    except Exception as error:  # reported to the user; the worker keeps serving
        _report_error(on_error, error)
        return
    try:
        on_done(result)
    except Exception as error:  # drawing the result failed: as bad as the job failing
        _report_error(on_error, error)


def _report_error(on_error: Callable[[Exception], None], error: Exception) -> None:
    try:
        on_error(error)
    except Exception as failure:  # nowhere left to report to but the console
        traceback.print_exception(error)
        traceback.print_exception(failure)


@dataclass
class ReplayCursor:
    """A position in a simulator replay, advanced by wall-clock time while playing.

    Attributes:
        replay: The simulator's :class:`~grasp_studio.simulation.replay.Replay`.
        frame: Current frame index.
        playing: Whether :meth:`advance` moves the cursor.
        speed: Replay seconds per wall-clock second.
    """

    replay: Any
    frame: int = 0
    playing: bool = False
    speed: float = 1.0

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return len(self.replay.times)

    @property
    def time(self) -> float:
        """Replay time of the current frame (seconds since the start of the physics)."""
        return float(self.replay.times[self.frame]) if self.n_frames else 0.0

    def seek_frame(self, frame: int) -> None:
        """Jump to ``frame`` (clipped to the replay)."""
        self.frame = int(np.clip(frame, 0, max(self.n_frames - 1, 0)))

    def advance(self, wall_seconds: float) -> bool:
        """Move on by ``wall_seconds × speed`` while playing; stops at the last frame.

        Returns:
            Whether the frame changed.
        """
        if not self.playing or self.n_frames == 0:
            return False
        end = float(self.replay.times[-1])
        target = min(self.time + wall_seconds * self.speed, end)
        frame = self.replay.frame_at(target)
        # Less than one frame per tick at slow speeds: step anyway so playback never stalls.
        if frame == self.frame and target < end:
            frame = min(self.frame + 1, self.n_frames - 1)
        changed = frame != self.frame
        self.frame = frame
        if self.frame >= self.n_frames - 1:
            self.playing = False
        return changed

    def play(self) -> None:
        """Start playing (from the beginning when at the end)."""
        if self.frame >= self.n_frames - 1:
            self.seek_frame(0)
        self.playing = True

    def phase(self) -> str:
        """Name of the trial phase the current frame is in (approach, close, lift, ...)."""
        current = ""
        for name, start in self.replay.phases:
            if start <= self.time + 1e-9:
                current = name
        return current

    def gripper_pose(self) -> np.ndarray | None:
        """Gripper pose (7,) xyz + wxyz at the current frame; None before the gripper exists."""
        pose = np.asarray(self.replay.gripper_poses[self.frame], dtype=np.float64)
        return None if not np.isfinite(pose).all() else pose

    def object_pose(self) -> np.ndarray:
        """Object resting-frame pose (7,) xyz + wxyz at the current frame."""
        return np.asarray(self.replay.object_poses[self.frame], dtype=np.float64)

    def finger_opening(self) -> float:
        """Distance between the finger pads at the current frame (metres; NaN if no gripper)."""
        return float(self.replay.finger_openings[self.frame])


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
    from grasp_studio.simulation.perception import degrade_points_indexed

    return degrade_points_indexed(
        np.asarray(points, dtype=np.float64),
        density=density,
        noise=noise_voxels,
        rng=np.random.default_rng(seed),
        resolution=resolution,
    )


def voxel_iou(first: np.ndarray, second: np.ndarray) -> float | None:
    """Intersection over union of two boolean grids (None when both are empty)."""
    union = int(np.logical_or(first, second).sum())
    if union == 0:
        return None
    return int(np.logical_and(first, second).sum()) / union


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
        self.plan_from_labels = False
        self.result: Any = None
        self.result_generation = -1
        self.generation = 0
        self.trial: Any = None
        self.replay: ReplayCursor | None = None
        self.trial_outcomes: list[bool] = []
        self.trial_generation = 0
        self._autosaved_revision = 0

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
        return voxel_iou(painted, self.result.graspable_voxels)

    # --- labels on disk ------------------------------------------------------------------

    def label_path(self, name: str | None = None) -> Path:
        """Where the labels are saved: beside the object file if that folder is writable.

        Args:
            name: Optional label-set name (``mug.labels.npz`` becomes ``mug-NAME.labels.npz``);
                refused if it could escape the folder.
        """
        obj = self.require_object()
        suffix = "" if not name else "-" + check_name(name, what="label name")
        if self.object_path is not None:
            default = default_label_path(self.object_path)
            path = default.with_name(default.name.replace(".labels.npz", f"{suffix}.labels.npz"))
            folder = path.parent
            if writable_folder(folder) and folder.resolve() not in self.read_only_dirs:
                return path
            return self.labels_dir / path.name
        return self.labels_dir / f"{check_name(obj.name, what='object name')}{suffix}.labels.npz"

    def autosave_path(self) -> Path:
        """The autosave file; never the user's own label file."""
        return self.labels_dir / "autosave" / self.label_path().name

    def _write_labels(self, path: Path) -> Path:
        obj = self.require_object()
        metadata = {
            "object": obj.name,
            "category": obj.category,
            "source": obj.source,
            "size": obj.size,
            "saved_at": time.time(),
        }
        return save_labels(path, self.base_points, self.labels.labels, metadata=metadata)

    def save_labels(self, name: str | None = None) -> tuple[Path, Path | None]:
        """Save the labels (atomically); an existing file is kept as ``.bak`` first.

        Returns:
            ``(path written, backup path or None)``.
        """
        path = self.label_path(name)
        backup = keep_backup(path)
        self._write_labels(path)
        self.labels.mark_saved()
        return path, backup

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


def planner_config(clusters: int) -> Any:
    """Planner settings for the studio's cluster knob (0: the planner's size rule)."""
    from grasp_studio.planner import PlannerConfig

    return PlannerConfig(n_clusters=clusters if clusters > 0 else None)


def compute_pipeline(request: PipelineRequest, registry: NetworkRegistry, table_z: float) -> Any:
    """Run :func:`grasp_studio.pipeline.run_pipeline` for a request (on a worker thread).

    With ``request.plan_labels`` the grasp is planned on the painted graspable points instead
    of the predicted ones (the prediction is still shown): what would the planner do with
    perfect labels?

    Returns:
        The :class:`~grasp_studio.pipeline.PipelineResult` (a failed plan is in ``.error``).
    """
    from grasp_studio.pipeline import run_pipeline
    from grasp_studio.planner import PlanningError, plan_grasp

    config = planner_config(request.clusters)
    predictor = registry.get(request.network)
    result = run_pipeline(
        request.points,
        predictor,
        table_z=table_z,
        threshold=request.threshold,
        planner=config,
        seed=request.seed,
    )
    result = dataclasses.replace(result, prediction_cached=predictor.last_answer_cached())
    if request.plan_labels is None:
        return result
    tick = time.perf_counter()
    plan, error = None, None
    try:
        graspable = request.points[request.plan_labels]
        plan = plan_grasp(
            request.points, graspable, table_z=table_z, config=config, seed=request.seed
        )
    except PlanningError as failure:
        error = failure
    timings = {**result.timings, "plan_ms": (time.perf_counter() - tick) * 1e3}
    return dataclasses.replace(result, plan=plan, error=error, timings=timings)


def grasp_in_placement(grasp: Grasp, placement: dict[str, float], table_z: float) -> Grasp:
    """Move a grasp planned in the object's resting frame to where a trial placed the object.

    Args:
        grasp: Grasp in the resting frame (object centred, bottom at the table height).
        placement: ``x``, ``y``, ``yaw`` of the trial (see
            :func:`grasp_studio.simulation.trial.object_placement`).
        table_z: Table height of the trial.
    """
    yaw = placement["yaw"]
    rotation = np.array(
        [[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
    )
    offset = np.array([placement["x"], placement["y"], table_z])
    return Grasp(
        position=rotation @ grasp.position + offset,
        approach=rotation @ grasp.approach,
        closing=rotation @ grasp.closing,
        width=grasp.width,
    )


def trial_config(session: StudioSession, table_z: float) -> Any:
    """Trial settings from the session's knobs (complete surface, the paper's setting)."""
    from grasp_studio.simulation import TrialConfig

    return TrialConfig(
        perception="complete",
        density=session.density,
        noise=session.noise_voxels,
        threshold=session.threshold,
        planner=planner_config(session.clusters),
        table_z=table_z,
    )


def run_grasp_trial(
    obj: GraspObject,
    predictor: Any,
    *,
    seed: int,
    config: Any,
    grasp: Grasp | None = None,
    progress: Callable[[float], None] | None = None,
) -> Any:
    """One PyBullet trial; a studio grasp (resting frame) is moved to the trial's placement.

    Raises:
        StudioError: the object has no mesh (point clouds cannot be simulated).
    """
    from grasp_studio.simulation import run_trial
    from grasp_studio.simulation.trial import object_placement

    if obj.mesh is None:
        raise StudioError(f"{obj.name} is a point cloud: the simulator needs a mesh")
    if grasp is not None:
        grasp = grasp_in_placement(grasp, object_placement(seed, config), config.table_z)
    return run_trial(obj, predictor, seed=seed, config=config, grasp=grasp, progress=progress)
