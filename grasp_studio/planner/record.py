"""The plan record :class:`GraspPlan`: every intermediate of one run, and its files."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from grasp_studio.errors import GraspStudioError
from grasp_studio.grasp import FRANKA_LIKE, Grasp, GripperSpec
from grasp_studio.planner.config import Method, PlannerConfig
from grasp_studio.planner.paths import ObjectSamples, PathFans
from grasp_studio.planner.reasons import REASONS
from grasp_studio.safe_files import atomic_write


@dataclass
class GraspPlan:
    """Every intermediate of one planning run (m candidates, N paths each).

    Attributes:
        object_points: (n, 3) object points, world metres.
        graspable_points: (g, 3) points of the graspable part.
        table_z: Table height.
        method: Planner method used.
        samples: The object on its 32³ grid (:class:`ObjectSamples`; ``voxel_size``,
            ``voxel_points``, ``score_points``, ``score_weights`` read it).
        cluster_labels: (g,) cluster of each graspable point.
        kmeans_centroids: (m, 3) K-means centroids.
        centroids: (m, 3) the grasp candidates, centres of the path fans: the K-means
            centroids, or those snapped onto the part (``snap_candidates``).
        part_axis: (3,) main axis (PCA) of the whole graspable part; part_centre: its mean.
        candidate_axes: (m, 3) axis each candidate was scored against.
        axis_sources: (m,) where each axis came from, index into :data:`AXIS_SOURCES`.
        paths: The fans of approach paths and what the checks found (:class:`PathFans`;
            ``approach_directions``, ``start_points``, ``angles``, ``feasible``, ``reasons``,
            ``closing_directions``, ``rolls``, ``depths``, ``widths`` read it).
        scores: (m, N) the paper's score of every path (also infeasible ones).
        best_paths: (m,) index of each candidate's chosen path, -1 if none.
        best_scores: (m,) score of that path, NaN if none.
        chosen_candidate: Index of the chosen candidate.
        chosen_path: Index of the chosen path of that candidate.
        grasp: The chosen grasp (see :mod:`grasp_studio.grasp` for the frame).
        config: Planner settings; gripper: gripper geometry; seed: K-means seed.
        timings: Milliseconds per stage, and ``total_ms``.
        dropped: (k, 2) ``(candidate, path)`` of each path the clearance check dropped, in
            the order they were tried (their reason is in :attr:`reasons`, their grasp in
            :meth:`path_grasp`); empty for the paper's method.
        success: (m, N) predicted P(success) of each path the learned method scored (NaN for
            the others); empty (0, 0) for the other methods.
    """

    object_points: np.ndarray
    graspable_points: np.ndarray
    table_z: float
    method: Method
    samples: ObjectSamples
    cluster_labels: np.ndarray
    kmeans_centroids: np.ndarray
    centroids: np.ndarray
    part_axis: np.ndarray
    part_centre: np.ndarray
    candidate_axes: np.ndarray
    axis_sources: np.ndarray
    paths: PathFans
    scores: np.ndarray
    best_paths: np.ndarray
    best_scores: np.ndarray
    chosen_candidate: int
    chosen_path: int
    grasp: Grasp
    config: PlannerConfig = field(default_factory=PlannerConfig)
    gripper: GripperSpec = FRANKA_LIKE
    seed: int = 0
    timings: dict[str, float] = field(default_factory=dict)
    dropped: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    success: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    # The records' fields under the plan's own names (also the names in its files).
    @property
    def voxel_size(self) -> float:
        return self.samples.voxel_size

    @property
    def score_points(self) -> np.ndarray:
        return self.samples.score_points

    @property
    def score_weights(self) -> np.ndarray:
        return self.samples.score_weights

    @property
    def voxel_points(self) -> np.ndarray:
        return self.samples.voxel_points

    @property
    def approach_directions(self) -> np.ndarray:
        return self.paths.approach

    @property
    def start_points(self) -> np.ndarray:
        return self.paths.start_points

    @property
    def angles(self) -> np.ndarray:
        return self.paths.angles

    @property
    def feasible(self) -> np.ndarray:
        return self.paths.feasible

    @property
    def reasons(self) -> np.ndarray:
        return self.paths.reasons

    @property
    def closing_directions(self) -> np.ndarray:
        return self.paths.closing

    @property
    def rolls(self) -> np.ndarray:
        return self.paths.rolls

    @property
    def depths(self) -> np.ndarray:
        return self.paths.depths

    @property
    def widths(self) -> np.ndarray:
        return self.paths.widths

    @property
    def n_candidates(self) -> int:
        """Number of grasp candidates (clusters)."""
        return len(self.centroids)

    def path_grasp(self, candidate: int, path: int) -> Grasp:
        """The grasp of any path of any candidate, built as the chosen :attr:`grasp` is.

        Raises:
            GraspStudioError: if the path was not checked to the end (no depth or width).
        """
        m, n = self.depths.shape
        if not (0 <= candidate < m and 0 <= path < n):
            raise GraspStudioError(f"no path {path} of candidate {candidate} in a {m}×{n} plan")
        if not np.isfinite([self.depths[candidate, path], self.widths[candidate, path]]).all():
            raise GraspStudioError(
                f"path {path} of candidate {candidate} has no grasp: "
                f"it failed the {REASONS[self.reasons[candidate, path]]} check"
            )
        return grasp_of_path(
            self.centroids,
            self.approach_directions,
            self.closing_directions,
            self.depths,
            self.widths,
            candidate,
            path,
        )

    def reason_counts(self) -> dict[str, int]:
        """How many paths ended with each reason code, over all candidates."""
        counts = np.bincount(self.reasons.ravel(), minlength=len(REASONS))
        return {name: int(count) for name, count in zip(REASONS, counts, strict=True)}

    def summary(self) -> dict[str, Any]:
        """Small JSON-friendly digest: the grasp, the candidates, counts and timings."""
        return {
            "method": self.method,
            "grasp": self.grasp.to_dict(),
            "chosen_candidate": self.chosen_candidate,
            "chosen_path": self.chosen_path,
            "chosen_score": float(self.best_scores[self.chosen_candidate]),
            "n_candidates": self.n_candidates,
            "n_graspable_points": len(self.graspable_points),
            "candidates": self.centroids.tolist(),
            "best_scores": [_finite_or_none(v) for v in self.best_scores],
            "part_axis": self.part_axis.tolist(),
            "reasons": self.reason_counts(),
            "dropped": self.dropped_paths(),
            "timings": dict(self.timings),
            **self._success_summary(),
        }

    def _success_summary(self) -> dict[str, Any]:
        """The learned method's predicted success: the chosen grasp's and each candidate's."""
        if self.success.size == 0:
            return {}
        best = [
            _finite_or_none(self.success[c, p]) if p >= 0 else None
            for c, p in enumerate(self.best_paths)
        ]
        return {
            "chosen_success": _finite_or_none(
                self.success[self.chosen_candidate, self.chosen_path]
            ),
            "best_success": best,
            "n_scored": int(np.isfinite(self.success).sum()),
        }

    def dropped_paths(self) -> list[dict[str, Any]]:
        """The paths the clearance check dropped, in order: candidate, path, reason."""
        return [
            {"candidate": int(c), "path": int(p), "reason": REASONS[self.reasons[c, p]]}
            for c, p in self.dropped.reshape(-1, 2)
        ]

    def _arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in _ARRAY_DTYPES}

    def _meta(self) -> dict[str, Any]:
        return {
            "table_z": self.table_z,
            "method": self.method,
            "voxel_size": self.voxel_size,
            "chosen_candidate": self.chosen_candidate,
            "chosen_path": self.chosen_path,
            "grasp": self.grasp.to_dict(),
            "config": dataclasses.asdict(self.config),
            "gripper": dataclasses.asdict(self.gripper),
            "seed": self.seed,
            "timings": dict(self.timings),
            "reason_names": list(REASONS),
        }

    def to_dict(self) -> dict[str, Any]:
        """Everything as a JSON-friendly dict (arrays as nested lists; inf/NaN as null)."""
        data = self._meta()
        for name, array in self._arrays().items():
            data[name] = _json_array(array)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GraspPlan:
        """Inverse of :meth:`to_dict`.

        Raises:
            GraspStudioError: ``data`` is not a plan.
        """
        try:
            arrays = {
                name: _array_from_json(data[name], name)
                for name in _ARRAY_DTYPES
                if name in data or name not in _OPTIONAL_ARRAYS
            }
            return cls._build(data, arrays)
        except (KeyError, TypeError, ValueError) as error:
            raise GraspStudioError(f"not a grasp plan ({type(error).__name__}: {error})") from None

    def to_npz(self, path: str | Path) -> None:
        """Write the plan to ``path`` (.npz), atomically (temporary file, then rename)."""
        payload = dict(self._arrays())
        payload["meta_json"] = np.array(json.dumps(self._meta()))

        def write(temporary: Path) -> None:
            # An open file: given a name, savez would append ".npz" to the temporary one.
            with open(temporary, "wb") as handle:
                np.savez_compressed(handle, **payload)  # type: ignore[arg-type]  # numpy's stub

        atomic_write(path, write)

    @classmethod
    def from_npz(cls, path: str | Path) -> GraspPlan:
        """Read a plan written by :meth:`to_npz`.

        Raises:
            GraspStudioError: the file is missing, not an npz, or not a plan.
        """
        try:
            with np.load(path, allow_pickle=False) as archive:
                meta = json.loads(str(archive["meta_json"]))
                arrays = {
                    name: archive[name]
                    for name in _ARRAY_DTYPES
                    if name in archive.files or name not in _OPTIONAL_ARRAYS
                }
            return cls._build(meta, arrays)
        except FileNotFoundError:
            raise GraspStudioError(f"{path}: no such file") from None
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise GraspStudioError(f"{path}: not a grasp plan file ({error})") from None

    @classmethod
    def _build(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> GraspPlan:
        config = dict(meta["config"])
        typed = {
            name: np.asarray(array, dtype=_ARRAY_DTYPES[name]) for name, array in arrays.items()
        }
        dropped = typed.pop("dropped", np.zeros((0, 2), dtype=np.int64))
        success = typed.pop("success", np.zeros((0, 0)))
        samples = ObjectSamples(
            voxel_size=float(meta["voxel_size"]),
            **{name: typed.pop(name) for name in ("voxel_points", "score_points", "score_weights")},
        )
        typed.pop("feasible")  # the reasons say it
        reasons = typed.pop("reasons")
        unknown = np.full(reasons.shape, np.nan)  # the depth range is not kept in files
        paths = PathFans(
            approach=typed.pop("approach_directions"),
            start_points=typed.pop("start_points"),
            angles=typed.pop("angles"),
            reasons=reasons,
            closing=typed.pop("closing_directions"),
            rolls=typed.pop("rolls"),
            depth_low=unknown,
            depth_high=unknown.copy(),
            depths=typed.pop("depths"),
            widths=typed.pop("widths"),
        )
        return cls(
            **typed,
            samples=samples,
            paths=paths,
            dropped=dropped.reshape(-1, 2),
            success=success if success.size else np.zeros((0, 0)),
            table_z=float(meta["table_z"]),
            method=meta["method"],
            chosen_candidate=int(meta["chosen_candidate"]),
            chosen_path=int(meta["chosen_path"]),
            grasp=Grasp.from_dict(meta["grasp"]),
            config=PlannerConfig(**config),
            gripper=GripperSpec(**meta["gripper"]),
            seed=int(meta["seed"]),
            timings={k: float(v) for k, v in meta["timings"].items()},
        )


_ARRAY_DTYPES: dict[str, Any] = {
    "object_points": np.float64,
    "graspable_points": np.float64,
    "score_points": np.float64,
    "score_weights": np.float64,
    "voxel_points": np.float64,
    "cluster_labels": np.int64,
    "kmeans_centroids": np.float64,
    "centroids": np.float64,
    "part_axis": np.float64,
    "part_centre": np.float64,
    "candidate_axes": np.float64,
    "axis_sources": np.uint8,
    "approach_directions": np.float64,
    "start_points": np.float64,
    "angles": np.float64,
    "scores": np.float64,
    "feasible": bool,
    "reasons": np.uint8,
    "closing_directions": np.float64,
    "rolls": np.float64,
    "depths": np.float64,
    "widths": np.float64,
    "best_paths": np.int64,
    "best_scores": np.float64,
    "dropped": np.int64,
    "success": np.float64,
}
# Arrays that plans written before them lack.
_OPTIONAL_ARRAYS = ("dropped", "success")


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _json_array(array: np.ndarray) -> list[Any]:
    if array.dtype.kind == "f":
        as_object = array.astype(object)
        as_object[~np.isfinite(array)] = None
        return as_object.tolist()
    return array.tolist()


def _array_from_json(value: Any, name: str) -> np.ndarray:
    dtype = _ARRAY_DTYPES[name]
    if dtype is np.float64:
        return np.array(value, dtype=object).astype(np.float64)  # None → nan
    return np.asarray(value, dtype=dtype)


def grasp_of_path(
    centroids: np.ndarray,
    approach: np.ndarray,
    closing: np.ndarray,
    depths: np.ndarray,
    widths: np.ndarray,
    candidate: int,
    path: int,
) -> Grasp:
    """The grasp of one path: fingertips ``depth`` past the candidate along the approach."""
    return Grasp(
        position=centroids[candidate] + depths[candidate, path] * approach[path],
        approach=approach[path].copy(),
        closing=closing[candidate, path].copy(),
        width=float(widths[candidate, path]),
    )
