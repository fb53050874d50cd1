"""Graspable points → one 6-DOF grasp, by the paper's Section IV (and an improved variant).

Stages (each timed, each result kept in :class:`GraspPlan` for the studio to draw):

1. **Clusters.** K-means splits the graspable points into ``m`` clusters; each centroid is a
   grasp candidate. Size rule: ``m = ceil(L / (max_opening / 2))`` clipped to
   ``[1, max_clusters]``, where ``L`` is the graspable part's extent along its main axis
   (5th–95th percentile): one candidate per half opening, so neighbouring candidates are
   less than one opening apart along the part and a part the gripper spans gets one.
2. **Fans.** A Fibonacci sphere of ``n_paths`` points of radius ``approach_distance`` around
   each candidate; each path runs from a sphere point straight to the centre.
3. **Table filter.** A path is dropped when its start point is below the table, or when the
   gripper's boxes (two fingers, palm) reach below the table at the grasp pose or at the
   start pose. Heights vary linearly along a straight approach, so checking both ends covers
   the whole approach.
4. **Main axis.** PCA (largest-variance direction) of the whole graspable part, as the paper
   does (``axis_source="part"``); the improved method takes each candidate's own cluster
   when it is elongated, else the part, else the object around the candidate, else the whole
   object (``"local"``: a curved handle's direction at the grasp point is its local one, and
   a dozen predicted points on a knife's handle have no direction of their own).
5. **Score.** ``score = 2 (π − a)/π · Σᵢ min(1, 1/(dᵢ² + ε))`` with ``a`` ∈ [0, π/2] the
   angle between path and main axis and ``dᵢ`` the distance from object point ``i`` to the
   path segment, **in voxels of the object's 32³ grid** (metres / voxel size). The paper
   scores in its normalised 32³ frame: with ε = 0.01 the term saturates at 1 for points within
   about one voxel of the path and falls off as 1/d² beyond, whereas in metres every point of
   a 10 cm object would sit at d ≪ 1 m and the sum would merely count points. For speed the
   sum runs over the mean object point of each occupied cell of 2×2×2 voxels, weighted by how
   many points fell in it (``score_cell_voxels``; None sums over every point). Only paths
   that survive the table filter are scored (the others keep NaN).
6. **Selection.** Within a candidate the lowest-scoring path that passes every check wins;
   among candidates the one whose winner has the lowest score (the most free space around
   it). The grasp: approach along the path, fingers closing across the main axis
   (closing ∥ axis × approach), the candidate between the finger pads.

``method="paper"`` is the paper's procedure: fixed roll (closing ⟂ axis), the candidate
midway along the finger pads (or as deep as the table lets the fingertips go), full opening,
table filter only. ``method="improved"`` adds, per path: candidates snapped onto the part;
the roll about the approach axis nearest to "closing ⟂ axis" (within ``max_roll_deg``) that
keeps the gripper off the table (the paper rolled by hand); a grasp as deep as the object
and table allow; an opening fitted to the part between the pads (rejecting parts wider than
the gripper); no object point in the fingers' or palm's way at the grasp pose or along the
approach; and a seated grasp (fingertips past the part, not grazing it). Object checks run
on the lowest-scoring table-feasible paths first, in growing blocks, and stop at the first
block with a pass: the chosen path is the same as checking every path.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from grasp_studio.errors import GraspStudioError
from grasp_studio.files import atomic_write
from grasp_studio.grasp import FRANKA_LIKE, Grasp, GripperSpec
from grasp_studio.voxelize import check_points, grid_transform_for

Method = Literal["paper", "improved"]
AxisSource = Literal["part", "local"]
# Where a candidate's main axis came from (GraspPlan.axis_sources), index = code.
AXIS_SOURCES: tuple[str, ...] = ("part", "cluster", "object_near", "object")
DistanceUnit = Literal["voxel", "metre"]

# Reason codes of GraspPlan.reasons, index = code.
REASONS: tuple[str, ...] = (
    "feasible",
    "start_below_table",
    "gripper_hits_table",
    "part_too_wide",
    "hits_object",
    "not_checked",
    "nothing_between_pads",
    "too_shallow",
)
(
    FEASIBLE,
    START_BELOW_TABLE,
    GRIPPER_HITS_TABLE,
    PART_TOO_WIDE,
    HITS_OBJECT,
    NOT_CHECKED,
    NOTHING_BETWEEN_PADS,
    TOO_SHALLOW,
) = range(8)
# A grasp counts as seated with the fingertips up to this short (m) of the part's far side.
SEAT_TOLERANCE = 0.002


class PlanningError(GraspStudioError):
    """No grasp can be planned; ``reason`` is ``"no_graspable"`` or ``"no_feasible_path"``."""

    def __init__(self, reason: Literal["no_graspable", "no_feasible_path"], message: str):
        super().__init__(message)
        self.reason = reason

    def __reduce__(self) -> tuple[Any, ...]:
        # Survive pickling (trials run in worker processes): rebuild with both arguments.
        return (type(self), (self.reason, str(self)))


@dataclass(frozen=True)
class PlannerConfig:
    """Every knob of the planner (Section IV of the paper, plus the improved checks).

    Attributes:
        method: ``"paper"`` (the paper's procedure exactly) or ``"improved"``.
        n_paths: Approach paths per candidate (Fibonacci sphere points; paper: 256).
        epsilon: ε of the score (paper: 0.01), in squared distance units.
        n_clusters: Number of K-means clusters; None applies the size rule.
        max_clusters: Upper bound of the size rule.
        kmeans_n_init: K-means restarts (seeded).
        axis_source: ``"part"``: PCA of the whole graspable part (the paper); ``"local"``: per
            candidate the first elongated point set of its cluster, the whole graspable part,
            the object points within ``max_opening / 2`` of the candidate, the whole object
            (a small or round blob of predicted points has no reliable direction; the object
            around it, e.g. a knife lying flat, does). None picks by method (paper: part,
            improved: local).
        snap_candidates: Move each candidate from its K-means centroid onto the part: to the
            mean of the cluster's points near the point closest to the centroid (the centroid
            of a curved part such as a C-shaped handle lies in the air beside it). None picks
            by method (paper: no, improved: yes).
        min_elongation: ``"local"`` axes: a point set counts as elongated when its largest
            PCA standard deviation is at least this multiple of the second.
        min_axis_points: ``"local"`` axes: fewest points a set needs to be used.
        distance_unit: Unit of d in the score: voxels of the object's grid (the paper's
            normalised frame) or metres.
        score_cell_voxels: The score sums over the mean object point of each occupied cubic
            cell of this many voxels, weighted by its point count (None: over every point).
        table_clearance: Margin (m) the gripper must keep above the table.
        max_roll_deg: Improved: largest roll away from "closing ⟂ axis" tried to clear the table.
        roll_step_deg: Improved: step of the roll search.
        object_clearance: Improved: margin (m) around the gripper boxes and the part's width.
        tip_clearance: Improved: margin (m) the fingertips stop short of an obstacle ahead.
        table_seat: Improved: for a candidate within half the finger depth of the table, a
            descending grasp must bring the fingertips within this (m) of the table: a part
            lying low may reach down to the table where no camera saw it.
        max_depth_fraction: Improved: deepest grasp, as the fraction of the finger depth by
            which the candidate sits inside the fingers (1 would put it against the palm).
        min_depth_fraction: Improved: shallowest acceptable grasp, same unit.
        check_block: Improved: paths per candidate in the first block of object checks
            (later blocks double).
    """

    method: Method = "improved"
    n_paths: int = 256
    epsilon: float = 0.01
    n_clusters: int | None = None
    max_clusters: int = 8
    kmeans_n_init: int = 1
    axis_source: AxisSource | None = None
    snap_candidates: bool | None = None
    min_elongation: float = 2.0
    min_axis_points: int = 20
    distance_unit: DistanceUnit = "voxel"
    score_cell_voxels: float | None = 2.0
    table_clearance: float = 0.002
    max_roll_deg: float = 45.0
    roll_step_deg: float = 15.0
    object_clearance: float = 0.005
    tip_clearance: float = 0.002
    table_seat: float = 0.005
    max_depth_fraction: float = 0.8
    min_depth_fraction: float = 0.0
    check_block: int = 8

    def resolved_axis_source(self) -> AxisSource:
        """The axis source in effect (``axis_source`` or the method's default)."""
        if self.axis_source is not None:
            return self.axis_source
        return "part" if self.method == "paper" else "local"

    def resolved_snap_candidates(self) -> bool:
        """Whether candidates are snapped onto the part (``snap_candidates`` or by method)."""
        if self.snap_candidates is not None:
            return self.snap_candidates
        return self.method == "improved"

    def validate(self) -> None:
        """Raise :class:`GraspStudioError` for settings that cannot work."""
        if self.method not in ("paper", "improved"):
            raise GraspStudioError(f"unknown planner method {self.method!r}")
        if self.n_paths < 1:
            raise GraspStudioError(f"n_paths must be at least 1, got {self.n_paths}")
        if not self.epsilon > 0:
            raise GraspStudioError(f"epsilon must be positive, got {self.epsilon}")
        if self.n_clusters is not None and self.n_clusters < 1:
            raise GraspStudioError(f"n_clusters must be at least 1, got {self.n_clusters}")
        if self.score_cell_voxels is not None and not self.score_cell_voxels > 0:
            raise GraspStudioError("score_cell_voxels must be positive (or None: every point)")
        if self.max_clusters < 1 or self.check_block < 1:
            raise GraspStudioError("max_clusters and check_block must be at least 1")
        if not 0.0 <= self.min_depth_fraction <= self.max_depth_fraction <= 1.0:
            raise GraspStudioError("need 0 <= min_depth_fraction <= max_depth_fraction <= 1")


@dataclass
class GraspPlan:
    """Every intermediate of one planning run (m candidates, N paths each).

    Attributes:
        object_points: (n, 3) object points, world metres.
        graspable_points: (g, 3) points of the graspable part.
        table_z: Table height.
        method: Planner method used.
        voxel_size: Edge of one voxel of the object's 32³ grid (m); the score's distance unit.
        score_points: (s, 3) points the score sums over; score_weights: (s,) their counts.
        voxel_points: (c, 3) mean object point per occupied voxel, for the object checks.
        cluster_labels: (g,) cluster of each graspable point.
        kmeans_centroids: (m, 3) K-means centroids.
        centroids: (m, 3) the grasp candidates, centres of the path fans: the K-means
            centroids, or those snapped onto the part (``snap_candidates``).
        part_axis: (3,) main axis (PCA) of the whole graspable part; part_centre: its mean.
        candidate_axes: (m, 3) axis each candidate was scored against.
        axis_sources: (m,) where each axis came from, index into :data:`AXIS_SOURCES`.
        approach_directions: (N, 3) unit directions of travel (start → candidate), same fan
            for every candidate.
        start_points: (m, N, 3) path start points on each sphere.
        angles: (m, N) angle a ∈ [0, π/2] between path and axis.
        scores: (m, N) the paper's score of every path (also infeasible ones).
        feasible: (m, N) paths that passed every check that ran.
        reasons: (m, N) uint8 code into :data:`REASONS` (first failed check).
        closing_directions: (m, N, 3) closing direction (+y) of each path's gripper.
        rolls: (m, N) roll (rad) away from "closing ⟂ axis" (improved method; else 0).
        depths: (m, N) how far (m) the fingertips pass beyond the candidate; NaN if unchecked.
        widths: (m, N) opening width (m); NaN where not computed.
        best_paths: (m,) index of each candidate's chosen path, -1 if none.
        best_scores: (m,) score of that path, NaN if none.
        chosen_candidate: Index of the chosen candidate.
        chosen_path: Index of the chosen path of that candidate.
        grasp: The chosen grasp (see :mod:`grasp_studio.grasp` for the frame).
        config: Planner settings; gripper: gripper geometry; seed: K-means seed.
        timings: Milliseconds per stage, and ``total_ms``.
    """

    object_points: np.ndarray
    graspable_points: np.ndarray
    table_z: float
    method: Method
    voxel_size: float
    score_points: np.ndarray
    score_weights: np.ndarray
    voxel_points: np.ndarray
    cluster_labels: np.ndarray
    kmeans_centroids: np.ndarray
    centroids: np.ndarray
    part_axis: np.ndarray
    part_centre: np.ndarray
    candidate_axes: np.ndarray
    axis_sources: np.ndarray
    approach_directions: np.ndarray
    start_points: np.ndarray
    angles: np.ndarray
    scores: np.ndarray
    feasible: np.ndarray
    reasons: np.ndarray
    closing_directions: np.ndarray
    rolls: np.ndarray
    depths: np.ndarray
    widths: np.ndarray
    best_paths: np.ndarray
    best_scores: np.ndarray
    chosen_candidate: int
    chosen_path: int
    grasp: Grasp
    config: PlannerConfig = field(default_factory=PlannerConfig)
    gripper: GripperSpec = FRANKA_LIKE
    seed: int = 0
    timings: dict[str, float] = field(default_factory=dict)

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
        return _path_grasp(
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
            "timings": dict(self.timings),
        }

    def _arrays(self) -> dict[str, np.ndarray]:
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if isinstance(getattr(self, f.name), np.ndarray)
        }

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

    def to_json(self) -> dict[str, Any]:
        """Everything as a JSON-friendly dict (arrays as nested lists; inf/NaN as null)."""
        data = self._meta()
        for name, array in self._arrays().items():
            data[name] = _json_array(array)
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> GraspPlan:
        """Inverse of :meth:`to_json`.

        Raises:
            GraspStudioError: ``data`` is not a plan.
        """
        try:
            arrays = {name: _array_from_json(data[name], name) for name in _ARRAY_DTYPES}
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
                np.savez_compressed(handle, **payload)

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
                arrays = {name: archive[name] for name in _ARRAY_DTYPES}
            return cls._build(meta, arrays)
        except FileNotFoundError:
            raise GraspStudioError(f"{path}: no such file") from None
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise GraspStudioError(f"{path}: not a grasp plan file ({error})") from None

    @classmethod
    def _build(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> GraspPlan:
        config = dict(meta["config"])
        return cls(
            **{
                name: np.asarray(arrays[name], dtype=dtype) for name, dtype in _ARRAY_DTYPES.items()
            },
            table_z=float(meta["table_z"]),
            method=meta["method"],
            voxel_size=float(meta["voxel_size"]),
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
}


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


# --------------------------------------------------------------------------------------------
# Stages (pure functions)
# --------------------------------------------------------------------------------------------


def fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` near-uniform unit vectors (N, 3) on the sphere (Fibonacci lattice)."""
    index = np.arange(n, dtype=np.float64)
    z = 1.0 - (2.0 * index + 1.0) / n
    radius = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    golden_angle = math.pi * (3.0 - math.sqrt(5.0))
    theta = golden_angle * index
    return np.column_stack([radius * np.cos(theta), radius * np.sin(theta), z])


def principal_axis(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """PCA of ``points``: (unit axis of largest variance, standard deviations, descending).

    The axis sign is fixed (largest component positive) so that results are reproducible.
    """
    points = np.asarray(points, dtype=np.float64)
    centred = points - points.mean(axis=0)
    covariance = centred.T @ centred / max(len(points), 1)
    variances, vectors = np.linalg.eigh(covariance)
    axis = vectors[:, -1]
    if axis[np.argmax(np.abs(axis))] < 0:
        axis = -axis
    return axis, np.sqrt(np.clip(variances[::-1], 0.0, None))


def local_axes(
    graspable: np.ndarray,
    labels: np.ndarray,
    candidates: np.ndarray,
    object_points: np.ndarray,
    *,
    radius: float,
    min_elongation: float,
    min_points: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Per candidate, the axis of the first elongated set (see ``PlannerConfig.axis_source``).

    Returns:
        ``(axes (m, 3), sources (m,))``, sources indexing :data:`AXIS_SOURCES`.
    """

    def elongated(points: np.ndarray) -> np.ndarray | None:
        if len(points) < min_points:
            return None
        axis, spread = principal_axis(points)
        return axis if spread[0] >= min_elongation * max(spread[1], 1e-12) else None

    part = elongated(graspable)
    whole = principal_axis(object_points)[0]
    axes = np.empty((len(candidates), 3))
    sources = np.empty(len(candidates), dtype=np.uint8)
    for k, candidate in enumerate(candidates):  # m ≤ max_clusters
        axis, source = elongated(graspable[labels == k]), 1
        if axis is None:
            axis, source = part, 0
        if axis is None:
            close = ((object_points - candidate) ** 2).sum(axis=1) <= radius * radius
            axis, source = elongated(object_points[close]), 2
        if axis is None:
            axis, source = whole, 3
        axes[k], sources[k] = axis, source
    return axes, sources


def part_extent(points: np.ndarray, axis: np.ndarray) -> float:
    """Extent (m) of ``points`` along ``axis``, between the 5th and 95th percentiles."""
    projection = np.asarray(points, dtype=np.float64) @ axis
    low, high = np.percentile(projection, [5.0, 95.0])
    return float(high - low)


def cluster_count(extent: float, gripper: GripperSpec, max_clusters: int) -> int:
    """The size rule: one candidate per half opening along the part, in [1, max_clusters]."""
    spacing = gripper.max_opening / 2.0
    return int(np.clip(math.ceil(extent / spacing - 1e-9), 1, max_clusters))


def cluster_points(
    points: np.ndarray,
    n_clusters: int,
    *,
    seed: int,
    n_init: int = 1,
    max_iter: int = 100,
    cell: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """K-means → (labels (g,), centroids (m, 3)); seeded, deterministic.

    Seeds with scikit-learn's k-means++ (``sklearn.cluster.kmeans_plusplus``) and runs Lloyd's
    iterations in numpy: on this small problem (m ≤ 8) that takes a fraction of a millisecond,
    where ``sklearn.cluster.KMeans`` spends 6–35 ms in set-up and thread pools (measured here).
    Of ``n_init`` seeded restarts the lowest inertia wins.

    Args:
        points: (g, 3) points.
        n_clusters: Clusters wanted; empty ones are dropped, so fewer distinct points than
            ``n_clusters`` yield fewer clusters.
        seed: Seed of the k-means++ initialisation.
        n_init: Restarts.
        max_iter: Lloyd iterations at most.
        cell: If given, cluster the per-cell means of the points (weighted by their counts)
            instead of every point, then label every point by its nearest centroid; with cells
            of one voxel this is the same clustering at the grid's resolution, and far cheaper.
    """
    if n_clusters <= 1 or len(points) <= 1:
        return np.zeros(len(points), dtype=np.int64), points.mean(axis=0, keepdims=True)
    from sklearn.cluster import kmeans_plusplus

    if cell is not None:
        samples, weights = voxel_means(points, cell, points.min(axis=0))
    else:
        samples, weights = points, np.ones(len(points))
    n_clusters = min(n_clusters, len(samples))
    best: tuple[float, np.ndarray] | None = None
    for attempt in range(max(n_init, 1)):
        centres, _ = kmeans_plusplus(
            samples, n_clusters, sample_weight=weights, random_state=seed + attempt
        )
        for _ in range(max_iter):  # iterations, each vectorised over points and clusters
            labels = _nearest(samples, centres)
            totals = np.bincount(labels, weights=weights, minlength=n_clusters)
            sums = np.stack(
                [
                    np.bincount(labels, weights=weights * samples[:, d], minlength=n_clusters)
                    for d in range(3)
                ],
                1,
            )
            updated = np.where(
                totals[:, None] > 0, sums / np.maximum(totals, 1e-300)[:, None], centres
            )
            if np.array_equal(updated, centres):
                break
            centres = updated
        inertia = float((weights * ((samples - centres[labels]) ** 2).sum(axis=1)).sum())
        if best is None or inertia < best[0]:
            best = (inertia, centres)
    assert best is not None
    labels = _nearest(points, best[1])
    used, labels = np.unique(labels, return_inverse=True)
    counts = np.bincount(labels, minlength=len(used))
    sums = np.stack(
        [np.bincount(labels, weights=points[:, d], minlength=len(used)) for d in range(3)], 1
    )
    return labels.astype(np.int64), sums / counts[:, None]


def _nearest(points: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Index of the nearest centre of each point (|p − c|² less the constant |p|²)."""
    return ((centres * centres).sum(axis=1) - 2.0 * points @ centres.T).argmin(axis=1)


def snap_to_part(
    points: np.ndarray, labels: np.ndarray, centroids: np.ndarray, *, radius: float
) -> np.ndarray:
    """Per cluster, the mean of its points within ``radius`` of its point nearest the centroid.

    For a surface sample of a tube this lands near the tube's axis, on the part, where the
    centroid of a curved cluster may lie off it.
    """
    snapped = centroids.copy()
    for k, centroid in enumerate(centroids):  # m ≤ max_clusters
        members = points[labels == k]
        nearest = members[np.argmin(((members - centroid) ** 2).sum(axis=1))]
        close = members[((members - nearest) ** 2).sum(axis=1) <= radius * radius]
        snapped[k] = close.mean(axis=0)
    return snapped


def _cell_index(points: np.ndarray, cell: float, origin: np.ndarray) -> tuple[np.ndarray, int]:
    """Flat index of each point's cubic cell (cells counted from ``origin``), and cell count."""
    index = ((points - origin) * (1.0 / cell)).astype(np.int64)
    span = index.max(axis=0) + 1
    return (index[:, 0] * span[1] + index[:, 1]) * span[2] + index[:, 2], int(span.prod())


def voxel_means(
    points: np.ndarray, cell: float, origin: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean point and total weight of each occupied cubic cell.

    Args:
        points: (n, 3) points, none below ``origin`` on any axis.
        cell: Cell edge.
        origin: Corner the cells are counted from.
        weights: (n,) weight of each point (default 1).

    Returns:
        ``(means (s, 3), weights (s,))``.
    """
    flat, size = _cell_index(points, cell, origin)
    totals = np.bincount(flat, weights=weights, minlength=size)
    occupied = np.flatnonzero(totals)
    weighted = points if weights is None else points * weights[:, None]
    sums = np.stack(
        [np.bincount(flat, weights=weighted[:, d], minlength=size)[occupied] for d in range(3)], 1
    )
    return sums / totals[occupied, None], totals[occupied]


def path_angles(outward: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Angle a ∈ [0, π/2] between each path (N) and each candidate's axis (m): (m, N)."""
    return np.arccos(np.clip(np.abs(axes @ outward.T), 0.0, 1.0))


def path_scores(
    points: np.ndarray,
    weights: np.ndarray,
    centroids: np.ndarray,
    outward: np.ndarray,
    angles: np.ndarray,
    mask: np.ndarray,
    *,
    length: float,
    unit: float,
    epsilon: float,
) -> np.ndarray:
    """The paper's score ``2 (π − a)/π · Σᵢ wᵢ min(1, 1/(dᵢ² + ε))`` of the masked paths.

    Path ``j`` of candidate ``k`` is the segment from ``centroids[k] + length * outward[j]`` to
    ``centroids[k]``; ``dᵢ`` is the distance of point ``i`` to that segment divided by ``unit``.

    Args:
        points: (s, 3) object points.
        weights: (s,) how many object points each row stands for.
        centroids: (m, 3) candidates.
        outward: (N, 3) unit vectors from the candidate toward the path start.
        angles: (m, N) angle between path and main axis.
        mask: (m, N) which paths to score (the others get NaN).
        length: Segment length (the sphere radius).
        unit: Distance unit in metres (voxel size, or 1 for metres).
        epsilon: ε of the score.

    Returns:
        (m, N) scores, NaN where not scored.
    """
    scale = 1.0 / unit
    weights32 = weights.astype(np.float32)
    sums = np.full(mask.shape, np.nan)
    for k, centre in enumerate(centroids):  # m ≤ max_clusters: a loop over candidates only
        columns = np.flatnonzero(mask[k])
        if len(columns) == 0:
            continue
        relative = ((points - centre) * scale).astype(np.float32)
        along = relative @ outward[columns].T.astype(np.float32)  # (s, P): foot of each point
        beyond = along - np.clip(along, 0.0, np.float32(length * scale))
        squared = np.einsum("ij,ij->i", relative, relative)[:, None] - along * along
        squared += beyond * beyond  # distance² to the segment (to its end beyond either end)
        np.maximum(squared, 0.0, out=squared)
        squared += np.float32(epsilon)
        np.reciprocal(squared, out=squared)
        np.minimum(squared, 1.0, out=squared)
        sums[k, columns] = weights32 @ squared
    return 2.0 * (math.pi - angles) / math.pi * sums


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (np.cross costs more in set-up on small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def closing_directions(approach: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Unit closing directions (m, N, 3): ∥ axis × approach (fingers close across the axis).

    Where approach and axis are (nearly) parallel any perpendicular will do; one is picked
    deterministically.
    """
    cross = _cross(axes[:, None, :], approach[None, :, :])
    norm = np.linalg.norm(cross, axis=-1, keepdims=True)
    fallback = np.cross(
        approach, np.where(np.abs(approach[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    )
    fallback /= np.linalg.norm(fallback, axis=-1, keepdims=True)
    return np.where(norm > 1e-6, cross / np.maximum(norm, 1e-12), fallback[None])


def lowest_gripper_offset(
    gripper: GripperSpec, width: float | np.ndarray, closing: np.ndarray, approach: np.ndarray
) -> np.ndarray:
    """World-z offset from the grasp origin of the gripper's lowest point, per frame (…).

    The gripper is two finger boxes (inner faces at y = ±width/2, fingertips at z = 0, back
    ends at z = -finger_depth) and the palm box behind them (frame of
    :mod:`grasp_studio.grasp`). The lowest point of a box is the sum of the per-axis minima of
    a linear function, so no corners need listing.

    Args:
        gripper: Gripper geometry.
        width: Opening, scalar or broadcastable to the frames.
        closing: (…, 3) unit +y of each frame.
        approach: (…, 3) unit +z of each frame.
    """
    x_z = np.abs(closing[..., 0] * approach[..., 1] - closing[..., 1] * approach[..., 0])
    y_z, z_z = np.abs(closing[..., 2]), approach[..., 2]
    fd = gripper.finger_depth
    fingers = (
        -x_z * gripper.finger_width / 2.0
        - y_z * (np.asarray(width) / 2.0 + gripper.finger_thickness)
        + np.minimum(0.0, -fd * z_z)
    )
    palm = (
        -x_z * gripper.palm_thickness / 2.0
        - y_z * gripper.palm_width / 2.0
        + np.minimum(-fd * z_z, -(fd + gripper.palm_depth) * z_z)
    )
    return np.minimum(fingers, palm)


def table_depth_limits(
    lowest_offset: np.ndarray,
    approach_z: np.ndarray,
    centre_z: np.ndarray,
    *,
    floor: float,
    radius: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Range of grasp depths ``s`` that keep every gripper corner above ``floor``.

    The grasp origin sits at ``centre + s * approach`` and the start pose ``radius`` back along
    the approach. Corner heights are linear along the straight approach, so the gripper stays
    above the floor all the way iff it does at both ends: ``centre_z + lowest_offset + s·a_z``
    and the same with ``s - radius``, both ≥ ``floor``.

    Returns:
        ``(lowest s, highest s)`` per frame; empty (low > high) where no depth works.
    """
    margin = centre_z + lowest_offset - floor  # corner clearance at s = 0
    with np.errstate(divide="ignore", invalid="ignore"):
        # Descending approaches (a_z < 0) get lower as s grows: the grasp pose bounds s above;
        # ascending ones start lower than they end: the start pose bounds s below.
        high = np.where(approach_z < 0, margin / -approach_z, np.inf)
        low = np.where(approach_z > 0, radius - margin / approach_z, -np.inf)
    flat = approach_z == 0
    high = np.where(flat & (margin < 0), -np.inf, high)
    return low, high


# --------------------------------------------------------------------------------------------
# The planner
# --------------------------------------------------------------------------------------------


def plan_grasp(
    object_points: np.ndarray,
    graspable_points: np.ndarray,
    *,
    table_z: float,
    gripper: GripperSpec = FRANKA_LIKE,
    config: PlannerConfig = PlannerConfig(),
    seed: int = 0,
) -> GraspPlan:
    """Plan one 6-DOF grasp of an object on a table (the module docstring states the rules).

    Args:
        object_points: (n, 3) object points in world metres.
        graspable_points: (g, 3) points of the predicted graspable part, world metres.
        table_z: Height of the table plane (world z is up).
        gripper: Gripper geometry.
        config: Planner settings.
        seed: K-means seed.

    Returns:
        The plan with every intermediate and the chosen grasp.

    Raises:
        PlanningError: no graspable points (``reason="no_graspable"``) or no path passes the
            checks (``reason="no_feasible_path"``).
        GraspStudioError: malformed points, non-finite table height, bad settings.
    """
    # The arrays are small (thousands × 256): a multi-threaded BLAS spends far longer waking
    # its threads than computing (8 ms vs 0.4 ms per product measured on the 2-core machine).
    with _blas_controller().limit(limits=1, user_api="blas"):
        return _plan_grasp(object_points, graspable_points, table_z, gripper, config, seed)


def _plan_grasp(
    object_points: np.ndarray,
    graspable_points: np.ndarray,
    table_z: float,
    gripper: GripperSpec,
    config: PlannerConfig,
    seed: int,
) -> GraspPlan:
    start_time = time.perf_counter()
    timings: dict[str, float] = {}
    config.validate()
    object_points = check_points(object_points, name="object points")
    graspable = np.asarray(graspable_points, dtype=np.float64)
    if graspable.size == 0:
        raise PlanningError(
            "no_graspable", "no graspable point: nothing to grasp (lower the threshold?)"
        )
    graspable = check_points(graspable, name="graspable points")
    if not math.isfinite(table_z):
        raise GraspStudioError(f"table_z must be finite, got {table_z}")
    tick = time.perf_counter()

    # Distance unit: a voxel of the grid the voxelizer fits to these points; the object checks
    # use the object's mean point per voxel.
    transform = grid_transform_for(object_points)
    voxel_size = transform.voxel_size
    voxel_points, counts = voxel_means(object_points, voxel_size, transform.origin)
    if config.score_cell_voxels is not None:
        score_points, score_weights = voxel_means(
            voxel_points, config.score_cell_voxels * voxel_size, transform.origin, weights=counts
        )
    else:
        score_points, score_weights = object_points, np.ones(len(object_points))
    tick = _lap(timings, "prepare_ms", tick)

    part_axis, _ = principal_axis(graspable)
    part_centre = graspable.mean(axis=0)
    if config.n_clusters is None:
        n_clusters = cluster_count(part_extent(graspable, part_axis), gripper, config.max_clusters)
    else:
        n_clusters = config.n_clusters
    labels, centroids = cluster_points(
        graspable, n_clusters, seed=seed, n_init=config.kmeans_n_init, cell=voxel_size
    )
    m = len(centroids)
    if config.resolved_snap_candidates():
        candidates = snap_to_part(graspable, labels, centroids, radius=gripper.max_opening / 4.0)
    else:
        candidates = centroids
    tick = _lap(timings, "cluster_ms", tick)

    axes = np.repeat(part_axis[None], m, axis=0)
    axis_sources = np.zeros(m, dtype=np.uint8)
    if config.resolved_axis_source() == "local":
        axes, axis_sources = local_axes(
            graspable,
            labels,
            candidates,
            score_points,
            radius=gripper.max_opening / 2.0,
            min_elongation=config.min_elongation,
            min_points=config.min_axis_points,
        )
    tick = _lap(timings, "pca_ms", tick)

    outward = fibonacci_sphere(config.n_paths)
    approach = -outward
    radius = gripper.approach_distance
    start_points = candidates[:, None, :] + radius * outward[None, :, :]
    angles = path_angles(outward, axes)

    # Table filter first: the paper scores only the remaining paths.
    shape = (m, config.n_paths)
    reasons = np.full(shape, FEASIBLE, dtype=np.uint8)
    reasons[start_points[..., 2] < table_z] = START_BELOW_TABLE
    base_closing = closing_directions(approach, axes)
    approach_mn = np.broadcast_to(approach[None], (*shape, 3))
    floor = table_z + config.table_clearance
    centre_z = np.broadcast_to(candidates[:, None, 2], shape)
    widths = np.full(shape, np.nan)
    if config.method == "paper":
        closing, rolls = base_closing, np.zeros(shape)
        low, high = table_depth_limits(
            lowest_gripper_offset(gripper, gripper.max_opening, closing, approach_mn),
            approach_mn[..., 2],
            centre_z,
            floor=floor,
            radius=radius,
        )
        # The candidate midway along the finger pads; the fingertips stop short of the table.
        depths = np.minimum(gripper.finger_depth / 2.0, high)
        reasons[(reasons == FEASIBLE) & ((depths < 0.0) | (depths < low))] = GRIPPER_HITS_TABLE
        widths[:] = gripper.max_opening
    else:
        closing, rolls, low, high = _choose_rolls(
            base_closing, approach_mn, centre_z, gripper, config, floor, radius
        )
        reasons[(reasons == FEASIBLE) & (low > high)] = GRIPPER_HITS_TABLE
        depths = np.full(shape, np.nan)
    tick = _lap(timings, "table_ms", tick)

    scores = path_scores(
        score_points,
        score_weights,
        candidates,
        outward,
        angles,
        reasons == FEASIBLE,
        length=radius,
        unit=voxel_size if config.distance_unit == "voxel" else 1.0,
        epsilon=config.epsilon,
    )
    tick = _lap(timings, "score_ms", tick)
    if config.method == "improved":
        _object_checks(
            voxel_points,
            voxel_size,
            candidates,
            approach,
            closing,
            scores,
            low,
            high,
            reasons,
            depths,
            widths,
            gripper,
            config,
            floor,
            radius,
        )
        tick = _lap(timings, "object_check_ms", tick)
    feasible = reasons == FEASIBLE
    ranked = np.where(feasible, scores, np.inf)

    best_paths = np.argmin(ranked, axis=1)
    best_scores = ranked[np.arange(m), best_paths]
    best_paths = np.where(np.isfinite(best_scores), best_paths, -1)
    if not np.isfinite(best_scores).any():
        counts = np.bincount(reasons.ravel(), minlength=len(REASONS))
        detail = ", ".join(f"{REASONS[c]} {counts[c]}" for c in range(1, len(REASONS)) if counts[c])
        raise PlanningError(
            "no_feasible_path", f"no feasible approach path for {m} candidate(s) ({detail})"
        )
    chosen = int(np.argmin(best_scores))
    best_scores = np.where(best_paths >= 0, best_scores, np.nan)
    path = int(best_paths[chosen])
    grasp = _path_grasp(candidates, approach, closing, depths, widths, chosen, path)
    _lap(timings, "select_ms", tick)
    timings["total_ms"] = (time.perf_counter() - start_time) * 1e3
    return GraspPlan(
        object_points=object_points,
        graspable_points=graspable,
        table_z=float(table_z),
        method=config.method,
        voxel_size=voxel_size,
        score_points=score_points,
        voxel_points=voxel_points,
        score_weights=score_weights,
        cluster_labels=labels,
        kmeans_centroids=centroids,
        centroids=candidates,
        part_axis=part_axis,
        part_centre=part_centre,
        candidate_axes=axes,
        axis_sources=axis_sources,
        approach_directions=approach,
        start_points=start_points,
        angles=angles,
        scores=scores,
        feasible=feasible,
        reasons=reasons,
        closing_directions=np.ascontiguousarray(closing),
        rolls=rolls,
        depths=depths,
        widths=widths,
        best_paths=best_paths,
        best_scores=best_scores,
        chosen_candidate=chosen,
        chosen_path=path,
        grasp=grasp,
        config=config,
        gripper=gripper,
        seed=seed,
        timings=timings,
    )


def _path_grasp(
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


@functools.lru_cache(maxsize=1)
def _blas_controller() -> Any:
    """The process's thread-pool controller (finding the libraries takes a few ms: do it once)."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def _lap(timings: dict[str, float], name: str, tick: float) -> float:
    now = time.perf_counter()
    timings[name] = (now - tick) * 1e3
    return now


def _choose_rolls(
    base_closing: np.ndarray,
    approach: np.ndarray,
    centre_z: np.ndarray,
    gripper: GripperSpec,
    config: PlannerConfig,
    floor: float,
    radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per path the smallest roll off "closing ⟂ axis" that keeps the gripper off the table.

    A roll works when some grasp depth in the configured range keeps the gripper, at its
    narrowest useful opening (twice the clearance), above the table at the grasp and the start
    pose; the object checks then repeat the test at the opening each path needs.

    Returns:
        ``(closing (m, N, 3), roll (m, N), lowest depth, highest depth)``: the depth range
        allowed by the table for the chosen roll, clipped to the configured range; empty
        (lowest > highest) where no roll works.
    """
    step = max(config.roll_step_deg, 1e-6)
    magnitudes = np.arange(step, config.max_roll_deg + 1e-9, step)
    rolls_deg = [0.0, *[sign * value for value in magnitudes for sign in (1.0, -1.0)]]
    s_min = config.min_depth_fraction * gripper.finger_depth
    s_max = config.max_depth_fraction * gripper.finger_depth
    shape = base_closing.shape[:2]
    closing = base_closing.copy()
    rolls = np.zeros(shape)
    low = np.full(shape, np.inf)
    high = np.full(shape, -np.inf)
    found = np.zeros(shape, dtype=bool)
    for degrees in rolls_deg:  # a handful of rolls, each vectorised over all paths
        angle = math.radians(degrees)
        rolled = math.cos(angle) * base_closing + math.sin(angle) * _cross(approach, base_closing)
        roll_low, roll_high = table_depth_limits(
            lowest_gripper_offset(gripper, 2.0 * config.object_clearance, rolled, approach),
            approach[..., 2],
            centre_z,
            floor=floor,
            radius=radius,
        )
        roll_low, roll_high = np.maximum(roll_low, s_min), np.minimum(roll_high, s_max)
        newly = (roll_low <= roll_high) & ~found
        closing[newly], rolls[newly] = rolled[newly], angle
        low[newly], high[newly] = roll_low[newly], roll_high[newly]
        found |= newly
    return closing, rolls, low, high


@dataclass
class _PathPoints:
    """The object points inside each path's palm footprint, as (point, path) pairs.

    Every check of :func:`_object_checks` looks only inside the palm's footprint (|x|, |y|
    within the palm box; the finger slab lies inside it), a fraction of all points × paths.
    Pairs are sorted by path, so per-path reductions are segment reductions.
    """

    path: np.ndarray  # (K,) path of each pair, ascending
    x: np.ndarray  # (K,) |x| in that path's grasp frame
    y: np.ndarray  # (K,) |y|
    z: np.ndarray  # (K,) z (along the approach, from the candidate)
    starts: np.ndarray  # (P,) first pair of each path
    nonempty: np.ndarray  # (P,) paths with at least one pair

    def reduce(self, ufunc: np.ufunc, values: np.ndarray, fill: float) -> np.ndarray:
        """Per path, ``ufunc`` over its pairs' ``values`` (``fill`` for paths without)."""
        out = np.full(len(self.starts), fill, dtype=np.float64)
        if len(values):
            out[self.nonempty] = ufunc.reduceat(values, self.starts[self.nonempty])
        return out


def _grip_at(
    s: np.ndarray,
    pairs: _PathPoints,
    in_slab: np.ndarray,
    bins: np.ndarray,
    n_bins: int,
    bin_size: float,
    gap_bins: int,
    gripper: GripperSpec,
    clearance: float,
    tip_clearance: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grip at fingertip depths ``s`` (P,).

    The part the fingers close on is the run of object points in the pad zone (the finger
    slab between palm and fingertips) outward from the candidate along |y|, up to the first
    gap wide enough for a finger and its clearance: the fingers go into that gap.

    Returns:
        (something between the pads, opening, deepest s the fingers allow): the fingertips
        must stop short of any object point ahead of them in their own slab.
    """
    n_paths = len(s)
    s_pair = s[pairs.path]
    pad_zone = in_slab & (pairs.z >= s_pair - gripper.finger_depth) & (pairs.z <= s_pair)
    flat = (bins + n_bins * pairs.path)[pad_zone]
    occupied = np.bincount(flat, minlength=n_paths * n_bins).reshape(n_paths, n_bins) > 0
    filled = np.concatenate([np.zeros((n_paths, 1), np.int64), np.cumsum(occupied, axis=1)], 1)
    gap_free = filled[:, gap_bins:] - filled[:, :-gap_bins] == 0  # (P, n_bins - gap_bins + 1)
    first_gap = np.where(gap_free.any(axis=1), np.argmax(gap_free, axis=1), n_bins)
    part_edge = first_gap * bin_size
    width = 2.0 * part_edge + 2.0 * clearance
    edge_pair = part_edge[pairs.path]
    ahead = (
        in_slab
        & (pairs.y >= edge_pair)
        & (pairs.y <= edge_pair + gripper.finger_thickness + 2 * clearance)
        & (pairs.z > s_pair - gripper.finger_depth)
    )
    finger_limit = pairs.reduce(np.minimum, np.where(ahead, pairs.z, np.inf), np.inf)
    return first_gap > 0, width, finger_limit - tip_clearance


def _object_checks(
    points: np.ndarray,
    voxel_size: float,
    candidates: np.ndarray,
    approach: np.ndarray,
    closing: np.ndarray,
    scores: np.ndarray,
    depth_low: np.ndarray,
    depth_high: np.ndarray,
    reasons: np.ndarray,
    depths: np.ndarray,
    widths: np.ndarray,
    gripper: GripperSpec,
    config: PlannerConfig,
    floor: float,
    radius: float,
) -> None:
    """Depth, width, table and object-collision checks, lowest-scoring feasible paths first.

    In the grasp frame of a path centred on the candidate, with the fingertips ``s`` beyond the
    candidate along the approach (``s`` within the table's range and the configured depths):

    * the palm box swept back along the approach must hold no object point: this bounds ``s``
      above by the nearest point in the palm's footprint;
    * the part between the pads is the run of object points in the finger slab from the
      candidate outward along |y| up to the first gap a finger fits in (``_grip_at``); the
      opening is its extent plus clearance each side and must not exceed the maximum;
    * the fingers must meet no object point on their way in: where they would, the grasp
      backs off once to stop the fingertips short of it, and of the table at that opening;
    * the grasp must be seated: the fingertips reach the far side of the part within
      ``max_opening / 4`` of the candidate (not grazing it), unless the table stops them; for
      a candidate lying low, a descending grasp reaches to ``table_seat`` of the table.

    The deepest such ``s`` is kept. Updates ``reasons``, ``depths`` and ``widths`` in place;
    paths ranked below a block that has a passing path keep ``NOT_CHECKED``.
    """
    clearance = config.object_clearance
    fd = gripper.finger_depth
    low = np.maximum(depth_low, config.min_depth_fraction * fd)
    high = np.minimum(depth_high, config.max_depth_fraction * fd)
    order = np.argsort(np.where(reasons == FEASIBLE, scores, np.inf), axis=1, kind="stable")
    n_open = (reasons == FEASIBLE).sum(axis=1)
    reasons[reasons == FEASIBLE] = NOT_CHECKED
    seat_radius = gripper.max_opening / 4.0  # the snapping radius: the part near the candidate
    # |y| bins one voxel wide (the spacing of the voxel means), as far as a finger could reach.
    bin_size = voxel_size
    gap_bins = max(1, math.ceil((gripper.finger_thickness + 2 * clearance) / bin_size))
    n_bins = math.ceil((gripper.max_opening / 2 + gripper.finger_thickness) / bin_size) + gap_bins
    for k in range(len(candidates)):  # candidates, then blocks of paths, each block vectorised
        relative_t = np.ascontiguousarray((points - candidates[k]).T, dtype=np.float32)
        height = candidates[k, 2] - floor
        begin, block = 0, config.check_block
        while begin < n_open[k]:
            # Blocks grow: the best-ranked paths often pass, and small blocks cost less.
            paths = order[k, begin : min(begin + block, int(n_open[k]))]
            begin, block = begin + len(paths), 2 * block
            y_axis, z_axis = closing[k, paths], approach[paths]
            frames = np.stack([_cross(y_axis, z_axis), y_axis, z_axis], axis=1)  # (P, 3, 3)
            # One product puts every point in every path's frame: (P, 3, n).
            local = np.matmul(frames.astype(np.float32), relative_t)
            x, y = np.abs(local[:, 0]), np.abs(local[:, 1])
            footprint = (x <= gripper.palm_thickness / 2 + clearance) & (
                y <= gripper.palm_width / 2 + clearance
            )
            path_of, point_of = np.nonzero(footprint)  # sorted by path
            counts = np.bincount(path_of, minlength=len(paths))
            pairs = _PathPoints(
                path=path_of,
                x=x[path_of, point_of],
                y=y[path_of, point_of],
                z=local[:, 2][path_of, point_of],
                starts=np.concatenate([[0], np.cumsum(counts)[:-1]]),
                nonempty=counts > 0,
            )
            in_slab = pairs.x <= gripper.finger_width / 2 + clearance
            bins = np.minimum((pairs.y * (1.0 / bin_size)).astype(np.int64), n_bins - 1)
            palm_limit = pairs.reduce(np.minimum, pairs.z, np.inf) + fd - clearance
            s = np.minimum(high[k, paths], palm_limit)
            grip = (
                pairs,
                in_slab,
                bins,
                n_bins,
                bin_size,
                gap_bins,
                gripper,
                clearance,
                config.tip_clearance,
            )
            gripped, width, finger_limit = _grip_at(s, *grip)
            # Stop short of what the fingers would meet, and of the table at this opening.
            table_high = table_depth_limits(
                lowest_gripper_offset(gripper, width, y_axis, z_axis),
                z_axis[:, 2],
                candidates[k, 2],
                floor=floor,
                radius=radius,
            )[1]
            s_back = np.minimum(finger_limit, table_high)
            backs_off = s_back < s
            if backs_off.any():
                s = np.where(backs_off, s_back, s)
                gripped, width, finger_limit = _grip_at(s, *grip)
            table_low, table_high = table_depth_limits(
                lowest_gripper_offset(gripper, width, y_axis, z_axis),
                z_axis[:, 2],
                candidates[k, 2],
                floor=floor,
                radius=radius,
            )
            fits = width <= gripper.max_opening
            # Seated: the fingertips pass the far side of the part near the candidate, unless
            # the table or the depth limit stops them first.
            near = (
                in_slab
                & (2.0 * pairs.y <= width[pairs.path])
                & (pairs.x**2 + pairs.y**2 + pairs.z**2 <= seat_radius**2)
            )
            far_side = np.maximum(pairs.reduce(np.maximum, np.where(near, pairs.z, 0.0), 0.0), 0.0)
            reachable = np.minimum(high[k, paths], table_high)
            seated = s >= np.minimum(far_side, reachable) - SEAT_TOLERANCE
            # A part lying low may reach down to the table unseen (a camera sees its top):
            # a descending grasp must bring the fingertips within table_seat of the table.
            if height <= fd / 2:
                descent = np.maximum(-z_axis[:, 2], 0.0)
                seated &= (descent <= 0.0) | (s * descent >= height - config.table_seat)
            deep_enough = s >= np.maximum(low[k, paths], table_low)
            off_table = s <= table_high + 1e-6
            passed = gripped & fits & deep_enough & seated & off_table & (finger_limit >= s)
            # The first check that fails names the path: the table, the palm or fingers pushing
            # the grasp too shallow, nothing to close on, too wide, or fingertips grazing.
            reason = np.where(seated, HITS_OBJECT, TOO_SHALLOW)
            reason = np.where(fits, reason, PART_TOO_WIDE)
            reason = np.where(gripped, reason, NOTHING_BETWEEN_PADS)
            reason = np.where(deep_enough, reason, HITS_OBJECT)
            reason = np.where(off_table, reason, GRIPPER_HITS_TABLE)
            reasons[k, paths] = np.where(passed, FEASIBLE, reason)
            depths[k, paths] = np.where(passed, s, np.nan)
            widths[k, paths] = np.where(passed, width, np.nan)
            if passed.any():
                break
